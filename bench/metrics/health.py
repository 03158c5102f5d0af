"""Health of a run on data WITHOUT ground truth: the signals that say an estimator diverged when
no error can be computed (issue: an EKF that gated out three quarters of Victoria Park's
observations used to say "ok").

* ``gated_share``: observations the estimator's gate (or front end) rejected, over the
  observations it was given (clutter ignored by known association does not count as given);
* filters: the share of updates whose NIS lies inside its own two-sided chi-square interval
  (1 - alpha; 0.95 by default), ``nis_frac_inside`` of the metrics; an honest filter has about
  0.95.

A run is DIVERGED when it rejects most observations (``gated_share`` > :data:`GATED_LIMIT`) or,
for a filter with at least :data:`MIN_UPDATES` updates, when most of its updates fall ABOVE
their interval (more than 1 - :data:`NIS_INSIDE_LIMIT` of them: innovations too large for the
filter's covariance; NIS below the interval is a cautious filter, or noise-free hand-written
data, not a diverged one). Limits at one half: a filter with a mis-specified noise model still
has most updates inside (a NIS per dof of 1.5 keeps about 90 % of 2-dof updates inside the
95 % interval, one of 3 about 70 %), a diverged one does not. Runs on data with ground truth
are judged by their errors and NEES instead (:func:`assess` returns None).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slamcmp.datasets.types import SPURIOUS_ID, Scenario
from slamcmp.estimators.base import EstimatorRun
from slamcmp.metrics import consistency as cons

GATED_LIMIT = 0.5
NIS_INSIDE_LIMIT = 0.5
#: Updates a filter must have made before its NIS can call it diverged.
MIN_UPDATES = 20


@dataclass(frozen=True)
class Health:
    """diverged, with the reasons (one sentence each); gated_share; nis_inside (NaN for an
    estimator without NIS)."""

    diverged: bool
    reasons: tuple[str, ...]
    gated_share: float
    nis_inside: float


def gated_share(scenario: Scenario, run: EstimatorRun) -> float:
    """Observations rejected by the gate / front end over those given (NaN when none)."""
    ids = np.asarray(scenario.observations.landmark_id)
    given = int(ids.size) if run.options.get("association", "known") != "known" \
        else int(np.count_nonzero(ids != SPURIOUS_ID))
    return float(run.n_gated) / given if given else math.nan


def assess(scenario: Scenario, run: EstimatorRun, alpha: float = 0.05) -> Health | None:
    """The health of ``run`` (None on data with ground truth, or for a failed run)."""
    if scenario.has_ground_truth or not run.ok:
        return None
    share = gated_share(scenario, run)
    inside = above = math.nan
    if run.nis.size:
        inside = float(cons.nis_summary(run.nis, run.nis_dof, alpha).frac_inside)
        ok = np.isfinite(run.nis) & (run.nis_dof > 0)
        _, hi = cons.chi2_interval(run.nis_dof[ok], alpha)
        above = float(np.mean(run.nis[ok] > hi)) if ok.sum() >= MIN_UPDATES else math.nan
    reasons = []
    if math.isfinite(share) and share > GATED_LIMIT:
        reasons.append(f"gated out {100 * share:.0f} % of the observations "
                       f"(limit {100 * GATED_LIMIT:.0f} %)")
    if math.isfinite(above) and above > 1.0 - NIS_INSIDE_LIMIT:
        reasons.append(f"NIS inside its {100 * (1 - alpha):.0f} % interval on "
                       f"{100 * inside:.0f} % of the updates, above it on {100 * above:.0f} % "
                       f"(limit {100 * (1 - NIS_INSIDE_LIMIT):.0f} % above)")
    return Health(bool(reasons), tuple(reasons), share, inside)


__all__ = ["GATED_LIMIT", "MIN_UPDATES", "NIS_INSIDE_LIMIT", "Health", "assess", "gated_share"]
