"""Report plot functions: analytic geometry of the ellipses, scale choice, windowed timing."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from slamcmp.reports import figures as F
from slamcmp.reports.timing import windowed_time


def _ax():
    return F.new_figure(3, 3).subplots()


def test_ellipse_axes_are_the_95_percent_contour():
    ax = _ax()
    C = np.array([[[4.0, 0.0], [0.0, 1.0]], [[2.0, 1.0], [1.0, 2.0]]])
    F.plot_ellipses_on_axes(ax, np.array([[1.0, 2.0], [0.0, 0.0]]), C, "#000000")
    (coll,) = ax.collections
    k = chi2.ppf(0.95, 2)
    # EllipseCollection stores half-widths; full widths are 2 sqrt(k lambda)
    np.testing.assert_allclose(2 * coll._widths, [2 * np.sqrt(k * 4), 2 * np.sqrt(k * 3)])
    np.testing.assert_allclose(2 * coll._heights, [2 * np.sqrt(k * 1), 2 * np.sqrt(k * 1)])
    # major axis of the first along x, of the second along the diagonal (45 degrees)
    ang = np.degrees(coll._angles) % 180.0
    np.testing.assert_allclose(ang, [0.0, 45.0], atol=1e-9)
    np.testing.assert_allclose(coll.get_offsets(), [[1.0, 2.0], [0.0, 0.0]])


def test_ellipses_skip_bad_covariances():
    ax = _ax()
    C = np.array([np.eye(2), np.full((2, 2), np.nan), -np.eye(2)])
    F.plot_ellipses_on_axes(ax, np.zeros((3, 2)), C, "#000000")
    (coll,) = ax.collections
    assert len(coll._widths) == 1


@pytest.mark.parametrize(
    ("values", "log"),
    [(np.linspace(1, 50, 200), False), (np.geomspace(1e-3, 1e2, 200), True),
     # a few zero crossings of an error do not force a log scale
     (np.r_[np.linspace(0.5, 2.0, 200), [1e-6, 1e-7]], False)],
)
def test_log_scale_only_when_the_bulk_spans_decades(values, log):
    ax = _ax()
    assert F.use_log_if_spans_decades(ax, values, decades=1.5) is log
    assert (ax.get_yscale() == "log") is log


def test_windowed_time_median_and_p95():
    A = np.vstack([np.arange(1.0, 101.0), np.arange(1.0, 101.0) + 1000.0])  # 2 seeds
    med, p95, w = windowed_time(A)
    assert w == 5  # 100 // 25 = 4 -> odd 5
    # step 50 (index 49): samples 48..52 of both seeds
    win = np.r_[np.arange(48.0, 53.0), np.arange(48.0, 53.0) + 1000.0]
    assert med[49] == pytest.approx(np.median(win))
    assert p95[49] == pytest.approx(np.percentile(win, 95))
    # at the ends the window is cut (NaN padding), not wrapped
    assert med[0] == pytest.approx(np.median(np.r_[1.0, 2.0, 3.0, 1001.0, 1002.0, 1003.0]))
    A[1] = np.nan  # a failed seed
    med, _, _ = windowed_time(A)
    assert med[49] == pytest.approx(50.0)


def test_before_after_and_summary_draw_one_point_per_value():
    ax = _ax()
    F.plot_before_after_on_axes(ax, ["a", "b"], [np.array([1.0, 2.0]), np.array([3.0])],
                                [np.array([0.5, 1.0]), np.array([3.0])], ["#000", "#111"])
    offsets = [c.get_offsets() for c in ax.collections if len(c.get_offsets())]
    assert sum(len(o) for o in offsets) == 6  # 3 before + 3 after
    assert len(ax.texts) == 2  # arrows only where the value changed
    ax = _ax()
    F.plot_anees_summary_on_axes(ax, ["x", "y"], np.array([3.0, 30.0]), np.array([2.0, 2.0]),
                                 np.array([4.0, 4.0]), ["consistent", "optimistic"],
                                 expected=3.0)
    assert ax.get_xscale() == "log"  # 2 .. 30 spans a decade
    # the first name on top
    pos = {t.get_text(): y for t, y in zip(ax.get_yticklabels(), ax.get_yticks(), strict=True)}
    assert pos["x"] > pos["y"]


def test_save_png_is_byte_identical(tmp_path):
    def draw(path):
        fig = F.new_figure(3, 2)
        ax = fig.subplots()
        F.plot_series_on_axes(ax, np.arange(10), np.arange(10) ** 2, "#123456", "s")
        return F.save_png(fig, path).read_bytes()

    a, b = draw(tmp_path / "a.png"), draw(tmp_path / "b.png")
    assert a == b and a[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"Software" not in a and b"Creation" not in a


def test_no_two_estimators_of_a_report_share_a_colour():
    """Names outside the colour table (variants, localization estimators, user estimators)
    get distinct colours, none equal to a table estimator's in the same report; outside the
    block the assignment is gone."""
    names = ["ekf", "isam2-nn", "mcl", "ekf-loc", "isam2", "grid-loc", "fg-loc", "batch-gnc",
             "isam2-jcbb", "fixed-lag", "batch", "ekf-fej", "sliding-window", "my-filter"]
    before = F.estimator_colour("mcl")
    with F.colours_for(names):
        colours = [F.estimator_colour(n) for n in names]
        assert len(set(colours)) == len(names)
        assert F.estimator_colour("ekf") == F.ESTIMATOR_COLOURS["ekf"]
    assert F.estimator_colour("mcl") == before
