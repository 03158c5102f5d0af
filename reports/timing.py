"""Report section: the cost of each step() call against step (median and 95th percentile
over seeds and a window of steps)."""

from __future__ import annotations

import warnings

import numpy as np

from slamcmp.reports import figures as F
from slamcmp.reports.data import Figure, Scenario
from slamcmp.reports.layout import FigureSink


def timing_figure(sink: FigureSink, sc: Scenario) -> Figure | None:
    """Per-step time: the median (left) and the 95th percentile (right) over seeds and a
    window of steps. Two panels rather than one with shaded bands: the p95 of five
    estimators overlaps too much to read as bands."""
    fig = F.new_figure(10.4, 3.9)
    ax_med, ax_p95 = fig.subplots(1, 2, sharex=True, sharey=True)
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
        F.plot_timing_on_axes(ax_med, steps, med, None, c, e)
        F.plot_timing_on_axes(ax_p95, steps, p95, None, c, e)
        drawn = True
    if not drawn:
        return None
    ax_med.set_yscale("log")
    for ax in (ax_med, ax_p95):
        ax.set_xlabel("step")
    ax_med.set_ylabel("time of step() [ms]")
    ax_med.set_title("median")
    ax_p95.set_title("95th percentile")
    fig.legend(*ax_med.get_legend_handles_labels(), loc="outside right upper")
    return sink.save(fig, f"{sc.slug}_time.png", "Cost per step",
                     f"Wall time of each step() call over {len(sc.seeds)} seed(s) and a "
                     f"{w}-step window centred on each step: median (left) and 95th percentile "
                     "(right). A batch smoother does its work in finish(), which this figure "
                     "leaves out (see time_finish_s in metrics.csv). Machine: see the header; "
                     "other load on it shows up in the 95th percentile.")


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
