"""The localization filters on the lecture's 1-D corridor and on small 3-D checks: the grid
filter equals the exact Bayes filter, MCL approaches the grid posterior as particles grow, and
the particle primitives (log-sum-exp, low-variance resampling, the KLD bound)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.stats import norm

from slamcmp.datasets.localization import uniform_prior
from slamcmp.datasets.types import KnownMap, ScenarioInfo, SensorSpec, Step
from slamcmp.estimators.localization_grid import (
    GridLocalization,
    GridLocConfig,
    correct_log,
    predict_1d,
)
from slamcmp.estimators.localization_mcl import (
    MCLConfig,
    MCLocalization,
    effective_sample_size,
    in_view_counts,
    kld_bound,
    low_variance_indices,
    normalise_log_weights,
)

N_CELLS = 101  # odd: no Nyquist bin in the real FFT
DOORS = (10, 11, 25, 26, 60, 61)  # three doors, two cells wide
SHIFT, SIGMA = 3.4, 2.5  # cells per step, motion noise in cells
P_DOOR = np.where(np.isin(np.arange(N_CELLS), DOORS), 0.6, 0.05)  # p(z = door | cell)


def _loglik(z_door: bool) -> np.ndarray:
    return np.log(P_DOOR if z_door else 1.0 - P_DOOR)


def _exact_predict(bel: np.ndarray) -> np.ndarray:
    """sum_j p(i | j, u) bel(j) with p the Gaussian sampled at the cell offsets, periodic."""
    i = np.arange(N_CELLS)
    off = (i[:, None] - i[None, :] - SHIFT + N_CELLS / 2) % N_CELLS - N_CELLS / 2
    K = sum(norm.pdf(off + m * N_CELLS, scale=SIGMA) for m in (-1, 0, 1))
    out = K @ bel
    return out / out.sum()


START = 46.6  # the true start (cells)
# what the robot senses driving from START at SHIFT cells per step (door or not)
MEASURED = tuple(bool(int(START + SHIFT * t) % N_CELLS in DOORS) for t in range(1, 11))


def _corridor_grid(prior: np.ndarray) -> list[np.ndarray]:
    bel, out = prior, []
    for z in MEASURED:
        bel = correct_log(predict_1d(bel, SHIFT, SIGMA), _loglik(z))
        out.append(bel)
    return out


def test_grid_filter_equals_the_exact_bayes_filter_on_the_corridor():
    bel = np.full(N_CELLS, 1.0 / N_CELLS)
    exact = []
    for z in MEASURED:
        bel = _exact_predict(bel) * np.exp(_loglik(z))
        bel = bel / bel.sum()
        exact.append(bel)
    grid = _corridor_grid(np.full(N_CELLS, 1.0 / N_CELLS))
    for a, b in zip(grid, exact, strict=True):
        assert np.max(np.abs(a - b)) < 1e-12
    assert exact[-1].max() > 1.5 / N_CELLS  # the doors seen did shape the belief


def _mcl_corridor_mean(n: int, rng: np.random.Generator, prior_mean: float) -> float:
    """The same corridor with particles (continuous positions; grid point i stands for
    [i - 1/2, i + 1/2)), built from
    the MCL module's primitives: motion sample, log-weights, low-variance resampling."""
    x = prior_mean + 3.0 * rng.standard_normal(n)
    logw = np.full(n, -math.log(n))
    for z in MEASURED:
        x = x + SHIFT + SIGMA * rng.standard_normal(n)
        cell = np.floor(x + 0.5).astype(int) % N_CELLS
        w, _ = normalise_log_weights(logw + _loglik(z)[cell])
        if effective_sample_size(w) < 0.5 * n:
            x = x[low_variance_indices(w, n, rng)]
            logw = np.full(n, -math.log(n))
        else:
            logw = np.log(w)
    return float(np.exp(logw) @ x)


def test_mcl_mean_approaches_the_grid_mean_as_particles_grow():
    # a prior around the true start (sd 3 cells): the posterior stays away from the wrap
    i = np.arange(N_CELLS)
    prior = norm.pdf(i, loc=START, scale=3.0)
    grid = _corridor_grid(prior / prior.sum())[-1]
    grid_mean = float(grid @ i)
    rng = np.random.default_rng(17)
    errs = []
    for n in (100, 1000, 10000):
        errs.append(np.mean([abs(_mcl_corridor_mean(n, rng, START) - grid_mean)
                             for _ in range(8)]))
    assert errs[0] > errs[1] > errs[2]
    # what remains at 10000 (~0.45 cell) is the grid's discretisation of the sharp door edges
    assert errs[2] < 0.5


def test_log_weights_survive_huge_log_likelihoods():
    w, lse = normalise_log_weights(np.array([-1e4, -1e4 + math.log(3.0)]))
    assert w == pytest.approx([0.25, 0.75])
    assert lse == pytest.approx(-1e4 + math.log(4.0))
    assert effective_sample_size(np.full(8, 1 / 8)) == pytest.approx(8.0)


def test_low_variance_resampling_keeps_proportions():
    rng = np.random.default_rng(3)
    w = np.array([0.5, 0.25, 0.125, 0.125])
    idx = low_variance_indices(w, 8, rng)
    assert np.bincount(idx, minlength=4).tolist() == [4, 2, 1, 1]  # systematic: exact here


