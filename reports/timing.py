"""Report section: the cost of each step() call against step (median and 95th percentile
over seeds and a window of steps)."""

from __future__ import annotations

import warnings

import numpy as np

from slamcmp.reports import figures as F
from slamcmp.reports.data import Figure, RunData, Scenario
from slamcmp.reports.layout import FigureSink


def timing_figure(data: RunData, sink: FigureSink, sc: Scenario) -> Figure | None:
    """Per-step time: the median (left) and the 95th percentile (middle) of step() over
    seeds and a window of steps, and (right) the cost including finish() amortised over the
    steps, one dot per seed: the only panel where a batch smoother's work shows. Separate
    panels rather than one with shaded bands: the p95 of five estimators overlaps too much
    to read as bands."""
    from slamcmp.reports.verdicts import amortised

    fig = F.new_figure(12.4, 3.9)
    ax_med, ax_p95, ax_tot = fig.subplots(1, 3, width_ratios=[1, 1, 0.75], sharey=True)
    ax_p95.sharex(ax_med)
    drawn, w = False, 1
    for e in sc.estimators:
        T = [sc.trials[(e, s)].run.step_time_s for s in sc.seeds
             if (e, s) in sc.trials and sc.trials[(e, s)].ok]
        if not T:
            continue
        n = min(len(t) for t in T)
        if n == 0:
            continue
        med, p95, w = windowed_time(np.vstack([t[:n] for t in T]))
        steps = np.arange(1, n + 1)
        c = F.estimator_colour(e)
        online = "online" in data.phases_of(sc, e)
        label = e if online else f"{e} (step() only: its work is in finish())"
        F.plot_timing_on_axes(ax_med, steps, med, None, c, label)
        F.plot_timing_on_axes(ax_p95, steps, p95, None, c, label)
        drawn = True
    if not drawn:
        return None
    names = []
    for i, e in enumerate(sc.estimators):
        v = np.array(sorted(amortised(data, sc, e).values()), float)
        v = 1e3 * v[np.isfinite(v)]
        names.append(e)
        if v.size:
            c = F.estimator_colour(e)
            ax_tot.scatter(np.full(v.size, i), v, s=22, facecolors="white", edgecolors=c,
                           linewidths=1.1, zorder=3)
            ax_tot.plot([i - 0.3, i + 0.3], [np.median(v)] * 2, color=c, lw=2.2, zorder=4)
    ax_tot.set_xticks(np.arange(len(names)), names, rotation=30, ha="right")
    ax_tot.set_xlim(-0.6, len(names) - 0.4)
    ax_tot.grid(axis="x", visible=False)
    ax_tot.set_title("incl. finish(), per step")
    ax_tot.yaxis.set_tick_params(labelleft=True)
    ax_med.set_yscale("log")
    for ax in (ax_med, ax_p95):
        ax.set_xlabel("step")
    ax_med.set_ylabel("time [ms]")
    ax_med.set_title("step(): median")
    ax_p95.set_title("step(): 95th percentile")
    fig.legend(*ax_med.get_legend_handles_labels(), loc="outside lower center",
               ncols=min(4, len(names)))
    return sink.save(fig, f"{sc.slug}_time.png", "Cost per step",
                     f"Wall time of each step() call over {len(sc.seeds)} seed(s) and a "
                     f"{w}-step window centred on each step: median (left) and 95th percentile "
                     "(middle). Right: time_total_s (every step() plus finish()) over the "
                     "number of steps, one dot per seed, the bar at their median: a batch "
                     "smoother's work is in finish() and shows only there. Machine: see the "
                     "header; other load on it shows up in the 95th percentile.")


def windowed_time(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Median and 95th percentile of step times A (S seeds, N steps) over the seeds and a
    window of w = max(1, N // 25) steps centred on each step (odd w; NaN-padded at the ends).
    Returns (median (N,), p95 (N,), w)."""
    n = A.shape[1]
    w = max(1, n // 25) | 1
    h = w // 2
    P = np.pad(A.astype(np.float64), ((0, 0), (h, h)), constant_values=np.nan)
    win = np.lib.stride_tricks.sliding_window_view(P, w, axis=1)  # (S, N, w)
    win = np.moveaxis(win, 1, 0).reshape(n, -1)
    with warnings.catch_warnings():  # all-NaN windows (a failed seed) give NaN silently
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmedian(win, axis=1), np.nanpercentile(win, 95, axis=1), w
