"""Figures: plot functions that draw on a given matplotlib Axes from plain arrays or tables.

No pyplot global state: figures are built with :func:`new_figure` (an Agg-backed
``matplotlib.figure.Figure``) and written by :func:`save_png`, which strips timestamps and
software tags from the PNG metadata so building twice gives identical bytes.

Every ``plot_*_on_axes(ax, ...)`` takes plain numpy arrays / pandas tables, never an estimator.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import matplotlib

matplotlib.use("Agg", force=False)

from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

# One colour per estimator, the same in every figure (Okabe-Ito, colour-blind safe).
ESTIMATOR_COLOURS: dict[str, str] = {
    "ekf": "#D55E00",
    "ekf-fej": "#E69F00",
    "ekf-oc": "#B8860B",
    "ekf-inv": "#9467BD",
    "ekf-ideal": "#999999",
    "ekf-loc": "#CC79A7",
    "isam2": "#0072B2",
    "fixed-lag": "#009E73",
    "sliding-window": "#8C564B",
    "batch": "#56B4E9",
}
TRUTH_COLOUR = "#000000"
DEAD_RECKONING_COLOUR = "#7f7f7f"
# Colours for estimators not in the table, handed out in suite order by colours_for() so that
# no two estimators of one report share a colour.
_EXTRA = ["#8C564B", "#17BECF", "#9467BD", "#E377C2", "#7F7F00", "#1F3A93", "#B8860B",
          "#2CA02C", "#A0522D", "#4B0082"]
_ASSIGNED: dict[str, str] = {}


@contextmanager
def colours_for(names: Sequence[str]) -> Iterator[None]:
    """Within the block, the estimators ``names`` (in this order) not in ESTIMATOR_COLOURS get
    the colours of _EXTRA that none of the listed table estimators uses, one each (cycling
    only beyond ten such estimators)."""
    used = {ESTIMATOR_COLOURS[n] for n in names if n in ESTIMATOR_COLOURS}
    pool = [c for c in _EXTRA if c not in used]
    others = [n for n in names if n not in ESTIMATOR_COLOURS]
    saved = dict(_ASSIGNED)
    _ASSIGNED.clear()
    _ASSIGNED.update({n: pool[i % len(pool)] for i, n in enumerate(others)})
    try:
        yield
    finally:
        _ASSIGNED.clear()
        _ASSIGNED.update(saved)


# A dash pattern, marker and width per estimator, so lines that coincide (isam2 online under
# fixed-lag, isam2 final under batch) stay visible: wide solid lines drawn first, narrower
# dashed ones over them, hollow markers spread along each line.
_LINE_STYLES: dict[str, tuple[object, str | None, float, int]] = {
    "ekf": ("-", None, 1.5, 3),
    "ekf-fej": ((0, (5, 2)), "v", 1.3, 4),
    "ekf-ideal": ((0, (1, 1.4)), "D", 1.3, 5),
    "ekf-loc": ("-.", "P", 1.3, 4),
    "isam2": ("-", "o", 2.6, 2),
    "fixed-lag": ((0, (4, 1.6)), "s", 1.4, 6),
    "sliding-window": ((0, (6, 1.5, 1, 1.5)), "X", 1.3, 6),
    "batch": ((0, (1.5, 1.2)), "^", 1.5, 7),
}
_EXTRA_DASHES = ((0, (3, 1, 1, 1)), (0, (7, 2)), (0, (2, 2)), "-.", (0, (5, 1, 1, 1, 1, 1)))


def line_style(name: str) -> dict[str, object]:
    """Keyword arguments of :func:`plot_series_on_axes` that tell estimator ``name``'s line
    apart from the others: ls, marker, lw, zorder (stable for names not in the table)."""
    ls, marker, lw, z = _LINE_STYLES.get(name, (
        _EXTRA_DASHES[sum(map(ord, name)) % len(_EXTRA_DASHES)],
        MAP_MARKERS[sum(map(ord, name)) % len(MAP_MARKERS)], 1.3, 6))
    return {"ls": ls, "marker": marker, "lw": lw, "zorder": z}


def estimator_colour(name: str) -> str:
    """The colour of an estimator: the table's, else the one colours_for() gave it, else a
    stable fallback from its name."""
    if name in ESTIMATOR_COLOURS:
        return ESTIMATOR_COLOURS[name]
    if name in _ASSIGNED:
        return _ASSIGNED[name]
    return _EXTRA[sum(map(ord, name)) % len(_EXTRA)]


def new_figure(width_in: float = 6.4, height_in: float = 4.8, dpi: int = 120) -> Figure:
    """A figure with an Agg canvas attached, outside pyplot."""
    fig = Figure(figsize=(width_in, height_in), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_png(fig: Figure, path: Path) -> Path:
    """Save a PNG with no timestamp or version metadata (byte-identical rebuilds)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", metadata={"Software": None})
    return path


