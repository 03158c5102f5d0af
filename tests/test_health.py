"""Health without ground truth (slamcmp.metrics.health): the diverged flag, its reasons and
limits, and Victoria Park's EKF flagged, counted and shown on the report's first screen."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from slamcmp.datasets.catalogue import generate
from slamcmp.estimators.base import failed_run
from slamcmp.metrics import health
from slamcmp.metrics.evaluate import evaluate


def _no_truth(sc):
    return dataclasses.replace(sc, poses_true=None, landmarks_true=None)


def _run(sc, n_gated=0, nis=None, assoc="known"):
    """A finished run stand-in with the fields the health check reads."""
    base = failed_run("ekf", {"association": assoc}, sc, "x")
    nis = np.zeros(0) if nis is None else np.asarray(nis, dtype=float)
    return dataclasses.replace(base, status="ok", message="", n_gated=n_gated, nis=nis,
                               nis_dof=np.full(nis.size, 2, dtype=np.int64))


@pytest.fixture(scope="module")
def scenario():
    return generate("loop", 0, overrides={"steps": 40, "sensor.spurious_rate": 1.0})


def test_gated_share_counts_what_the_estimator_was_given(scenario):
    ids = scenario.observations.landmark_id
    real = int((ids >= 0).sum())
    assert health.gated_share(scenario, _run(scenario, n_gated=real // 2)) == \
        pytest.approx((real // 2) / real)  # known ids: clutter is not given
    assert health.gated_share(scenario, _run(scenario, n_gated=10, assoc="nn")) == \
        pytest.approx(10 / ids.size)  # without ids, every detection is given


def test_diverged_by_gating_or_by_nis_and_healthy_otherwise(scenario):
    sc = _no_truth(scenario)
    real = int((sc.observations.landmark_id >= 0).sum())
    rng = np.random.default_rng(0)
    honest = rng.chisquare(2, size=400)
    h = health.assess(sc, _run(sc, n_gated=real // 10, nis=honest))
    assert h is not None and not h.diverged and h.reasons == ()
    assert 0.9 < h.nis_inside < 0.99
    h = health.assess(sc, _run(sc, n_gated=int(0.6 * real), nis=honest))
    assert h.diverged and len(h.reasons) == 1 and "gated out 60 %" in h.reasons[0]
    wild = 20.0 * honest  # NIS 20x its distribution: most updates above their interval
    h = health.assess(sc, _run(sc, nis=wild))
    assert h.diverged and "NIS inside its 95 % interval" in h.reasons[0]
    inside = np.mean((wild > chi2.ppf(0.025, 2)) & (wild < chi2.ppf(0.975, 2)))
    assert h.nis_inside == pytest.approx(inside) and inside < 0.5
    # a mis-specified but working filter (NIS per dof 1.5) is not flagged
    assert not health.assess(sc, _run(sc, nis=1.5 * honest)).diverged
    # the limits are the documented ones: one half
    assert health.GATED_LIMIT == 0.5 and health.NIS_INSIDE_LIMIT == 0.5


def test_no_verdict_with_ground_truth_or_for_a_failed_run(scenario):
    assert health.assess(scenario, _run(scenario, n_gated=10**6)) is None
    sc = _no_truth(scenario)
    assert health.assess(sc, failed_run("ekf", {}, sc, "boom")) is None
    rows = evaluate(sc, _run(sc, n_gated=10**4), scenario_name="t", seed=0)
    got = {r["metric"]: r["value"] for r in rows}
    assert got["diverged"] == 1.0 and got["gated_share"] > 1
    rows = evaluate(scenario, _run(scenario), scenario_name="t", seed=0)
    assert "diverged" not in {r["metric"] for r in rows}  # with truth: errors judge it
    assert math.isfinite({r["metric"]: r["value"] for r in rows}["gated_share"])


def test_victoria_park_ekf_is_flagged_diverged_on_the_first_screen(tmp_path: Path):
    from slamcmp.runner import run_suite

    suite = tmp_path / "vp.toml"
    suite.write_text('seeds = 1\n[[scenario]]\nname = "victoria"\nsource = "data:victoria"\n'
                     '[[estimator]]\nname = "ekf"\n')
    res = run_suite(suite, out=tmp_path / "r", jobs=1, progress="none")
    assert res.n_diverged == 1 and res.n_failed == 0
    assert "0 failed, 1 diverged" in res.summary_line()
    page = (tmp_path / "r" / "report" / "index.html").read_text()
    warn = page.find('id="diverged-warning"')
    assert 0 < warn < page.find('id="headline"')  # before anything else of the report
    assert "ekf on victoria: gated out" in page and "diverged-table" in page
    assert "NIS / dof" in page and "gated [%]" in page  # the health columns of the headline
