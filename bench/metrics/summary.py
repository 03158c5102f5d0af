"""Which metric row stands for a (scenario, estimator, metric, phase): the one rule.

metrics.csv holds per-trial rows (seed 0, 1, ...) and, for most metrics, a cross-seed row
(seed "all") computed by :func:`slamcmp.metrics.evaluate.aggregate_rows`. Wherever one number
is shown or compared for a group of trials (the report's tables, ``slamcmp check``), it is

* the cross-seed row when the group has one (ANEES over all runs, median of the medians, ...),
* otherwise the mean of the per-seed values.

Checks and the report call :func:`representative_value`; nothing else re-implements the rule.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

ALL_SEEDS = "all"


def representative_rows(rows: pd.DataFrame) -> pd.DataFrame:
    """The rows that stand for ``rows`` (one metric of one group): the seed-"all" rows when
    there are any, else every row."""
    agg = rows[rows["seed"].astype(str) == ALL_SEEDS]
    return agg if not agg.empty else rows


def representative_value(rows: pd.DataFrame, *, skip_nan: bool = False) -> float | None:
    """The number that stands for ``rows`` (see the module docstring); None when ``rows`` is
    empty. A NaN among the chosen values makes the result NaN (a failed seed is not averaged
    away) unless ``skip_nan``, which averages the finite values (None when there are none)."""
    if rows.empty:
        return None
    vals = pd.to_numeric(representative_rows(rows)["value"], errors="coerce").to_numpy(float)
    if skip_nan:
        vals = vals[np.isfinite(vals)]
        return float(vals.mean()) if vals.size else None
    if np.isnan(vals).any():
        return float("nan")
    return float(vals.mean())


def select(
    df: pd.DataFrame,
    *,
    scenario: str | None = None,
    estimator: str | None = None,
    metric: str | None = None,
    phase: str | None = None,
) -> pd.DataFrame:
    """The rows of ``df`` matching every given column value."""
    mask = np.ones(len(df), dtype=bool)
    for col, want in (
        ("scenario", scenario),
        ("estimator", estimator),
        ("metric", metric),
        ("phase", phase),
    ):
        if want is not None:
            mask &= (df[col].astype(str) == want).to_numpy()
    return df[mask]