# --------------------------------------------------------------------------------------------
# Report figures (the section modules of slamcmp.reports compose them). Each draws on the
# Axes it is given, from plain arrays; none creates a figure or touches pyplot state.
# --------------------------------------------------------------------------------------------

import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.collections import EllipseCollection  # noqa: E402
from matplotlib.ticker import FuncFormatter, NullFormatter  # noqa: E402

MAP_MARKERS = ("o", "s", "^", "D", "v", "P", "X")  # landmarks of maps drawn over each other

# Paper style for report figures: applied with matplotlib.rc_context around figure building.
PAPER_RC: dict[str, object] = {
    "font.size": 10.0,
    "axes.titlesize": 10.5,
    "axes.labelsize": 10.0,
    "xtick.labelsize": 9.0,
    "ytick.labelsize": 9.0,
    "legend.fontsize": 8.5,
    "legend.framealpha": 0.85,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.6,
    "lines.linewidth": 1.4,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "svg.hashsalt": "slamcmp",
}
CHI2_2DOF_95 = 5.991464547107979  # chi2.ppf(0.95, 2): 95% ellipse of a 2D Gaussian
# Verdicts of slamcmp.metrics.consistency (optimistic = over-confident).
VERDICT_COLOURS: dict[str, str] = {
    "consistent": "#009E73",
    "optimistic": "#D55E00",
    "pessimistic": "#0072B2",
    "undefined": "#999999",
}
BAND_COLOUR = "#9e9e9e"
# Loop-closure markers in report figures: purple, a colour no estimator uses.
EVENT_COLOUR = "#6a3d9a"


def plot_ellipses_on_axes(
    ax: Axes,
    means: np.ndarray,
    covs: np.ndarray,
    colour: str,
    *,
    chi2_value: float = CHI2_2DOF_95,
    linewidth: float = 0.8,
    alpha: float = 0.9,
) -> None:
    """Covariance ellipses {p : (p - m)^T C^-1 (p - m) = chi2_value} (95% by default).

    means (K, 2) [m]; covs (K, 2, 2) [m^2]. Rows with a non-finite or non-positive-definite
    covariance are skipped.
    """
    means = np.asarray(means, dtype=np.float64).reshape(-1, 2)
    covs = np.asarray(covs, dtype=np.float64).reshape(-1, 2, 2)
    good = np.all(np.isfinite(means), axis=1) & np.all(np.isfinite(covs), axis=(1, 2))
    if not np.any(good):
        return
    m, C = means[good], covs[good]
    C = 0.5 * (C + np.transpose(C, (0, 2, 1)))
    w, V = np.linalg.eigh(C)  # ascending eigenvalues, eigenvectors as columns
    keep = w[:, 0] > 0.0
    if not np.any(keep):
        return
    m, w, V = m[keep], w[keep], V[keep]
    # full axis lengths 2 sqrt(chi2 lambda); angle of the major axis (last eigenvector)
    major = 2.0 * np.sqrt(chi2_value * w[:, 1])
    minor = 2.0 * np.sqrt(chi2_value * w[:, 0])
    angle = np.degrees(np.arctan2(V[:, 1, 1], V[:, 0, 1]))
    ax.add_collection(
        EllipseCollection(
            major, minor, angle, units="xy", offsets=m, offset_transform=ax.transData,
            facecolors="none", edgecolors=colour, linewidths=linewidth, alpha=alpha,
        )
    )


def plot_truth_on_axes(
    ax: Axes,
    poses: np.ndarray | None,
    landmarks: np.ndarray | None,
    *,
    label: str = "ground truth",
) -> None:
    """Ground-truth trajectory (N+1, 3) as a thin black line and landmarks (M, 2) as crosses."""
    if poses is not None and np.isfinite(poses).any():
        ax.plot(poses[:, 0], poses[:, 1], color=TRUTH_COLOUR, lw=0.9, label=label, zorder=2)
    if landmarks is not None and len(landmarks):
        ax.scatter(
            landmarks[:, 0], landmarks[:, 1], marker="x", s=22, color=TRUTH_COLOUR, lw=0.9,
            label="true landmarks", zorder=3,
        )


