"""The consistency variants of EKF-SLAM: the same filter, other linearisation points.

* ``ekf-fej``: first-estimates Jacobians (Huang, Mourikis & Roumeliotis 2008/2010);
* ``ekf-ideal``: every Jacobian at the ground truth (a reference; the truth arrives through the
  oracle channel only).

Both override the Jacobian hooks of :class:`~slamcmp.estimators.ekf_slam.EKFSLAM`
(``_propagation_jacobians``, ``_measurement_jacobians``, ``_augmentation_jacobians``) and keep
every equation of the filter itself.
"""

from __future__ import annotations

import numpy as np

from slamcmp import EstimatorError, UsageError
from slamcmp import geometry as geo
from slamcmp.datasets.types import FloatArray, ScenarioInfo
from slamcmp.estimators.base import TruthOracle
from slamcmp.estimators.ekf_slam import EKFSLAM, EKFConfig
from slamcmp.estimators.registry import register


def _j1_from_displacement(d: FloatArray) -> FloatArray:
    """[[1, 0, -d_y], [0, 1, d_x], [0, 0, 1]] = [[I, J d], [0, 1]]."""
    return np.array([[1.0, 0.0, -float(d[1])], [0.0, 1.0, float(d[0])], [0.0, 0.0, 1.0]])


@register(
    "ekf-fej",
    summary=("FEJ-EKF (Huang, Mourikis & Roumeliotis): Jacobians at first landmark / prior "
             "estimates"),
    family="filter",
    config=EKFConfig,
)
class FEJEKF(EKFSLAM):
    """First-estimates Jacobian EKF (``ekf-fej``; Huang, Mourikis & Roumeliotis 2008/2010).

    Propagation:  J1 = [[I, J (p_{k|k-1} - p_{k-1|k-2})], [0, 1]]  (prior estimates; the prior
                  of pose 0 is the prior mean); noise Jacobian J2 A at the current estimate.
    Measurement:  H at (x_{k|k-1}, l^first): the robot's propagated estimate of this step and
                  the landmark's first estimate. Innovations use the current estimates.
    Augmentation: at the current estimate (it defines the first estimate).
    Unknown-association matching uses the current-estimate Jacobians.
    """

    def _on_reset(self, info: ScenarioInfo) -> None:
        self._first: dict[int, FloatArray] = {}
        self._prior = np.asarray(info.prior_mean, dtype=np.float64).copy()  # x_{k|k-1}

    def _after_predict(self, x_pred: FloatArray) -> None:
        self._prior = x_pred.copy()

    def _on_new_landmark(self, label: int, l: FloatArray) -> None:
        self._first[label] = l

    def _on_remove(self, labels: list[int]) -> None:
        for v in labels:
            self._first.pop(v, None)

    def _propagation_jacobians(
        self, x_post: FloatArray, u: FloatArray, x_pred: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        J1 = _j1_from_displacement(x_pred[:2] - self._prior[:2])  # p_{k|k-1} - p_{k-1|k-2}
        _, J2 = geo.compose_jacobians(x_post, u)
        return J1, J2 @ geo.perturbation_jacobian(u)

    def _measurement_jacobians(self, s: int) -> tuple[FloatArray, FloatArray]:
        return self._model.jacobians1(self._prior, self._first[self._labels[s]])


@register(
    "ekf-ideal",
    summary="ideal EKF, a reference: every Jacobian at the ground truth (oracle channel)",
    family="filter",
    config=EKFConfig,
    oracle=True,
)
class IdealEKF(EKFSLAM):
    """Ideal EKF (``ekf-ideal``, an oracle): every Jacobian at the ground truth.

    Propagation:  J1 = [[I, J (p_k - p_{k-1})], [0, 1]] and noise Jacobian
                  blockdiag(R(th_k), 1) (= J2 A at the truth), true poses p.
    Measurement:  H at (true pose k, true landmark); augmentation: G at (true pose k,
                  h(true pose k, true landmark)). Innovations use the estimates.
    The truth arrives only through :meth:`attach_oracle` (called by run_estimator because the
    estimator is registered as an oracle). Needs known association; landmark truth is the
    initial one.
    """

    def __init__(self, config: EKFConfig | None = None) -> None:
        super().__init__(config)
        if self.config.association != "known":
            raise UsageError("ekf-ideal needs association = 'known' (its truth is looked up by "
                             f"dataset id), got {self.config.association!r}")
        self._oracle: TruthOracle | None = None

    def attach_oracle(self, oracle: TruthOracle) -> None:
        """The oracle channel: ground-truth poses (N+1, 3) and landmarks by dataset id."""
        self._oracle = oracle

    def _on_reset(self, info: ScenarioInfo) -> None:
        if self._oracle is None:
            raise EstimatorError("ekf-ideal: no truth oracle attached (attach_oracle was not "
                                 "called before reset)")

    def _true_pose(self, k: int) -> FloatArray:
        assert self._oracle is not None
        if not 0 <= k < self._oracle.poses.shape[0]:
            raise EstimatorError(f"step {k}: the oracle has no true pose {k}")
        return self._oracle.poses[k]

    def _true_landmark(self, label: int) -> FloatArray:
        assert self._oracle is not None
        try:
            return np.asarray(self._oracle.landmarks[label], dtype=np.float64)
        except KeyError:
            raise EstimatorError(f"step {self._k}: the oracle has no landmark {label}") from None

    def _propagation_jacobians(
        self, x_post: FloatArray, u: FloatArray, x_pred: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        a, b = self._true_pose(self._k - 1), self._true_pose(self._k)
        return _j1_from_displacement(b[:2] - a[:2]), geo.perturbation_jacobian(b)

    def _measurement_jacobians(self, s: int) -> tuple[FloatArray, FloatArray]:
        return self._model.jacobians1(
            self._true_pose(self._k), self._true_landmark(self._labels[s]))

    def _augmentation_jacobians(
        self, label: int, x_r: FloatArray, z: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        xt = self._true_pose(self._k)
        return self._model.inverse_jacobians1(
            xt, self._model.h1(xt, self._true_landmark(label)))
