"""Report section: loop closures, drawn as the metric measures them.

``loop_err_drop_ratio`` (:mod:`slamcmp.metrics.loop_closure`) compares the mean online
position error over the w steps before a closure at step c (c-w .. c-1) with the mean over the
w steps from it (c .. c+w-1), w the suite's ``[metrics] closure_window`` (10 by default), and
takes the median of 1 - after / before over closures. The figure shows exactly that, for the
chosen seed: left, the online error around each closure with the two windows shaded and their
means drawn over them; right, the window means of the error and of the claimed position sigma
(sqrt of the mean trace of P_xy) before and after every closure. :func:`closure_windows`
computes the means from the step table and the caption prints the resulting drop ratio, which
is the metrics.csv value of that seed (a test holds them together).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from slamcmp.metrics.loop_closure import window_means
from slamcmp.reports import figures as F
from slamcmp.reports.data import Figure, RunData, Scenario, col, has
from slamcmp.reports.layout import FigureSink
from slamcmp.reports.text import fmt

WINDOW_LABELS = ("mean before", "mean after")


def closure_window(data: RunData) -> int:
    """The suite's closure window (manifest config.metrics.closure_window, else the metric's
    default)."""
    from slamcmp.metrics.evaluate import MetricOptions

    default = next(f.default for f in dataclasses.fields(MetricOptions)
                   if f.name == "closure_window")
    w = ((data.manifest.get("config") or {}).get("metrics") or {}).get("closure_window",
                                                                         default)
    return int(w)


@dataclass(frozen=True)
class Windows:
    """Window means at C closures: err_before / err_after (C,) [m], trace_before /
    trace_after (C,) [m^2], drop (C,) = 1 - err_after / err_before (NaN when before is 0)."""

    err_before: np.ndarray
    err_after: np.ndarray
    trace_before: np.ndarray
    trace_after: np.ndarray

    @property
    def drop(self) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(self.err_before > 0, 1.0 - self.err_after / self.err_before,
                            np.nan)

    def median_drop(self) -> float:
        d = self.drop[np.isfinite(self.drop)]
        return float(np.median(d)) if d.size else float("nan")


def closure_windows(steps: np.ndarray, err: np.ndarray, trace: np.ndarray,
                    closures: np.ndarray, window: int) -> Windows:
    """Window means as the metric takes them (:func:`slamcmp.metrics.loop_closure.window_means`,
    N the last step); steps (K,) step numbers of the rows of err / trace (K,)."""
    steps = np.asarray(steps, int)
    n = int(steps.max(initial=0))

    def by_step(v: np.ndarray) -> np.ndarray:
        out = np.full(n + 1, np.nan)
        out[steps] = v
        return out

    e, t = by_step(err), by_step(trace)
    arr = np.array([window_means(e, int(c), window) + window_means(t, int(c), window)
                    for c in np.asarray(closures, int)], float).reshape(-1, 4)
    return Windows(arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3])


def seed_windows(data: RunData, sc: Scenario, e: str, window: int) -> Windows | None:
    """The windows of estimator ``e`` in the chosen seed (None without an online error)."""
    df = data.seed_steps(sc, e)
    closures = data.closures(sc)
    if df is None or not has(df, "online_pos_err_m") or not len(closures):
        return None
    return closure_windows(df["step"].to_numpy(), col(df, "online_pos_err_m"),
                           col(df, "online_cov_trace_pos_m2"), closures, window)


def closure_figure(data: RunData, sink: FigureSink, sc: Scenario) -> Figure | None:
    """The closure figure of the module docstring (None without closures or online error)."""
    closures = data.closures(sc)
    if not len(closures):
        return None
    w = closure_window(data)
    names, wins = [], []
    for e in sc.estimators:
        win = seed_windows(data, sc, e, w)
        if win is not None:
            names.append(e)
            wins.append(win)
    if not names:
        return None
    cols = [F.estimator_colour(e) for e in names]
    fig = F.new_figure(12.0, 4.0)
    ax0, ax1, ax2 = fig.subplots(1, 3, width_ratios=[1.5, 1, 1])
    _trace_panel(ax0, data, sc, names, closures, w)
    F.plot_before_after_on_axes(ax1, names, [x.err_before for x in wins],
                                [x.err_after for x in wins], cols, labels=WINDOW_LABELS)
    F.plot_before_after_on_axes(ax2, names, [np.sqrt(x.trace_before) for x in wins],
                                [np.sqrt(x.trace_after) for x in wins], cols,
                                labels=WINDOW_LABELS)
    ax1.set_ylabel("mean position error [m]")
    ax2.set_ylabel(r"$\sqrt{\mathrm{mean\ tr}\,P_{xy}}$ (claimed sigma) [m]")
    ax1.set_title(f"error: mean over {w} steps")
    ax2.set_title(f"claimed uncertainty: over {w} steps")
    drops = ", ".join(f"{e} {fmt(x.median_drop())}" for e, x in zip(names, wins, strict=True))
    listed = ", ".join(str(c) for c in closures[:10]) + (" ..." if len(closures) > 10 else "")
    return sink.save(
        fig, f"{sc.slug}_closures.png", f"Loop closure: {w} steps before vs {w} steps after",
        f"Seed {sc.seed}, online estimate, {len(closures)} closure(s) at step(s) {listed}. "
        f"Before = mean over steps c-{w} .. c-1, after = mean over steps c .. c+{w - 1} (the "
        f"closure window of loop_err_drop_ratio). Left: the online position error around "
        f"the first closure, the two windows shaded and their means as thick segments. Middle "
        f"and right: the window means before (hollow) and after (filled) every closure. Error "
        f"drop 1 - after / before (median over closures) in this seed: {drops}; the headline "
        "shows the same metric averaged over seeds.")


def _trace_panel(ax, data: RunData, sc: Scenario, names: list[str], closures: np.ndarray,
                 w: int) -> None:
    c = int(closures[0])
    lo, hi = max(1, c - 2 * w), c + 2 * w - 1
    ax.axvspan(max(1, c - w) - 0.5, c - 0.5, color="#bbbbbb", alpha=0.35, lw=0,
               label="before window")
    ax.axvspan(c - 0.5, c + w - 0.5, color="#e5d8f0", alpha=0.6, lw=0, label="after window")
    F.plot_events_on_axes(ax, [c])
    for e in names:
        df = data.seed_steps(sc, e)
        st = df["step"].to_numpy()
        keep = (st >= lo) & (st <= hi)
        err = col(df, "online_pos_err_m")
        win = closure_windows(st, err, col(df, "online_cov_trace_pos_m2"), np.array([c]), w)
        colour = F.estimator_colour(e)
        F.plot_series_on_axes(ax, st[keep], err[keep], colour, e,
                              **{**F.line_style(e), "lw": 1.0, "n_markers": 6})
        ax.plot([max(1, c - w) - 0.5, c - 0.5], [win.err_before[0]] * 2, color=colour, lw=3,
                alpha=0.6, solid_capstyle="butt")
        ax.plot([c - 0.5, c + w - 0.5], [win.err_after[0]] * 2, color=colour, lw=3,
                alpha=0.6, solid_capstyle="butt")
    ax.set_xlabel("step")
    ax.set_ylabel("online position error [m]")
    ax.set_title(f"around the closure at step {c}")
    h, lab = ax.get_legend_handles_labels()
    ax.figure.legend(h, lab, loc="outside lower center", ncols=min(8, len(lab)))