def plot_estimate_on_axes(
    ax: Axes,
    poses: np.ndarray | None,
    landmarks: np.ndarray,
    colour: str,
    label: str,
    *,
    pose_covs: np.ndarray | None = None,
    landmark_covs: np.ndarray | None = None,
    pose_every: int = 0,
    ellipses: bool = True,
    marker: str = "o",
    hollow: bool = False,
) -> None:
    """One estimator's trajectory (N+1, 3) and map (M, 2) with 95% ellipses.

    pose_every > 0 draws the ellipse of every pose_every-th pose (a subsample); landmarks get
    an ellipse each when landmark_covs (M, 2, 2) is given. ``marker`` / ``hollow`` tell maps
    apart when several are drawn over each other.
    """
    if poses is not None and np.isfinite(poses).any():
        ax.plot(poses[:, 0], poses[:, 1], color=colour, lw=1.2, label=f"{label} trajectory",
                zorder=4)
        if ellipses and pose_covs is not None and pose_every > 0:
            idx = np.arange(0, poses.shape[0], pose_every)
            plot_ellipses_on_axes(ax, poses[idx, :2], pose_covs[idx, :2, :2], colour,
                                  linewidth=0.7, alpha=0.7)
    if len(landmarks):
        if hollow:
            ax.scatter(landmarks[:, 0], landmarks[:, 1], s=34, marker=marker, facecolors="none",
                       edgecolors=colour, linewidths=1.1, label=f"{label} landmarks", zorder=5)
        else:
            ax.scatter(landmarks[:, 0], landmarks[:, 1], s=12, marker=marker, color=colour,
                       edgecolors="none", label=f"{label} landmarks", zorder=5)
        if ellipses and landmark_covs is not None:
            plot_ellipses_on_axes(ax, landmarks, landmark_covs, colour)


ERROR_CMAP = "plasma"


def plot_error_track_on_axes(ax: Axes, poses: np.ndarray, truth: np.ndarray, norm: object,
                             *, lw: float = 2.2, cmap: str = ERROR_CMAP) -> object:
    """The estimated trajectory poses (N+1, 3) coloured by its position error against truth
    (N+1, 3) [m] on the shared colour scale ``norm``; returns the LineCollection (for a
    colour bar). Segments with a non-finite end are left out."""
    from matplotlib.collections import LineCollection

    p = np.asarray(poses, dtype=np.float64)[:, :2]
    t = np.asarray(truth, dtype=np.float64)[:, :2]
    n = min(len(p), len(t))
    p, t = p[:n], t[:n]
    err = np.hypot(*(p - t).T)
    seg = np.stack([p[:-1], p[1:]], axis=1)
    keep = np.all(np.isfinite(seg), axis=(1, 2))
    mid = 0.5 * (err[:-1] + err[1:])
    lc = LineCollection(seg[keep], cmap=cmap, norm=norm, linewidths=lw, zorder=4,
                        capstyle="round")
    lc.set_array(mid[keep])
    ax.add_collection(lc)
    return lc


