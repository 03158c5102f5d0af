"""Reading results out of GTSAM: poses, landmarks and marginal covariances, and the final
:class:`~slamcmp.estimators.base.Estimate` of a smoother.

Everything leaving this module is numpy, world frame. GTSAM's Pose2 marginals are body-frame
(tangent-space) covariances; :func:`world_pose_cov` is the one place where the smoothers rotate
them, with :func:`slamcmp.geometry.body_to_world_cov` (Sigma_w = A Sigma_b A^T,
A = blockdiag(R(theta), 1)). Landmark (Point2) marginals are already in the world frame.

Every value read is checked for finiteness, and GTSAM's RuntimeError becomes an
:class:`slamcmp.EstimatorError` naming the place (``where``) and the variable.

Counters of every final Estimate built by :func:`final_estimate`: the builder's factor counts
(``n_factors`` = ``n_prior`` + ``n_odometry`` + ``n_observations``, ``n_spurious``,
``n_landmarks``, ``chi2_dof`` = measurement dimensions minus variable dimensions), ``chi2``
(= 2 * graph.error(values) over the whole graph at the final estimate; GTSAM's error is half
the chi-square), plus the smoother's own (iterations, relinearisations, ...).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X

from slamcmp import EstimatorError
from slamcmp import geometry as geo
from slamcmp.datasets.types import FloatArray
from slamcmp.estimators.base import Estimate
from slamcmp.estimators.gtsam_graph import (
    GraphBuilder,
    describe_gtsam_error,
    key_name,
    pose_to_numpy,
)

MarginalCov = Callable[[int], FloatArray]
"""``key -> covariance``: Marginals.marginalCovariance, ISAM2.marginalCovariance, or the
IncrementalFixedLagSmoother's."""


def world_pose_cov(pose: FloatArray, cov_body: FloatArray) -> FloatArray:
    """GTSAM's body-frame (tangent) Pose2 marginal -> world-frame [x, y, theta] covariance."""
    return geo.body_to_world_cov(pose, cov_body)


def _check_pose_finite(pose: FloatArray, where: str, key: int) -> None:
    if not np.all(np.isfinite(pose)):
        raise EstimatorError(f"{where}: non-finite estimate of {key_name(key)}: {pose.tolist()}")


def _check_cov_finite(C: FloatArray, where: str, key: int) -> None:
    if not np.all(np.isfinite(C)):
        raise EstimatorError(f"{where}: non-finite marginal covariance of {key_name(key)}")


def query_pose(
    solver, k: int, where: str, with_cov: bool, what: str
) -> tuple[FloatArray, FloatArray | None]:
    """Current estimate of pose k from an ISAM2 or IncrementalFixedLagSmoother (``what`` names
    it in errors): the pose (3,) and, when ``with_cov``, its marginal rotated to the world
    frame (3, 3), else None. EstimatorError on a GTSAM failure or a non-finite value."""
    key = X(k)
    try:
        pose = pose_to_numpy(solver.calculateEstimatePose2(key))
        _check_pose_finite(pose, where, key)
        cov = None
        if with_cov:
            cov = world_pose_cov(pose, solver.marginalCovariance(key))
            _check_cov_finite(cov, where, key)
    except RuntimeError as exc:
        raise EstimatorError(
            f"{where}: {what} estimate failed: {describe_gtsam_error(exc)}"
        ) from exc
    return pose, cov


def poses_from(values: gtsam.Values, n: int, where: str) -> FloatArray:
    """Poses X(0..n) of ``values`` as (n+1, 3) [x, y, theta], theta wrapped to (-pi, pi]."""
    P = np.asarray(gtsam.utilities.extractPose2(values), dtype=np.float64).reshape(-1, 3)
    if P.shape[0] != n + 1:
        raise EstimatorError(f"{where}: expected {n + 1} poses, the estimate holds {P.shape[0]}")
    P = P.copy()
    P[:, 2] = geo.wrap_angle(P[:, 2])
    bad = np.flatnonzero(~np.all(np.isfinite(P), axis=1))
    if bad.size:
        raise EstimatorError(f"{where}: non-finite estimate of x{int(bad[0])}")
    return P


