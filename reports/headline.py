"""The headline table: one row per scenario and estimator, one column per headline metric,
the best value per column and scenario marked (oracle references are not ranked). Each cell
is the number that stands for the metric in metrics.csv (the cross-seed row, else the mean
over seeds: :func:`slamcmp.metrics.summary.representative_value`)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from slamcmp.reports.data import PHASES, RunData, Scenario
from slamcmp.reports.text import fmt, pct

Cell = tuple[float | None, str, bool]  # value, note shown beside it, marked best


@dataclass(frozen=True)
class Column:
    """A headline column: key, label and unit shown, how to get a cell, which way is better
    ("lower", "higher", "dof": closest to 3, None: not ranked), a note under the label and
    the source line printed below the table."""

    key: str
    label: str
    unit: str
    get: Callable[[RunData, Scenario, str], Cell]
    better: str | None = "lower"
    note: str = ""
    source: str = ""

    def score(self, v: float) -> float:
        if self.better == "higher":
            return -v
        if self.better == "dof":
            return abs(math.log(max(v, 1e-300) / 3.0))
        return v


def _metric_col(names: tuple[str, ...], phases: tuple[str, ...] = ("final", "online"),
                scale: float = 1.0) -> Callable[[RunData, Scenario, str], Cell]:
    """A headline cell from metrics.csv: the first of ``names`` (exact, or a regular
    expression when it starts with ``^``) found in the first phase of ``phases`` that has it."""
    def get(d: RunData, sc: Scenario, e: str) -> Cell:
        v, ph = d.metric_value(sc.name, e, names, phases)
        return (None if v is None else v * scale), ph, False
    return get


def _anees_col(d: RunData, sc: Scenario, e: str) -> Cell:
    for ph in PHASES:
        x = d.cross_seed(sc, e, ph, "pose")
        if x is not None:
            return x.mean, f"{ph}, {x.verdict}, {pct(x.frac_inside)} inside", False
    v, ph = d.metric_value(sc.name, e, ("nees_pose_mean",), PHASES)
    return v, ph + (", 1 run" if v is not None else ""), False


def _time_col(d: RunData, sc: Scenario, e: str) -> Cell:
    v, _ = d.metric_value(sc.name, e, ("time_per_step_median_s",), ("online",))
    if v is not None:
        return 1e3 * v, "median", False
    T = [tr.run.step_time_s for (ee, _), tr in sorted(sc.trials.items()) if ee == e and tr.ok]
    T = [t[np.isfinite(t)] for t in T if np.isfinite(t).any()]
    if not T:
        return None, "", False
    return 1e3 * float(np.median(np.concatenate(T))), "median", False


HEADLINE: tuple[Column, ...] = (
    Column("ate", "ATE", "m", _metric_col(("ate_trans_rmse_m", "ate_se2_trans_rmse_m")),
           source="ate_trans_rmse_m (RMSE of the position error, no alignment)"),
    Column("rpe", "RPE", "m", _metric_col(("rpe_10steps_trans_rmse_m", "rpe_5m_trans_rmse_m",
                                           r"^rpe_.*_trans_rmse_m$")),
           source="rpe_10steps_trans_rmse_m (RMSE of the relative position error over "
                  "10 steps), else another RPE delta"),
    Column("map", "map RMSE", "m", _metric_col(("map_rmse_m",)), source="map_rmse_m"),
    Column("anees", "ANEES (pose)", "", _anees_col, better="dof",
           note="best: closest to 3",
           source="mean over steps of the Monte Carlo average pose NEES (3 dof; online when "
                  "the estimator has an online estimate) and its verdict"),
    Column("closure", "closure error drop", "", _metric_col(("loop_err_drop_ratio",),
                                                            ("online",)),
           better="higher", note="higher is better",
           source="loop_err_drop_ratio: 1 - error after / error before a closure (median "
                  "over closures)"),
    Column("time", "time per step", "ms", _time_col,
           source="time_per_step_median_s (median wall time of step())"),
)


def headline(data: RunData, scenarios: list[Scenario]) -> dict[str, Any]:
    """{"columns": HEADLINE, "rows": [{"scenario", "anchor", "estimator", "oracle",
    "cells": {key: Cell}}]} with the best cells marked (ties at the precision shown all)."""
    rows = []
    for sc in scenarios:
        for e in sc.estimators:
            row: dict[str, Any] = {"scenario": sc.name, "anchor": sc.anchor, "estimator": e,
                                   "oracle": data.is_oracle(e), "cells": {}}
            for c in HEADLINE:
                row["cells"][c.key] = c.get(data, sc, e)
            rows.append(row)
    for sc in scenarios:
        mine = [r for r in rows if r["scenario"] == sc.name and not r["oracle"]]
        for c in HEADLINE:
            if c.better is None:
                continue
            vals = [(c.score(r["cells"][c.key][0]), i) for i, r in enumerate(mine)
                    if r["cells"][c.key][0] is not None
                    and math.isfinite(r["cells"][c.key][0])]
            if len(vals) >= 2:
                b = min(vals)[1]
                shown = fmt(mine[b]["cells"][c.key][0])
                for _, i in vals:
                    if fmt(mine[i]["cells"][c.key][0]) == shown:
                        mine[i]["cells"][c.key] = (*mine[i]["cells"][c.key][:2], True)
    return {"columns": HEADLINE, "rows": rows}
