"""Report section: NEES of the pose against step (one seed, and the average over seeds with
its Monte Carlo band) and the per-estimator consistency summary. Every band is the suite's
two-sided chi-square interval at ``alpha`` (coverage 1 - alpha)."""

from __future__ import annotations

import numpy as np

from slamcmp.metrics.consistency import chi2_interval
from slamcmp.reports import figures as F
from slamcmp.reports.data import Figure, RunData, Scenario, col
from slamcmp.reports.headline import BOTH, row_phases
from slamcmp.reports.layout import FigureSink, figure_legend, row_log
from slamcmp.reports.text import coverage


def single_run_band(dof: int, alpha: float) -> tuple[float, float]:
    """The (1 - alpha) interval of one NEES value: chi2(dof) quantiles alpha/2, 1 - alpha/2."""
    lo, hi = chi2_interval(dof, alpha)
    return float(lo), float(hi)


def nees_figure(data: RunData, sink: FigureSink, sc: Scenario) -> Figure | None:
    """Pose NEES of the chosen seed with the one-run band; below it (2 seeds or more) the
    average over seeds with its Monte Carlo band."""
    phases, series = data.per_phase(sc, "nees_pose")
    if not phases:
        return None
    cov = coverage(data.alpha)
    closures = data.closures(sc)
    multi = len(sc.seeds) >= 2
    fig = F.new_figure(5.2 * len(phases), 6.0 if multi else 3.4)
    axes = fig.subplots(2 if multi else 1, len(phases), squeeze=False, sharex=True,
                        sharey="row")
    lo1, hi1 = single_run_band(3, data.alpha)
    for j, ph in enumerate(phases):
        ax = axes[0, j]
        steps = None
        for e, df in series[ph]:
            v = col(df, f"{ph}_nees_pose")
            steps = df["step"].to_numpy()
            F.plot_series_on_axes(ax, steps, v, F.estimator_colour(e), e,
                                  **{**F.line_style(e), "lw": 0.9})
        if steps is not None:
            F.plot_band_on_axes(ax, steps, lo1, hi1, label=f"{cov} band, one run (chi2, 3 dof)",
                                hatch="////")
        F.plot_events_on_axes(ax, closures)
        ax.set_title(f"{ph}: NEES of the pose, seed {sc.seed}")
        if multi:
            ax = axes[1, j]
            band = None
            for e in sc.estimators:
                r = data.anees_curve(sc, e, ph, "pose")
                if r is None:
                    continue
                F.plot_series_on_axes(ax, r.steps, r.anees, F.estimator_colour(e), e,
                                      **F.line_style(e))
                if band is None or r.n_runs > band.n_runs:
                    band = r
            if band is not None:
                F.plot_band_on_axes(ax, band.steps, band.lower, band.upper,
                                    label=f"{cov} band, average of {band.n_runs} runs")
            ax.set_title(f"{ph}: average NEES over {len(sc.seeds)} seeds")
            ax.set_ylabel("ANEES (pose, 3 dof)" if j == 0 else "")
        axes[-1, j].set_xlabel("step")
    axes[0, 0].set_ylabel("NEES (pose, 3 dof)")
    for row in axes:
        row_log(row, 1.5)
    figure_legend(fig, axes, sc.estimators)
    return sink.save(fig, f"{sc.slug}_nees.png", "NEES against step",
                     f"NEES of the pose [x, y, theta] of seed {sc.seed} (expected value 3) with "
                     f"the {cov} chi-square band of one run (hatched)"
                     + ("; below, the average over seeds with its Monte Carlo band chi2(3S)/S"
                        if multi else "")
                     + "; dashed lines: loop closures. A log scale is used when the values span "
                     "decades.")


def summary_figure(data: RunData, sink: FigureSink, sc: Scenario) -> Figure | None:
    """Mean pose ANEES per estimator and phase against its bounds, coloured by verdict: the
    cross-seed numbers of metrics.csv; one row for a filter whose online and final estimates
    are the same (the headline's rows)."""
    rows = []
    for e in sc.estimators:
        for rp in row_phases(data, sc, e):
            r = data.cross_seed(sc, e, "online" if rp == BOTH else rp, "pose")
            if r is None or not np.isfinite(r.lower) or not np.isfinite(r.mean):
                continue  # no covariance (e.g. compute_covariance = false): no NEES
            rows.append((f"{e} ({rp})" + (" *" if data.is_oracle(e) else ""), r.mean,
                         r.lower, r.upper, r.verdict))
    if not rows:
        return None
    fig = F.new_figure(6.4, 0.9 + 0.32 * len(rows) + 0.5)
    ax = fig.subplots()
    F.plot_anees_summary_on_axes(ax, [r[0] for r in rows], np.array([r[1] for r in rows]),
                                 np.array([r[2] for r in rows]),
                                 np.array([r[3] for r in rows]), [r[4] for r in rows],
                                 expected=3.0,
                                 bounds_label=f"{coverage(data.alpha)} bounds")
    ax.set_xlabel("mean ANEES of the pose over steps (consistent: 3)")
    return sink.save(fig, f"{sc.slug}_consistency_summary.png", "Consistency summary",
                     f"Mean over steps of the pose ANEES ({len(sc.seeds)} seed(s)) and its "
                     f"{coverage(data.alpha)} chi-square bounds for the average of all runs "
                     "(grey), coloured by verdict. * marks oracle references.")
