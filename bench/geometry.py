"""SE(2) relationships of the stochastic map (Smith, Self & Cheeseman), with Jacobians.

A pose is ``[x, y, theta]`` (float64, metres / radians, theta wrapped to (-pi, pi]).

* compounding (head-to-tail)  x_ik = x_ij (+) x_jk          :func:`compose`
* inverse                     x_ji = (-) x_ij                :func:`inverse`
* composite (tail-to-tail)    x_jk = (-) x_ij (+) x_ik       :func:`between`
* point transform             p_w  = x (+) p_b               :func:`transform_point`

and the range-bearing sensor:

* measurement model  z = h(x, l) = [range, bearing]          :func:`range_bearing`
* its inverse        l = g(x, z)                             :func:`landmark_from_range_bearing`

Every function returning Jacobians returns the first-order partial derivatives of its
output with respect to each input, in input order. All functions are pure; none mutates
its arguments. They take single poses (shape (3,)) because the estimators call them in
their per-step loops; :func:`compose_many` integrates a whole trajectory.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

TWO_PI = 2.0 * math.pi


def wrap_angle(a: ArrayLike) -> Array | float:
    """Wrap an angle (or array of angles) to (-pi, pi].

    wrap(a) = pi - ((pi - a) mod 2 pi)
    """
    if np.ndim(a) == 0:
        return math.pi - math.fmod(math.fmod(math.pi - float(a), TWO_PI) + TWO_PI, TWO_PI)
    arr = np.asarray(a, dtype=np.float64)
    out = math.pi - np.mod(math.pi - arr, TWO_PI)
    # np.mod of a tiny negative number rounds up to exactly 2 pi, giving -pi: map it to pi.
    return np.where(out <= -math.pi, math.pi, out)


def _rot(theta: float) -> Array:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def compose(a: ArrayLike, b: ArrayLike) -> Array:
    """Compounding x_ik = x_ij (+) x_jk.

    x = x_a + cos(th_a) x_b - sin(th_a) y_b
    y = y_a + sin(th_a) x_b + cos(th_a) y_b
    th = wrap(th_a + th_b)
    """
    xa, ya, ta = float(a[0]), float(a[1]), float(a[2])  # type: ignore[index]
    xb, yb, tb = float(b[0]), float(b[1]), float(b[2])  # type: ignore[index]
    c, s = math.cos(ta), math.sin(ta)
    return np.array([xa + c * xb - s * yb, ya + s * xb + c * yb, wrap_angle(ta + tb)])


def compose_jacobians(a: ArrayLike, b: ArrayLike) -> tuple[Array, Array]:
    """Jacobians (J1, J2) of compose(a, b) with respect to a and to b (the lecture's J_(+))."""
    ta = float(a[2])  # type: ignore[index]
    xb, yb = float(b[0]), float(b[1])  # type: ignore[index]
    c, s = math.cos(ta), math.sin(ta)
    J1 = np.array([[1.0, 0.0, -s * xb - c * yb], [0.0, 1.0, c * xb - s * yb], [0.0, 0.0, 1.0]])
    J2 = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return J1, J2


def inverse(a: ArrayLike) -> Array:
    """Inverse (-)x_ij = x_ji.

    x = -cos(th) x - sin(th) y,  y = sin(th) x - cos(th) y,  th = -th
    """
    x, y, t = float(a[0]), float(a[1]), float(a[2])  # type: ignore[index]
    c, s = math.cos(t), math.sin(t)
    return np.array([-c * x - s * y, s * x - c * y, wrap_angle(-t)])


def inverse_jacobian(a: ArrayLike) -> Array:
    """Jacobian of inverse(a) with respect to a (the lecture's J_(-))."""
    x, y, t = float(a[0]), float(a[1]), float(a[2])  # type: ignore[index]
    c, s = math.cos(t), math.sin(t)
    return np.array(
        [
            [-c, -s, s * x - c * y],
            [s, -c, c * x + s * y],
            [0.0, 0.0, -1.0],
        ]
    )


def between(a: ArrayLike, b: ArrayLike) -> Array:
    """Composite relationship x_ab = (-)a (+) b: pose b expressed in the frame of a."""
    return compose(inverse(a), b)


def between_jacobians(a: ArrayLike, b: ArrayLike) -> tuple[Array, Array]:
    """Jacobians of between(a, b) with respect to a and to b (chain rule through J_(+), J_(-))."""
    ia = inverse(a)
    J1, J2 = compose_jacobians(ia, b)
    return J1 @ inverse_jacobian(a), J2


def transform_point(pose: ArrayLike, p: ArrayLike) -> Array:
    """A point given in the body frame of ``pose``, expressed in the world frame."""
    x, y, t = float(pose[0]), float(pose[1]), float(pose[2])  # type: ignore[index]
    c, s = math.cos(t), math.sin(t)
    px, py = float(p[0]), float(p[1])  # type: ignore[index]
    return np.array([x + c * px - s * py, y + s * px + c * py])


def perturbation_jacobian(u: ArrayLike) -> Array:
    """Jacobian of u (+) n with respect to n at n = 0: blockdiag(R(theta_u), 1).

    Odometry is simulated as u = u_true (+) n with n ~ N(0, Q) (a right perturbation, as in
    GTSAM's BetweenFactor). To first order the covariance of u itself, in coordinates, is
    A Q A^T with this A; the EKF uses it in its prediction.
    """
    t = float(u[2])  # type: ignore[index]
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def compose_many(start: ArrayLike, increments: ArrayLike) -> Array:
    """Dead reckoning: poses p_0 = start, p_{k+1} = p_k (+) u_k. Returns (N+1, 3)."""
    inc = np.asarray(increments, dtype=np.float64).reshape(-1, 3)
    out = np.empty((inc.shape[0] + 1, 3))
    out[0] = np.asarray(start, dtype=np.float64)
    for k in range(inc.shape[0]):
        out[k + 1] = compose(out[k], inc[k])
    return out


def range_bearing(pose: ArrayLike, landmark: ArrayLike) -> Array:
    """Measurement model h(x, l) = [sqrt(dx^2 + dy^2), wrap(atan2(dy, dx) - theta)]."""
    dx = float(landmark[0]) - float(pose[0])  # type: ignore[index]
    dy = float(landmark[1]) - float(pose[1])  # type: ignore[index]
    return np.array([math.hypot(dx, dy), wrap_angle(math.atan2(dy, dx) - float(pose[2]))])  # type: ignore[index]


def range_bearing_jacobians(pose: ArrayLike, landmark: ArrayLike) -> tuple[Array, Array]:
    """Jacobians (H_x (2x3), H_l (2x2)) of range_bearing with respect to pose and landmark.

    With q = dx^2 + dy^2, r = sqrt(q):
      H_x = [[-dx/r, -dy/r, 0], [dy/q, -dx/q, -1]],  H_l = [[dx/r, dy/r], [-dy/q, dx/q]]
    """
    dx = float(landmark[0]) - float(pose[0])  # type: ignore[index]
    dy = float(landmark[1]) - float(pose[1])  # type: ignore[index]
    q = dx * dx + dy * dy
    r = math.sqrt(q)
    Hl = np.array([[dx / r, dy / r], [-dy / q, dx / q]])
    Hx = np.array([[-dx / r, -dy / r, 0.0], [dy / q, -dx / q, -1.0]])
    return Hx, Hl


def landmark_from_range_bearing(pose: ArrayLike, z: ArrayLike) -> Array:
    """Inverse measurement model g(x, z) = [x + r cos(theta + b), y + r sin(theta + b)]."""
    r, b = float(z[0]), float(z[1])  # type: ignore[index]
    a = float(pose[2]) + b  # type: ignore[index]
    return np.array([float(pose[0]) + r * math.cos(a), float(pose[1]) + r * math.sin(a)])  # type: ignore[index]


def landmark_from_range_bearing_jacobians(pose: ArrayLike, z: ArrayLike) -> tuple[Array, Array]:
    """Jacobians (G_x (2x3), G_z (2x2)) of the inverse model with respect to pose and z."""
    r, b = float(z[0]), float(z[1])  # type: ignore[index]
    a = float(pose[2]) + b  # type: ignore[index]
    c, s = math.cos(a), math.sin(a)
    Gx = np.array([[1.0, 0.0, -r * s], [0.0, 1.0, r * c]])
    Gz = np.array([[c, -r * s], [s, r * c]])
    return Gx, Gz


def pose_error(estimate: ArrayLike, truth: ArrayLike) -> Array:
    """Unaligned error e = [x - x_hat, y - y_hat, wrap(theta - theta_hat)] (rows if 2-D)."""
    est = np.asarray(estimate, dtype=np.float64)
    tru = np.asarray(truth, dtype=np.float64)
    e = tru - est
    e[..., 2] = wrap_angle(e[..., 2])
    return e


def body_to_world_cov(pose: ArrayLike, cov_body: ArrayLike) -> Array:
    """Rotate a body-frame pose covariance into the world frame.

    A = blockdiag(R(theta), 1);  Sigma_w = A Sigma_b A^T
    """
    A = perturbation_jacobian(pose)
    C = np.asarray(cov_body, dtype=np.float64)
    return A @ C @ A.T


def world_to_body_cov(pose: ArrayLike, cov_world: ArrayLike) -> Array:
    """Inverse of :func:`body_to_world_cov`."""
    A = perturbation_jacobian(pose)
    C = np.asarray(cov_world, dtype=np.float64)
    return A.T @ C @ A


def path_length(poses: ArrayLike) -> Array:
    """Distance travelled up to each pose along the chords, (N,) [m], from poses (N, >= 2).

    s_0 = 0,  s_k = s_{k-1} + ||p_k - p_{k-1}||  (an empty array for no poses)
    """
    p = np.asarray(poses, dtype=np.float64)
    if p.shape[0] == 0:
        return np.zeros(0)
    step = np.hypot(np.diff(p[:, 0]), np.diff(p[:, 1]))
    return np.concatenate([[0.0], np.cumsum(step)])
