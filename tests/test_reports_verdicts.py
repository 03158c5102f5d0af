"""The statistics and sentences of the report's verdicts (slamcmp.reports.stats,
slamcmp.reports.verdicts) on hand-made numbers, and the Huang et al. sentence only on a
suite built for that study."""

from __future__ import annotations

import math

import pytest
from scipy import stats as st

from slamcmp.reports.consistency import huang_study, ordering_sentences
from slamcmp.reports.stats import paired, rank
from slamcmp.reports.verdicts import accuracy_sentence


def test_paired_interval_and_sign_counts():
    a = {0: 1.0, 1: 2.0, 2: 3.0, 3: 4.0}
    b = {0: 1.5, 1: 2.7, 2: 3.4, 3: 4.9, 7: 0.0}  # seed 7: b only, left out
    p = paired(a, b)
    d = [-0.5, -0.7, -0.4, -0.9]
    m = sum(d) / 4
    sd = math.sqrt(sum((x - m) ** 2 for x in d) / 3)
    half = st.t.ppf(0.975, 3) * sd / 2
    assert (p.n, p.a_lower, p.b_lower) == (4, 4, 0)
    assert p.mean_diff == pytest.approx(m)
    assert (p.lo, p.hi) == pytest.approx((m - half, m + half))
    assert p.p_sign == pytest.approx(0.125)
    assert p.a_better and not p.b_better
    one = paired({0: 1.0}, {0: 2.0})
    assert one.n == 1 and not one.a_better and math.isnan(one.lo)


def test_rank_leaders_and_separation():
    r = rank({"a": {0: 1.0, 1: 1.1, 2: 1.2}, "b": {0: 1.01, 1: 1.12, 2: 1.19},
              "c": {0: 3.0, 1: 3.1, 2: 3.3}})
    assert r.order == ("a", "b", "c") and r.best == "a"
    assert r.leaders == ("a", "b") and r.separated and r.marked == ("a", "b")
    assert r.beaten() == ("c",)
    noisy = rank({"a": {0: 1.0, 1: 3.0}, "b": {0: 2.0, 1: 2.5}})
    assert noisy.leaders == ("a", "b") and not noisy.separated and noisy.marked == ()
    hi = rank({"a": {0: 0.9, 1: 0.8, 2: 0.85}, "b": {0: 0.1, 1: 0.2, 2: 0.15}},
              higher_is_better=True)
    assert hi.best == "a" and hi.marked == ("a",) and hi.means["a"] == pytest.approx(0.85)


def test_accuracy_sentence_follows_the_numbers():
    r = rank({"isam2": {0: 0.10, 1: 0.12, 2: 0.11}, "ekf": {0: 0.20, 1: 0.25, 2: 0.22}})
    assert accuracy_sentence("Final", r) == (
        "Final: isam2 has the lowest mean ATE, 0.11 m over 3 seeds (ekf: 0.223 m). It is "
        "lower than ekf beyond the seed spread (2x for ekf).")
    r = rank({"isam2": {0: 0.10, 1: 0.30, 2: 0.11}, "ekf": {0: 0.20, 1: 0.25, 2: 0.22}})
    assert accuracy_sentence("Final", r) == (
        "Final: isam2 has the lowest mean ATE, 0.17 m over 3 seeds (ekf: 0.223 m); no "
        "difference is larger than the seed-to-seed spread (95% interval of the paired "
        "per-seed difference).")
    one = rank({"isam2": {0: 0.1}, "ekf": {0: 0.2}})
    assert accuracy_sentence("Final", one) == (
        "Final: ATE from 0.1 m (isam2) to 0.2 m (ekf) in one run; one seed cannot tell a "
        "difference from seed-to-seed spread.")


ROWS = [{"estimator": e, "phase": "online", "anees_pose_value": v}
        for e, v in (("ekf", 6.0), ("ekf-fej", 3.5), ("ekf-ideal", 3.1))]
KINDS = {"ekf": "ekf", "ekf-fej": "ekf-fej", "ekf-ideal": "ekf-ideal"}


def test_huang_ordering_only_on_the_study_suite_and_with_its_numbers():
    plain = ordering_sentences(ROWS, KINDS)
    assert len(plain) == 1 and not any("Huang" in s for s in plain)
    study = ordering_sentences(ROWS, KINDS, huang=True)
    assert study[1] == (
        "online: Huang et al. predict the ideal EKF at least as close to 3 as the FEJ-EKF and "
        "the FEJ-EKF closer than the standard EKF; here ekf-ideal 3.1, ekf-fej 3.5, ekf 6 "
        "(|log(ANEES / 3)| 0.0328, 0.154, 0.693): the ordering holds.")
    assert huang_study({"config": {"summary": "consistency study (after Huang et al. 2010)"}})
    assert huang_study({"config": {"study": "huang2010"}})
    assert not huang_study({"config": {"summary": "smoke test: one loop"}})