def plot_closure_points_on_axes(ax: Axes, xy: np.ndarray, *, label: str = "loop closure") -> None:
    """Mark loop-closure events at the (true) robot positions xy (C, 2)."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if len(xy):
        ax.scatter(xy[:, 0], xy[:, 1], marker="*", s=90, color=EVENT_COLOUR,
                   edgecolors="white", linewidths=0.5, label=label, zorder=6)


def plot_events_on_axes(ax: Axes, steps: Sequence[int] | np.ndarray,
                        *, label: str = "loop closure") -> None:
    """Vertical dashed lines at the given steps (one legend entry)."""
    for i, s in enumerate(np.asarray(steps).ravel()):
        ax.axvline(float(s), color=EVENT_COLOUR, ls="--", lw=0.8, alpha=0.7,
                   label=label if i == 0 else None, zorder=1)


def plot_band_on_axes(ax: Axes, x: np.ndarray, lower: np.ndarray | float,
                      upper: np.ndarray | float, *, label: str, colour: str = BAND_COLOUR,
                      alpha: float = 0.25, hatch: str | None = None) -> None:
    """A shaded band lower..upper against x (scalars give a constant band); ``hatch``
    draws it hatched instead (to tell two kinds of band apart)."""
    x = np.asarray(x, dtype=np.float64)
    lo = np.broadcast_to(np.asarray(lower, dtype=np.float64), x.shape)
    hi = np.broadcast_to(np.asarray(upper, dtype=np.float64), x.shape)
    if hatch:
        ax.fill_between(x, lo, hi, facecolor="none", edgecolor=colour, hatch=hatch, lw=0,
                        label=label, zorder=0)
    else:
        ax.fill_between(x, lo, hi, color=colour, alpha=alpha, lw=0, label=label, zorder=0)


def plot_series_on_axes(ax: Axes, x: np.ndarray, y: np.ndarray, colour: str, label: str,
                        *, lw: float = 1.3, ls: object = "-", alpha: float = 1.0,
                        marker: str | None = None, zorder: float = 3,
                        n_markers: int = 10) -> None:
    """A line y(x); NaNs leave gaps. ``marker``: about ``n_markers`` hollow markers along
    the line, at points shifted by the line's zorder so two lines' markers do not stack."""
    kw: dict[str, object] = {}
    n = len(np.asarray(x))
    if marker and n:
        every = max(1, n // max(1, n_markers))
        kw = {"marker": marker, "markevery": (int(zorder * every // 7) % every, every),
              "ms": 4.5, "mfc": "white", "mew": 1.0}
    ax.plot(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64), color=colour,
            lw=lw, ls=ls, alpha=alpha, label=label, zorder=zorder, **kw)


def use_log_if_spans_decades(ax: Axes, values: np.ndarray, *, decades: float = 1.5,
                             axis: str = "y") -> bool:
    """Switch ``axis`` to a log scale when the positive finite values span > ``decades``.

    For 20 values or more the span is measured between the 2nd and 98th percentiles, so a few
    near-zero values (an error crossing zero) do not force a log scale; on a log scale the
    lower limit is kept within 1.5 decades below the low end of that span.
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[np.isfinite(v) & (v > 0)]
    if v.size < 2:
        return False
    # few values (a summary): their full range; many (a series): the bulk
    lo, hi = (v.min(), v.max()) if v.size < 20 else np.percentile(v, [2.0, 98.0])
    if lo <= 0 or np.log10(max(hi, v.max()) / lo) <= decades:
        return False
    a, b = max(v.min(), lo / 10**1.5) / 1.2, v.max() * 1.5
    if axis == "y":
        ax.set_yscale("log")
        ax.set_ylim(bottom=a, top=b)
        _plain_log_labels(ax.yaxis, np.log10(b / a))
    else:
        ax.set_xscale("log")
        ax.set_xlim(left=a, right=b)
        _plain_log_labels(ax.xaxis, np.log10(b / a))
    return True


def _plain_log_labels(axis, decades: float) -> None:
    """Log-axis labels as plain numbers (0.5, 2, 10) rather than 2 x 10^0; over a short span
    the 2 and 5 multiples are labelled too."""
    def plain(v: float, _pos: object = None) -> str:
        return f"{v:g}" if 1e-3 <= abs(v) < 1e4 else f"{v:.0e}"

    def minor(v: float, _pos: object = None) -> str:
        lead = round(v / 10 ** np.floor(np.log10(v)), 6) if v > 0 else 0
        return plain(v) if decades < 2.5 and lead in (2.0, 5.0) else ""

    axis.set_major_formatter(FuncFormatter(plain))
    axis.set_minor_formatter(FuncFormatter(minor))


