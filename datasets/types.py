"""Records that flow from the datasets into the estimators and metrics.

Conventions (see docs/conventions.md):

* Steps are numbered k = 1..N. Step k carries the odometry increment u_{k-1} from pose k-1 to
  pose k and the observations made at pose k. Pose 0 is the prior pose; nothing is observed there.
* Poses are ``[x, y, theta]`` float64, world frame, metres / radians, theta in (-pi, pi].
* Odometry u_k is a body-frame increment drawn as u_true (+) n, n ~ N(0, Q_k) (right
  perturbation, the same convention as GTSAM's BetweenFactorPose2).
* Observations are (step, landmark_id, range [m], bearing [rad]); R = diag(sigma_r^2,
  sigma_b^2). A spurious detection (clutter) has landmark_id = -1.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

SPURIOUS_ID = -1


@dataclass(frozen=True)
class OdometryNoise:
    """Odometry noise model: standard deviations grow with the motion of the step.

    For a step that travels d metres and turns |dtheta| radians, the right-perturbation noise
    n ~ N(0, Q) has Q = diag(s_x^2, s_y^2, s_theta^2) with

      s_x     = trans_per_m * d + floor_trans       (along the heading, metres)
      s_y     = lat_per_m   * d + floor_trans       (sideways, metres)
      s_theta = rot_per_m * d + rot_per_rad * |dtheta| + floor_rot   (radians)

    The floors keep Q positive definite when the robot stands still.
    """

    trans_per_m: float = 0.05
    lat_per_m: float = 0.02
    rot_per_m: float = 0.01
    rot_per_rad: float = 0.05
    floor_trans: float = 1e-3
    floor_rot: float = 5e-4

    def covariance(self, increment: FloatArray) -> FloatArray:
        """Q for one true increment ``[dx, dy, dtheta]`` (3x3)."""
        d = float(np.hypot(increment[0], increment[1]))
        st = self.trans_per_m * d + self.floor_trans
        sl = self.lat_per_m * d + self.floor_trans
        sr = self.rot_per_m * d + self.rot_per_rad * abs(float(increment[2])) + self.floor_rot
        return np.diag([st * st, sl * sl, sr * sr])


@dataclass(frozen=True)
class SensorSpec:
    """Range-bearing sensor: noise, limits and imperfections.

    sigma_range [m], sigma_bearing [rad], max_range [m], fov [rad] (full field of view centred
    on the heading; 2 pi means all around), detection_prob (per visible landmark per step),
    spurious_rate (mean number of clutter detections per step, Poisson, uniform in the field of
    view and range).
    """

    sigma_range: float = 0.1
    sigma_bearing: float = 0.02
    max_range: float = 8.0
    min_range: float = 0.1
    fov: float = 2.0 * np.pi
    detection_prob: float = 1.0
    spurious_rate: float = 0.0

    @property
    def R(self) -> FloatArray:
        """Measurement covariance diag(sigma_r^2, sigma_b^2), order [range, bearing]."""
        return np.diag([self.sigma_range**2, self.sigma_bearing**2])


@dataclass(frozen=True)
class ClosureEvent:
    """A ground-truth loop closure: at ``step`` the robot re-observes ``landmark_ids`` after not
    seeing them for at least ``gap_steps`` steps and ``gap_path_m`` metres of travel (the
    smallest gap among the re-observed landmarks)."""

    step: int
    landmark_ids: tuple[int, ...]
    gap_steps: int
    gap_path_m: float


@dataclass(frozen=True)
class LandmarkEvent:
    """A landmark that vanishes (``to`` is None) or moves to ``to`` at ``step``."""

    step: int
    landmark_id: int
    to: tuple[float, float] | None = None


@dataclass(frozen=True)
class Observations:
    """All observations of a scenario, one row each, sorted by step.

    step (K,) int in 1..N; landmark_id (K,) int (-1 = spurious); range (K,) m; bearing (K,) rad.
    """

    step: IntArray
    landmark_id: IntArray
    range: FloatArray
    bearing: FloatArray

    def __len__(self) -> int:
        return int(self.step.shape[0])


@dataclass(frozen=True)
class KnownMap:
    """A landmark map given to the robot before it starts (a localization problem).

    ids (M,) int: landmark ids as the observations use them; positions (M, 2) world frame [m].
    """

    ids: IntArray
    positions: FloatArray

    def __post_init__(self) -> None:
        ids = np.asarray(self.ids)
        pos = np.asarray(self.positions)
        if ids.ndim != 1 or pos.shape != (ids.shape[0], 2):
            raise ValueError(f"known map: ids {ids.shape} and positions {pos.shape} must be "
                             "(M,) and (M, 2)")
        if len(set(ids.tolist())) != ids.shape[0]:
            raise ValueError("known map: duplicate landmark id")

    def copy(self) -> KnownMap:
        return KnownMap(np.asarray(self.ids, dtype=np.int64).copy(),
                        np.asarray(self.positions, dtype=np.float64).copy())


@dataclass(frozen=True)
class ScenarioInfo:
    """What an estimator may know before it starts: no ground truth.

    prior_mean (3,) and prior_cov (3x3, world frame) of pose 0; the sensor's noise and limits
    (``sensor.R`` is the measurement covariance); dt [s] per step; n_steps N; known_map: the
    landmark map the robot is given when the scenario is a localization problem (None for SLAM).
    """

    name: str
    n_steps: int
    dt: float
    prior_mean: FloatArray
    prior_cov: FloatArray
    sensor: SensorSpec
    known_map: KnownMap | None = None


@dataclass(frozen=True)
class Step:
    """One step k: odometry from pose k-1 to k (body frame, (3,), covariance Q (3x3)) and the
    observations made at pose k (arrays of equal length m >= 0)."""

    k: int
    odometry: FloatArray
    odometry_cov: FloatArray
    landmark_id: IntArray
    range: FloatArray
    bearing: FloatArray

    @property
    def z(self) -> FloatArray:
        """Observations as an (m, 2) array [range, bearing]."""
        return np.column_stack([self.range, self.bearing])


@dataclass(frozen=True)
class Scenario:
    """A whole dataset: measurements, their noise, and (when known) the ground truth.

    poses_true (N+1, 3) or None; landmark_ids (M,) int and landmarks_true (M, 2) or None (the
    initial positions; ``landmark_events`` says what moves or vanishes); odometry (N, 3) with
    odometry_cov (N, 3, 3); observations; closures from ground truth. ``recipe`` is the resolved
    parameter table the data was generated from (empty for imported data); ``source`` says where
    it came from. known_map: the map given to the robot (localization), None for SLAM.
    """

    name: str
    seed: int | None
    dt: float
    prior_mean: FloatArray
    prior_cov: FloatArray
    odometry: FloatArray
    odometry_cov: FloatArray
    observations: Observations
    sensor: SensorSpec
    odometry_noise: OdometryNoise | None
    poses_true: FloatArray | None
    landmark_ids: IntArray
    landmarks_true: FloatArray | None
    closures: tuple[ClosureEvent, ...] = ()
    landmark_events: tuple[LandmarkEvent, ...] = ()
    recipe: dict[str, Any] = field(default_factory=dict)
    source: str = "simulated"
    known_map: KnownMap | None = None

    @property
    def n_steps(self) -> int:
        return int(self.odometry.shape[0])

    @property
    def has_ground_truth(self) -> bool:
        return self.poses_true is not None

    def info(self) -> ScenarioInfo:
        """The part of the scenario an estimator may see."""
        return ScenarioInfo(
            name=self.name,
            n_steps=self.n_steps,
            dt=self.dt,
            prior_mean=self.prior_mean.copy(),
            prior_cov=self.prior_cov.copy(),
            sensor=self.sensor,
            known_map=None if self.known_map is None else self.known_map.copy(),
        )

    def steps(self):  # -> Iterator[Step]
        """Yield Step 1..N in order (observations grouped by step)."""
        obs = self.observations
        bounds = np.searchsorted(obs.step, np.arange(1, self.n_steps + 2))
        for k in range(1, self.n_steps + 1):
            lo, hi = bounds[k - 1], bounds[k]
            yield Step(
                k=k,
                odometry=self.odometry[k - 1],
                odometry_cov=self.odometry_cov[k - 1],
                landmark_id=obs.landmark_id[lo:hi],
                range=obs.range[lo:hi],
                bearing=obs.bearing[lo:hi],
            )

    def landmarks_at(self, step: int) -> dict[int, FloatArray]:
        """True landmark positions present at ``step`` (after moves and vanishings)."""
        if self.landmarks_true is None:
            return {}
        pos = {int(i): self.landmarks_true[j].copy() for j, i in enumerate(self.landmark_ids)}
        for ev in sorted(self.landmark_events, key=lambda e: e.step):
            if ev.step > step:
                break
            if ev.to is None:
                pos.pop(ev.landmark_id, None)
            else:
                pos[ev.landmark_id] = np.array(ev.to, dtype=np.float64)
        return pos
