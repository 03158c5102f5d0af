"""Report section: ATE, pose ANEES and association scores against the stress level (the
``robustness`` suite's sweeps: scenario labels ``<group>-<level>``), per estimator and
association method, with generated sentences on which estimator holds up under which regime.

Reads the cross-seed mean of each metric (the per-seed rows averaged, seed "all" excluded);
draws nothing itself (a table and sentences, like :mod:`.headline`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

#: The metrics of the table: (metric name, phase, column label).
COLUMNS = (
    ("ate_trans_rmse_m", "final", "ATE m"),
    ("nees_pose_mean", "final", "ANEES"),
    ("assoc_precision", "final", "precision"),
    ("assoc_recall", "final", "recall"),
    ("outliers_accepted_frac", "final", "outliers accepted"),
)


@dataclass(frozen=True)
class StressTable:
    """One stress group: levels (L,) ascending, estimators (E,), values[metric] (E, L) means
    over seeds (NaN where missing), sentences."""

    group: str
    levels: tuple[float, ...]
    estimators: tuple[str, ...]
    values: dict[str, np.ndarray]
    sentences: tuple[str, ...]


def _groups(names: list[str]) -> dict[str, dict[float, str]]:
    out: dict[str, dict[float, str]] = {}
    for n in names:
        head, _, tail = n.rpartition("-")
        try:
            level = float(tail)
        except ValueError:
            continue
        if head:
            out.setdefault(head, {})[level] = n
    return {g: v for g, v in out.items() if len(v) >= 2}


def _sentences(group: str, levels: tuple[float, ...], ests: tuple[str, ...],
               ate: np.ndarray) -> tuple[str, ...]:
    out = []
    top = ate[:, -1]
    if np.isfinite(top).any():
        best = int(np.nanargmin(top))
        out.append(f"Under {group} at level {levels[-1]:g}, {ests[best]} has the lowest ATE "
                   f"({top[best]:.3g} m).")
    for i, e in enumerate(ests):
        a0, a1 = ate[i, 0], ate[i, -1]
        if math.isfinite(a0) and math.isfinite(a1) and a0 > 0:
            if a1 > 2.0 * a0:
                out.append(f"{e} degrades under {group}: ATE {a0:.3g} m at {levels[0]:g}, "
                           f"{a1:.3g} m at {levels[-1]:g} ({a1 / a0:.1f}x).")
    held = [e for i, e in enumerate(ests) if math.isfinite(ate[i, 0]) and
            math.isfinite(ate[i, -1]) and ate[i, 0] > 0 and ate[i, -1] <= 1.2 * ate[i, 0]]
    if held:
        out.append(f"Holding up under {group} (ATE within 20 % across levels): "
                   f"{', '.join(held)}.")
    return tuple(out)


def stress_tables(metrics: pd.DataFrame) -> list[StressTable]:
    """The tables of every stress group found in ``metrics`` (a run's metrics.csv)."""
    m = metrics[metrics["seed"].astype(str) != "all"]
    out = []
    for group, by_level in sorted(_groups(sorted(m["scenario"].unique())).items()):
        levels = tuple(sorted(by_level))
        sub = m[m["scenario"].isin(by_level.values())]
        ests = tuple(sorted(sub["estimator"].unique()))
        values = {}
        for metric, phase, _ in COLUMNS:
            v = np.full((len(ests), len(levels)), np.nan)
            rows = sub[(sub["metric"] == metric) & (sub["phase"] == phase)]
            mean = rows.groupby(["estimator", "scenario"])["value"].mean()
            for i, e in enumerate(ests):
                for j, lv in enumerate(levels):
                    v[i, j] = float(mean.get((e, by_level[lv]), np.nan))
            values[metric] = v
        out.append(StressTable(group, levels, ests, values,
                               _sentences(group, levels, ests, values["ate_trans_rmse_m"])))
    return out


__all__ = ["COLUMNS", "StressTable", "stress_tables"]
