"""Report section: ATE, pose ANEES and association scores against the stress level, for suites
that sweep a stress parameter of the data ([[sweep]] entries whose parameter is one of
:data:`STRESS`: clutter, gross outliers, wrong ids, ambiguous landmark pairs), per estimator,
with generated sentences on which estimator holds up under which regime.

The table shows the mean over seeds of each metric (per-seed rows of metrics.csv). The
sentences compare seed by seed (:mod:`slamcmp.reports.stats`): "lowest ATE beyond the seed
spread" only when the paired interval excludes 0; "degrades" only when the mean ATE at the
highest level is more than 20% above the lowest level's and above it beyond the spread (same
seeds, the stress the only difference); "holds up" when the mean ATE stays within 20% across
the levels. Sweeps of other parameters (landmark count, steps) are the scaling section's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from slamcmp.reports import figures as F
from slamcmp.reports.data import STRESS_PARAMS as STRESS
from slamcmp.reports.data import Figure, per_seed_index, sweeps
from slamcmp.reports.layout import FigureSink, figure_legend
from slamcmp.reports.stats import CONFIDENCE, paired, rank
from slamcmp.reports.text import fmt, slug

#: The metrics of the table: (metric name, phase, column label).
COLUMNS = (
    ("ate_trans_rmse_m", "final", "ATE m"),
    ("nees_pose_mean", "final", "ANEES"),
    ("assoc_precision", "final", "precision"),
    ("assoc_recall", "final", "recall"),
    ("outliers_accepted_frac", "final", "outliers accepted"),
)
ATE = "ate_trans_rmse_m"
NEES = "nees_pose_mean"
HOLD = 1.2  # "holds up": mean ATE at every level within 20% of the lowest level's


@dataclass(frozen=True)
class StressTable:
    """One stress sweep: group (the sweep's name), param (its recipe key), levels (L,)
    ascending, estimators (E,), values[metric] (E, L) means over seeds (NaN where missing),
    sentences."""

    group: str
    param: str
    levels: tuple[float, ...]
    estimators: tuple[str, ...]
    values: dict[str, np.ndarray]
    sentences: tuple[str, ...]


def _sentences(what: str, levels: tuple[float, ...], ests: tuple[str, ...],
               ate: Mapping[tuple[str, float], dict[int, float]], mean: np.ndarray,
               confidence: float) -> tuple[str, ...]:
    out = []
    top = levels[-1]
    r = rank({e: ate[(e, top)] for e in ests if ate.get((e, top))}, confidence=confidence)
    if r.best is not None:
        if r.marked:
            lead = " and ".join(r.marked)
            out.append(f"Under {what} at {top:g}, {lead} {'has' if len(r.marked) == 1 else 'have'}"
                       f" the lowest ATE beyond the seed spread ({r.best}: "
                       f"{fmt(r.means[r.best])} m).")
        else:
            out.append(f"Under {what} at {top:g}, {r.best} has the lowest mean ATE "
                       f"({fmt(r.means[r.best])} m), not beyond the seed spread of "
                       f"{' and '.join(e for e in r.leaders if e != r.best) or 'the others'}.")
    for i, e in enumerate(ests):
        a0, a1 = mean[i, 0], mean[i, -1]
        p = paired(ate.get((e, levels[0]), {}), ate.get((e, top), {}), confidence)
        if math.isfinite(a0) and math.isfinite(a1) and a0 > 0 and a1 > HOLD * a0 \
                and p.a_better:
            out.append(f"{e} degrades under {what}: mean ATE {fmt(a0)} m at {levels[0]:g}, "
                       f"{fmt(a1)} m at {top:g} ({fmt(a1 / a0, 2)}x, beyond the seed spread).")
    held = [e for i, e in enumerate(ests) if np.isfinite(mean[i]).all() and mean[i, 0] > 0
            and float(np.max(mean[i])) <= HOLD * mean[i, 0]]
    if held:
        out.append(f"Holding up under {what} (mean ATE within {round(100 * (HOLD - 1))}% "
                   f"across levels): {', '.join(held)}.")
    return tuple(out)


def stress_tables(metrics: pd.DataFrame, manifest: dict[str, Any],
                  confidence: float = CONFIDENCE) -> list[StressTable]:
    """The tables of every stress sweep of the suite (``manifest``) found in ``metrics``
    (a run's metrics.csv)."""
    if metrics.empty or "seed" not in metrics:
        return []
    per_seed = per_seed_index(metrics)
    out = []
    for (group, param), by_level in sorted(sweeps(manifest).items()):
        if param not in STRESS or len(by_level) < 2:
            continue
        levels = tuple(sorted(by_level))
        ests = tuple(sorted({e for sc, e, _, _ in per_seed if sc in by_level.values()}))
        if not ests:
            continue
        values = {}
        seeds: dict[tuple[str, float], dict[int, float]] = {}
        for metric, phase, _ in COLUMNS:
            v = np.full((len(ests), len(levels)), np.nan)
            for i, e in enumerate(ests):
                for j, lv in enumerate(levels):
                    d = per_seed.get((by_level[lv], e, phase, metric), {})
                    fin = [x for x in d.values() if math.isfinite(x)]
                    v[i, j] = float(np.mean(fin)) if fin else math.nan
                    if metric == ATE:
                        seeds[(e, lv)] = d
            values[metric] = v
        out.append(StressTable(group, param, levels, ests, values,
                               _sentences(STRESS[param], levels, ests, seeds, values[ATE],
                                          confidence)))
    return out


def stress_figure(t: StressTable, sink: FigureSink) -> Figure:
    """ATE (left) and pose ANEES (right, with its expected value 3) against the stress level,
    one line per estimator: the means over seeds of the table."""
    fig = F.new_figure(10.0, 4.8)
    axes = np.array(fig.subplots(1, 2, sharex=True))
    ax_ate, ax_nees = axes
    x = np.arange(len(t.levels), dtype=np.float64)
    for i, e in enumerate(t.estimators):
        style = F.line_style(e)
        for ax, metric in ((ax_ate, ATE), (ax_nees, NEES)):
            F.plot_series_on_axes(ax, x, t.values[metric][i], F.estimator_colour(e), e,
                                  **{**style, "n_markers": len(t.levels)})
    ax_nees.axhline(3.0, color="k", lw=0.8, ls=":", label="expected (3)", zorder=1)
    for ax, metric in ((ax_ate, ATE), (ax_nees, NEES)):
        F.use_log_if_spans_decades(ax, t.values[metric], decades=1.0)
        ax.set_xticks(x, [f"{lv:g}" for lv in t.levels])
        ax.set_xlim(-0.25, len(t.levels) - 0.75)
        ax.set_xlabel(f"{STRESS[t.param]} ({t.param})")
    ax_ate.set_ylabel("ATE RMSE, final [m]")
    ax_nees.set_ylabel("pose ANEES, final")
    ax_ate.set_title("error")
    ax_nees.set_title("consistency")
    figure_legend(fig, axes, list(t.estimators))
    return sink.save(fig, f"robustness_{slug(t.group)}.png",
                     f"ATE and ANEES under {STRESS[t.param]}",
                     f"Means over seeds of the final ATE RMSE (left) and the final pose ANEES "
                     f"(right; 3 for a consistent estimator) of every estimator at each level "
                     f"of the sweep {t.group} ({t.param}). A log scale where the values span "
                     f"more than a decade.")


def stress_section(tables: list[StressTable], sink: FigureSink | None = None
                   ) -> list[dict[str, Any]]:
    """The template's rows: per table {"group", "what", "param", "head", "rows", "sentences",
    "figure"} (figure None without a sink), each row [estimator, then per level the COLUMNS
    values as text]."""
    out = []
    for t in tables:
        cols = [c for c in COLUMNS if np.isfinite(t.values[c[0]]).any()]  # drop empty ones
        head = ["estimator"] + [f"{label} @ {lv:g}" for _, _, label in cols for lv in t.levels]
        rows = []
        for i, e in enumerate(t.estimators):
            if not any(np.isfinite(t.values[m][i]).any() for m, _, _ in cols):
                continue  # every trial of e failed (or has no such metric)
            cells = [e]
            for metric, _, _ in cols:
                for j in range(len(t.levels)):
                    x = float(t.values[metric][i, j])
                    cells.append(fmt(x) if math.isfinite(x) else "\u2014")
            rows.append(cells)
        out.append({"group": t.group, "what": STRESS[t.param], "param": t.param,
                    "head": head, "rows": rows, "sentences": list(t.sentences),
                    "figure": stress_figure(t, sink) if sink is not None else None})
    return out


__all__ = ["COLUMNS", "STRESS", "StressTable", "stress_figure", "stress_section",
           "stress_tables"]