def plot_anees_summary_on_axes(
    ax: Axes,
    names: Sequence[str],
    anees: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    verdicts: Sequence[str],
    *,
    expected: float,
    bounds_label: str = "95% bounds",
) -> None:
    """ANEES per estimator (one row each) with its interval, coloured by verdict.

    names (E,); anees, lower, upper (E,) (unitless); expected: the value of a consistent
    estimator (the dof); bounds_label: the legend entry of the intervals (say their
    coverage, 1 - alpha). Log x-axis when the values span decades.
    """
    y = np.arange(len(names))[::-1]
    for yi, a, lo, hi, v in zip(y, anees, lower, upper, verdicts, strict=True):
        c = VERDICT_COLOURS.get(v, VERDICT_COLOURS["undefined"])
        ax.plot([lo, hi], [yi, yi], color=BAND_COLOUR, lw=6, alpha=0.5, solid_capstyle="butt")
        if np.isfinite(a):
            ax.scatter([a], [yi], s=55, color=c, zorder=4, edgecolors="black", linewidths=0.5)
    ax.axvline(expected, color="black", lw=0.8, ls=":")
    ax.set_yticks(y, list(names))
    ax.grid(axis="y", visible=False)
    vals = np.concatenate([np.asarray(anees, float), np.asarray(lower, float),
                           np.asarray(upper, float)])
    use_log_if_spans_decades(ax, vals, decades=1.0, axis="x")
    handles = [ax.scatter([], [], s=55, color=VERDICT_COLOURS.get(k, "#999999"), edgecolors="black",
                          linewidths=0.5, label=k) for k in sorted(set(verdicts))]
    handles.append(ax.plot([], [], color=BAND_COLOUR, lw=6, alpha=0.5, label=bounds_label)[0])
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def plot_before_after_on_axes(
    ax: Axes,
    names: Sequence[str],
    before: Sequence[np.ndarray],
    after: Sequence[np.ndarray],
    colours: Sequence[str],
    labels: tuple[str, str] = ("just before", "just after"),
) -> None:
    """Value just before (hollow) and just after (filled) each closure, grouped by estimator
    (``labels``: the legend entries of the two).

    before[i], after[i] (C,): the values of estimator i at the C closures; an arrow joins each
    pair. Log y-axis when the values span decades.
    """
    allv: list[np.ndarray] = []
    for i, (b, a, c) in enumerate(zip(before, after, colours, strict=True)):
        b, a = np.asarray(b, float), np.asarray(a, float)
        n = len(b)
        xs = i + (np.arange(n) - (n - 1) / 2.0) * (0.6 / max(n, 1))
        for x, vb, va in zip(xs, b, a, strict=True):
            if np.isfinite(vb) and np.isfinite(va) and abs(va - vb) > 0.02 * max(abs(vb), 1e-12):
                ax.annotate("", xy=(x, va), xytext=(x, vb),
                            arrowprops={"arrowstyle": "->", "color": c, "lw": 1.0})
        ax.scatter(xs, b, s=30, facecolors="white", edgecolors=c, linewidths=1.2, zorder=4)
        ax.scatter(xs, a, s=30, color=c, zorder=4)
        allv += [b, a]
    ax.set_xticks(np.arange(len(names)), list(names), rotation=20, ha="right")
    ax.set_xlim(-0.6, len(names) - 0.4)
    ax.grid(axis="x", visible=False)
    if allv:
        use_log_if_spans_decades(ax, np.concatenate(allv), decades=1.0)
    ax.scatter([], [], s=30, facecolors="white", edgecolors="black", label=labels[0])
    ax.scatter([], [], s=30, color="black", label=labels[1])
    ax.legend(loc="best")


def plot_timing_on_axes(ax: Axes, steps: np.ndarray, median_s: np.ndarray,
                        p95_s: np.ndarray | None, colour: str, label: str) -> None:
    """Per-step time [s] against step: the median line and a band up to the 95th percentile."""
    steps = np.asarray(steps, dtype=np.float64)
    ms = 1e3 * np.asarray(median_s, dtype=np.float64)
    ax.plot(steps, ms, color=colour, lw=1.4, label=label, zorder=3)
    if p95_s is not None:
        hi = 1e3 * np.asarray(p95_s, dtype=np.float64)
        ax.fill_between(steps, ms, hi, color=colour, alpha=0.12, lw=0, zorder=2)
        ax.plot(steps, hi, color=colour, lw=0.6, ls=":", zorder=2)


def plot_scaling_on_axes(ax: Axes, x: np.ndarray, t_s: np.ndarray, colour: str, label: str,
                         *, exponent: float | None = None, prefactor: float | None = None) -> None:
    """Log-log time [s] against size x; the fitted power law t = a x^b dashed, b in the legend."""
    x = np.asarray(x, dtype=np.float64)
    t = np.asarray(t_s, dtype=np.float64)
    fitted = exponent is not None and np.isfinite(exponent)
    text = f"{label} (b = {exponent:.2f})" if fitted else label
    ax.plot(x, 1e3 * t, "o-", color=colour, lw=1.2, ms=4, label=text, zorder=3)
    if exponent is not None and prefactor is not None and np.isfinite(exponent):
        xx = np.geomspace(x.min(), x.max(), 50)
        ax.plot(xx, 1e3 * prefactor * xx**exponent, ls="--", color=colour, lw=0.8, zorder=2)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(x, [f"{v:g}" for v in x])
    ax.xaxis.set_minor_formatter(NullFormatter())
