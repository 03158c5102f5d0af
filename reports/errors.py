"""Report section: position and heading error against step, online and final."""

from __future__ import annotations

import numpy as np

from slamcmp.reports import figures as F
from slamcmp.reports.data import Figure, RunData, Scenario, col
from slamcmp.reports.layout import FigureSink, figure_legend, row_log


def error_figure(data: RunData, sink: FigureSink, sc: Scenario) -> Figure | None:
    """Error of the chosen seed's online and final estimates, one column per phase."""
    phases, series = data.per_phase(sc, "pos_err_m")
    if not phases:
        return None
    closures = data.closures(sc)
    n = max(len(df) for ph in phases for _, df in series[ph])
    w = max(1, n // 40) | 1
    fig = F.new_figure(5.2 * len(phases), 5.6)
    axes = fig.subplots(2, len(phases), squeeze=False, sharex=True, sharey="row")
    for j, ph in enumerate(phases):
        for e, df in series[ph]:
            c = F.estimator_colour(e)
            st = F.line_style(e)
            F.plot_series_on_axes(axes[0, j], df["step"], col(df, f"{ph}_pos_err_m"), c, e,
                                  **st)
            F.plot_series_on_axes(axes[1, j], df["step"],
                                  rolling_mean(np.degrees(np.abs(col(df, f"{ph}_head_err_rad"))),
                                               w), c, e, **st)
        for ax in axes[:, j]:
            F.plot_events_on_axes(ax, closures)
        axes[0, j].set_title(f"{ph} estimate")
        axes[1, j].set_xlabel("step")
    axes[0, 0].set_ylabel("position error [m]")
    axes[1, 0].set_ylabel(f"|heading error| [deg]\n(mean over {w} steps)" if w > 1
                          else "|heading error| [deg]")
    row_log(axes[0], 2.0)  # heading stays linear in degrees: small errors stay readable
    axes[1, 0].set_ylim(bottom=0)
    figure_legend(fig, axes, sc.estimators)
    return sink.save(fig, f"{sc.slug}_errors.png", "Position and heading error",
                     f"Seed {sc.seed}. Error of the online estimate (pose k from data up to k) "
                     "and of the final estimate against step; dashed lines: loop closures. "
                     "Heading error on a linear scale in degrees"
                     + (f", as its mean over a centred {w}-step window (the per-step values "
                        "are too noisy to tell lines apart)" if w > 1 else "") + ".")


def rolling_mean(v: np.ndarray, w: int) -> np.ndarray:
    """Mean of the finite values of v (N,) over a centred window of w (odd) steps, NaN where
    the window holds none."""
    v = np.asarray(v, dtype=np.float64)
    if w <= 1 or v.size == 0:
        return v
    h = w // 2
    ok = np.isfinite(v)
    c0 = np.concatenate([[0.0], np.cumsum(np.where(ok, v, 0.0))])
    c1 = np.concatenate([[0], np.cumsum(ok)])
    i = np.arange(v.size)
    lo, hi = np.clip(i - h, 0, v.size), np.clip(i + h + 1, 0, v.size)
    cnt = c1[hi] - c1[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cnt > 0, (c0[hi] - c0[lo]) / cnt, np.nan)
