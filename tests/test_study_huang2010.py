"""A reduced consistency study on the literature's own setup (issue: consistency beyond FEJ).

`huang2010` (Huang, Mourikis & Roumeliotis, IJRR 2010, as their public simulator sets it:
relative-position measurements, noise on the velocity inputs, one map for every run) shortened
to 300 steps, 20 seeds, with the whole EKF family. What the literature predicts and this test
checks against chi-square bounds: the standard EKF becomes over-confident (above the band)
and leaves it before the estimators that keep the unobservable directions (FEJ, OC, invariant)
or linearise at the truth (ideal); those stay closer to the expected ANEES.
"""

from __future__ import annotations

import math

import pandas as pd
import pytest
from scipy.stats import chi2
from suite_runs import run_suite_text

from slamcmp import store

KEEPERS = ("ekf-fej", "ekf-oc", "ekf-inv", "ekf-ideal")

SUITE = """
summary = "reduced Huang et al. 2010 study (tests)"
root_seed = 2010
seeds = 20

[[scenario]]
name = "huang2010"
source = "huang2010"
overrides = { steps = 300 }

[[estimator]]
name = "ekf"

[[estimator]]
name = "ekf-fej"

[[estimator]]
name = "ekf-oc"

[[estimator]]
name = "ekf-inv"

[[estimator]]
name = "ekf-ideal"
"""


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> pd.DataFrame:
    run = run_suite_text(tmp_path_factory.mktemp("huang"), SUITE, executor="process", jobs=2)
    df = store.load_metrics(run)
    return df[df.seed == "all"]


def _v(df: pd.DataFrame, est: str, metric: str) -> float:
    sel = df[(df.estimator == est) & (df.metric == metric) & (df.phase == "online")]
    assert len(sel) == 1, (est, metric)
    return float(sel.value.iloc[0])


def test_bounds_are_the_chi_square_quantiles_of_20_runs(study: pd.DataFrame) -> None:
    for est in ("ekf", *KEEPERS):
        assert _v(study, est, "anees_pose_upper") == pytest.approx(chi2.ppf(0.975, 60) / 20)
        assert _v(study, est, "anees_pos_lower") == pytest.approx(chi2.ppf(0.025, 40) / 20)
        assert _v(study, est, "anees_head_upper") == pytest.approx(chi2.ppf(0.975, 20) / 20)


def test_standard_ekf_is_over_confident(study: pd.DataFrame) -> None:
    assert _v(study, "ekf", "anees_pose_mean") > _v(study, "ekf", "anees_pose_upper")
    assert _v(study, "ekf", "anees_pose_verdict_code") == 1  # optimistic
    assert not math.isnan(_v(study, "ekf", "anees_pose_first_above_step"))


def test_observability_keeping_filters_are_closer_to_the_band_than_the_ekf(
        study: pd.DataFrame) -> None:
    ekf_pose = _v(study, "ekf", "anees_pose_mean")
    ekf_head = _v(study, "ekf", "anees_head_mean")
    ekf_pos = _v(study, "ekf", "anees_pos_mean")
    for est in KEEPERS:
        assert _v(study, est, "anees_pose_mean") < ekf_pose, est
        assert _v(study, est, "anees_head_mean") < ekf_head, est
        assert _v(study, est, "anees_pos_mean") < ekf_pos, est


def test_fej_oc_and_invariant_stay_with_the_ideal_ekf(study: pd.DataFrame) -> None:
    """The three real estimators that keep the unobservable subspace of dimension 3 are as
    close to the expected ANEES of 3 as the oracle that linearises at the truth (within half
    the standard EKF's distance from it)."""
    d = {e: abs(math.log(_v(study, e, "anees_pose_mean") / 3.0)) for e in ("ekf", *KEEPERS)}
    for est in ("ekf-fej", "ekf-oc", "ekf-inv"):
        assert abs(d[est] - d["ekf-ideal"]) < d["ekf"] / 2, (est, d)