def test_kld_bound_matches_fox_2003():
    # k = 2 bins, eps 0.05, z 2.326: (1/0.1) (1 - 2/9 + sqrt(2/9) 2.326)^3
    a = 2.0 / 9.0
    assert float(kld_bound(2, 0.05, 2.326)) == pytest.approx(10 * (1 - a + math.sqrt(a) * 2.326)
                                                              ** 3)
    k = np.array([10, 100, 1000])
    n = kld_bound(k, 0.05, 2.326)
    assert np.all(np.diff(n) > 0) and float(kld_bound(1, 0.05, 2.326)) == 1.0


def _info(prior_mean, prior_cov) -> ScenarioInfo:
    pos = np.array([[0.0, 0.0], [8.0, 0.0], [0.0, 8.0], [8.0, 8.0]])
    return ScenarioInfo("t", 10, 0.2, np.asarray(prior_mean, float), np.asarray(prior_cov, float),
                        SensorSpec(), KnownMap(np.arange(4), pos))


def test_grid_prediction_moves_the_belief_by_the_odometry():
    g = GridLocalization(GridLocConfig(cell_m=0.25, cell_deg=10.0, uniform_mix=0.0))
    g.reset(_info([4.0, 4.0, 0.35], np.diag([0.04, 0.04, 0.01])), np.random.default_rng(0))
    x0, _ = g.estimate()
    u = np.array([0.6, 0.1, 0.2])
    g.predict(u, np.diag([1e-4, 1e-4, 1e-5]))
    x1, _ = g.estimate()
    c, s = math.cos(x0[2]), math.sin(x0[2])
    assert x1[:2] == pytest.approx(x0[:2] + [c * u[0] - s * u[1], s * u[0] + c * u[1]], abs=0.02)
    assert x1[2] == pytest.approx(x0[2] + u[2], abs=0.01)
    assert g.belief.sum() == pytest.approx(1.0) and g.belief.min() >= 0.0


def test_uniform_prior_gives_a_flat_grid_and_max_particles():
    mean, cov = uniform_prior((-1.0, 9.0, -1.0, 9.0))
    g = GridLocalization(GridLocConfig(cell_m=0.5, cell_deg=30.0))
    g.reset(_info(mean, cov), np.random.default_rng(0))
    assert np.ptp(g.belief) == pytest.approx(0.0, abs=1e-15)
    m = MCLocalization(MCLConfig(max_particles=5000))
    m.reset(_info(mean, cov), np.random.default_rng(0))
    assert m.x.shape == (5000, 3)
    assert m.x[:, 0].min() >= -1.0 and m.x[:, 0].max() <= 9.0


def test_in_view_counts_by_range_interval_and_field_of_view():
    lm = np.array([[1.0, 0.0], [0.0, 3.0], [-5.0, 0.0], [0.2, 0.0]])
    x = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, math.pi]])
    sensor = SensorSpec(min_range=0.5, max_range=4.0, fov=2.0 * math.pi)
    # (1, 0) and (0, 3) are in range from both; (-5, 0) too far; (0.2, 0) too near
    assert in_view_counts(x, lm, sensor).tolist() == [2, 2]
    front = SensorSpec(min_range=0.5, max_range=6.0, fov=math.radians(100.0))
    # heading 0 sees (1, 0) ahead; heading pi sees (-5, 0) ahead; (0, 3) is 90 deg aside
    assert in_view_counts(x, lm, front).tolist() == [1, 1]


def test_negative_information_tells_a_lattice_shift_from_the_truth():
    """A row of landmarks 4 m apart; at the row's left end the robot sees one. The same
    observation fits the pose shifted by one spacing, which, though, expects a second
    landmark in view that was not seen."""
    lm = np.array([[0.0, 0.0], [4.0, 0.0], [8.0, 0.0]])
    info = dataclasses.replace(
        _info([-2.0, -1.0, 0.0], np.diag([0.01, 0.01, 0.001])),
        known_map=KnownMap(np.arange(3), lm),
        sensor=SensorSpec(sigma_range=0.05, sigma_bearing=0.01, max_range=4.5, min_range=0.1))
    truth = np.array([-2.0, -1.0, 0.0])
    z = np.array([[math.hypot(2.0, 1.0)], [math.atan2(1.0, 2.0)]])
    step = Step(k=1, odometry=np.zeros(3), odometry_cov=np.eye(3) * 1e-6,
                landmark_id=np.full(1, -1), z=np.reshape(z, (1, 2)))
    for negative in (False, True):
        m = MCLocalization(MCLConfig(particles=2, min_particles=1, negative_info=negative))
        m.reset(info, np.random.default_rng(0))
        m.x = np.array([truth, truth + [4.0, 0.0, 0.0]])
        m.logw = np.log(np.full(2, 0.5))
        m._injected = np.zeros(2, dtype=bool)
        m.weigh(step)
        w = np.exp(m.logw)
        # the shifted pose expects (0, 0) at 2.2 m as well: one miss, probability 0.05
        assert w[1] / w[0] == pytest.approx(0.05 if negative else 1.0, rel=1e-9)