def landmarks_from(values: gtsam.Values, ids: Iterable[int], where: str) -> FloatArray:
    """Landmarks L(id) of ``values`` as (M, 2) world-frame positions [m], in the order of ids."""
    ids = list(ids)
    out = np.empty((len(ids), 2))
    for r, j in enumerate(ids):
        out[r] = values.atPoint2(L(j))
    bad = np.flatnonzero(~np.all(np.isfinite(out), axis=1))
    if bad.size:
        raise EstimatorError(f"{where}: non-finite estimate of l{ids[int(bad[0])]}")
    return out


def marginals(
    marginal_cov: MarginalCov,
    poses: FloatArray,
    ids: list[int],
    where: str,
    pose_indices: Iterable[int] | None = None,
) -> tuple[FloatArray, FloatArray]:
    """World-frame pose covariances (n, 3, 3) of poses[pose_indices] (default: every pose of
    ``poses`` (N+1, 3), n = N+1) and landmark covariances (M, 2, 2) of ``ids``, from a
    ``key -> covariance`` function. Pose marginals are queried first, in index order, then the
    landmarks'. EstimatorError naming the variable on a GTSAM failure or a non-finite value."""
    idx = list(range(poses.shape[0])) if pose_indices is None else [int(k) for k in pose_indices]
    pc = np.empty((len(idx), 3, 3))
    lc = np.empty((len(ids), 2, 2))
    try:
        for r, k in enumerate(idx):
            pc[r] = world_pose_cov(poses[k], marginal_cov(X(k)))
        for r, j in enumerate(ids):
            lc[r] = marginal_cov(L(j))
    except RuntimeError as exc:
        raise EstimatorError(
            f"{where}: marginal covariance failed: {describe_gtsam_error(exc)}"
        ) from exc
    bad = np.flatnonzero(~np.all(np.isfinite(pc), axis=(1, 2)))
    if bad.size:
        raise EstimatorError(f"{where}: non-finite marginal covariance of x{idx[int(bad[0])]}")
    bad = np.flatnonzero(~np.all(np.isfinite(lc), axis=(1, 2)))
    if bad.size:
        raise EstimatorError(f"{where}: non-finite marginal covariance of l{ids[int(bad[0])]}")
    return pc, lc


def solved_marginal_cov(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> MarginalCov:
    """``key -> covariance`` of a solved graph (``gtsam.Marginals`` at ``values``);
    EstimatorError when GTSAM fails (an under-constrained graph)."""
    try:
        return gtsam.Marginals(graph, values).marginalCovariance
    except RuntimeError as exc:
        raise EstimatorError(f"finish: Marginals failed: {describe_gtsam_error(exc)}") from exc


def final_estimate(
    builder: GraphBuilder,
    values: gtsam.Values,
    marginal_cov: MarginalCov | None,
    counters: dict[str, float],
    where: str = "finish",
    graph: gtsam.NonlinearFactorGraph | None = None,
) -> Estimate:
    """The final Estimate of a smoother whose ``values`` hold every pose and landmark the
    builder added: poses, landmarks, their marginals (None when ``marginal_cov`` is None),
    the builder's counters, ``chi2`` at ``values`` (over ``graph``, default the builder's
    whole graph), the smoother's ``counters`` and the final association of every observation
    (:meth:`GraphBuilder.associations`)."""
    poses = poses_from(values, builder.k, where)
    ids = sorted(builder.landmarks)
    lms = landmarks_from(values, ids, where)
    if marginal_cov is None:
        pc, lc = None, None
    else:
        pc, lc = marginals(marginal_cov, poses, ids, where)
    c = builder.counters()
    g = builder.graph if graph is None else graph
    c["chi2"] = 2.0 * g.error(values)  # graph.error is half the chi-square
    c.update(counters)
    return Estimate(
        poses=poses,
        pose_covs=pc,
        landmark_ids=np.asarray(ids, dtype=np.int64),
        landmarks=lms,
        landmark_covs=lc,
        counters=c,
        associations=builder.associations(),
    )


__all__ = [
    "MarginalCov",
    "final_estimate",
    "landmarks_from",
    "marginals",
    "poses_from",
    "query_pose",
    "solved_marginal_cov",
    "world_pose_cov",
]
