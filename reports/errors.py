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
    fig = F.new_figure(5.2 * len(phases), 5.6)
    axes = fig.subplots(2, len(phases), squeeze=False, sharex=True, sharey="row")
    for j, ph in enumerate(phases):
        for e, df in series[ph]:
            c = F.estimator_colour(e)
            F.plot_series_on_axes(axes[0, j], df["step"], col(df, f"{ph}_pos_err_m"), c, e)
            F.plot_series_on_axes(axes[1, j], df["step"],
                                  np.degrees(np.abs(col(df, f"{ph}_head_err_rad"))), c, e)
        for ax in axes[:, j]:
            F.plot_events_on_axes(ax, closures)
        axes[0, j].set_title(f"{ph} estimate")
        axes[1, j].set_xlabel("step")
    axes[0, 0].set_ylabel("position error [m]")
    axes[1, 0].set_ylabel("|heading error| [deg]")
    for row in axes:
        row_log(row, 2.0)
    figure_legend(fig, axes, sc.estimators)
    return sink.save(fig, f"{sc.slug}_errors.png", "Position and heading error",
                     f"Seed {sc.seed}. Error of the online estimate (pose k from data up to k) "
                     "and of the final estimate against step; dashed lines: loop closures.")
