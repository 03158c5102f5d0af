"""iSAM2 (Kaess et al. 2012) on the EKF's data, updated each step with only the new factors.

GTSAM's own Pose2ISAM2Example re-sends the whole graph every step, double-counting factors and
shrinking covariances; here each update gets exactly the factors and values that step added
(:class:`~slamcmp.estimators.gtsam_graph.GraphBuilder`). The fixed-lag smoother runs on the same
iSAM2 parameters (:func:`isam2_params`).
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from slamcmp import EstimatorError
from slamcmp.datasets.types import FloatArray, ScenarioInfo, Step
from slamcmp.estimators.base import Estimate, StepEstimate
from slamcmp.estimators.gtsam_graph import GraphBuilder, describe_gtsam_error
from slamcmp.estimators.gtsam_results import final_estimate, poses_from, query_pose
from slamcmp.estimators.registry import register
from slamcmp.validate import enforce, option


@dataclass(frozen=True)
class ISAM2Config:
    """Options of :class:`ISAM2Smoother`.

    relinearize_threshold (tangent-space delta above which a variable is relinearised, >= 0),
    relinearize_skip (relinearise every n-th update, >= 1), wildfire_threshold (back-substitution
    stops where the delta changes less, >= 0; 0.001 is GTSAM's default); step_updates: update()
    calls per step, >= 1 (the first with the new factors, the others empty: each is one more
    Gauss-Newton iteration, so the online estimate comes closer to a batch solve of the graph so
    far; one iteration leaves ~1e-3 m on the loop scenario); compute_covariance: query the
    marginal of the latest pose every step (off = pure speed runs; then pose_cov is None);
    final_updates: extra empty updates at finish, >= 0, so pending relinearisations settle
    before the final estimate (each relinearises only variables whose delta exceeds the
    threshold: with the default threshold the final estimate is within ~1e-3 of batch LM, with
    threshold 0 within ~1e-7).
    """

    relinearize_threshold: float = option(0.01, ge=0.0)
    relinearize_skip: int = option(1, ge=1)
    wildfire_threshold: float = option(0.001, ge=0.0)
    step_updates: int = option(1, ge=1)
    compute_covariance: bool = option(True)
    final_updates: int = option(2, ge=0)

    def __post_init__(self) -> None:
        enforce(self)  # the declared constraints and check(), also when built directly


def isam2_params(config) -> gtsam.ISAM2Params:
    """The iSAM2 parameters of a config with relinearize_threshold / _skip and
    wildfire_threshold (ISAM2Config, FixedLagConfig)."""
    p = gtsam.ISAM2Params()
    p.setRelinearizeThreshold(float(config.relinearize_threshold))
    p.relinearizeSkip = int(config.relinearize_skip)
    p.setOptimizationParams(gtsam.ISAM2GaussNewtonParams(float(config.wildfire_threshold)))
    return p


@register(
    "isam2",
    summary="GTSAM iSAM2, updated each step with the new factors only",
    family="smoother",
    config=ISAM2Config,
    phases=("online", "final"),
)
class ISAM2Smoother:
    """iSAM2 updated each step with only that step's new factors and values.

    Online estimate of pose k: ``calculateEstimatePose2(X(k))`` after update k, and its marginal
    (rotated to the world frame) when ``compute_covariance``. Final: the full back-substituted
    estimate (``calculateBestEstimate``) after ``final_updates`` extra updates, with marginals
    of every pose and landmark from ``ISAM2.marginalCovariance``. Deterministic: the generator
    given to :meth:`reset` is not used.
    """

    def __init__(self, config: ISAM2Config | None = None) -> None:
        self.config = config or ISAM2Config()

    def reset(self, info: ScenarioInfo, rng: np.random.Generator) -> None:
        self.info = info
        self.builder = GraphBuilder(info)
        self.isam = gtsam.ISAM2(isam2_params(self.config))
        self.relinearized = 0
        self.reeliminated = 0
        self.updates = 0
        g, v = self.builder.start()
        self._update(g, v, "reset")
        self.last_pose = np.asarray(info.prior_mean, dtype=np.float64).copy()

    def _update(self, g, v, where: str) -> None:
        try:
            r = self.isam.update(g, v)
        except RuntimeError as exc:
            raise EstimatorError(
                f"{where}: iSAM2 update failed: {describe_gtsam_error(exc)}"
            ) from exc
        self.updates += 1
        self.relinearized += int(r.getVariablesRelinearized())
        self.reeliminated += int(r.getVariablesReeliminated())

    def step(self, step: Step) -> StepEstimate:
        where = f"step {step.k}"
        sf = self.builder.add_step(step, self.last_pose)
        self._update(sf.factors, sf.values, where)
        for _ in range(int(self.config.step_updates) - 1):
            self._update(gtsam.NonlinearFactorGraph(), gtsam.Values(), where)
        pose, cov = query_pose(self.isam, step.k, where, self.config.compute_covariance, "iSAM2")
        self.last_pose = pose
        return self.builder.step_estimate(step.k, sf, pose, cov)

    def trajectory(self) -> FloatArray:
        return poses_from(self.isam.calculateEstimate(), self.builder.k, f"step {self.builder.k}")

    def best_values(self) -> gtsam.Values:
        """Extra empty updates, then the fully back-substituted estimate."""
        for _ in range(int(self.config.final_updates)):
            self._update(gtsam.NonlinearFactorGraph(), gtsam.Values(), "finish")
        try:
            return self.isam.calculateBestEstimate()
        except RuntimeError as exc:
            raise EstimatorError(
                f"finish: iSAM2 estimate failed: {describe_gtsam_error(exc)}"
            ) from exc

    def finish(self) -> Estimate:
        values = self.best_values()
        counters = {
            "updates": float(self.updates),
            "relinearized_variables": float(self.relinearized),
            "reeliminated_variables": float(self.reeliminated),
        }
        return final_estimate(self.builder, values, self.isam.marginalCovariance, counters)


__all__ = ["ISAM2Config", "ISAM2Smoother", "isam2_params"]
