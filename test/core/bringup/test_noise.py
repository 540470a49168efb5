"""The observer's noise levels from data (core.bringup.noise): the encoder's grid, the filter
as transfer functions against the loop's own step, and the acceleration's noise chosen where
the closed form says the best filter is."""

import math

import numpy as np
import pytest

from pam_control.core.bringup.noise import (CANDIDATES, DISTURBANCE_CANDIDATES, encoder_step,
                                            noise_levels, observer_velocity, position_noise)
from pam_control.core.control.observer import kalman_48, quantization_noise

T = 1e-3


def test_an_encoders_grid_is_read_from_its_positions_and_a_smooth_position_has_none():
    q = 2.0 * math.pi / 4096
    x = 0.4 * np.sin(np.linspace(0.0, 20.0, 20001))
    counts = np.rint(x / q) * q
    assert encoder_step(counts) == pytest.approx(q, rel=1e-9)
    # as a CSV prints it (10 significant digits): still the grid
    assert encoder_step(np.array([float(f'{v:.10g}') for v in counts])) == pytest.approx(
        q, rel=1e-7)
    assert position_noise(counts, T, 20.0) == (pytest.approx(quantization_noise(4096),
                                                             rel=1e-7), pytest.approx(q))
    assert encoder_step(x) is None
    noisy = x + np.random.default_rng(3).normal(0.0, 1e-4, x.size)
    s, grid = position_noise(noisy, T, 20.0)
    assert grid is None and s == pytest.approx(1e-4, rel=0.1)
    assert encoder_step(np.zeros(100)) is None                   # a still joint: no grid seen


@pytest.mark.parametrize('tau, delay, sigma_d', [(0.0, 0, 0.0), (0.04, 0, 0.0), (0.04, 8, 0.0),
                                                 (0.0, 0, 500.0), (0.04, 8, 1000.0)])
def test_the_filters_transfer_functions_are_its_step_from_a_zero_state(tau, delay, sigma_d):
    rng = np.random.default_rng(7)
    n = 3000
    u = np.cumsum(rng.normal(0.0, 0.05, n))
    x1 = np.cumsum(np.cumsum(rng.normal(0.0, 1e-5, n)))
    model = (-265.0, -6.4, 77.0, 0.3, tau)
    fast = observer_velocity(x1, u, T, model, 60.0, 4e-4, delay, sigma_d)
    f = kalman_48(*model, T, 60.0, 4e-4, delay, sigma_d)
    f.step(0.0, u[0])                              # started, then set to the zero state
    f.x = [0.0] * len(f.gain)
    slow = np.array([f.step(float(y), float(uk))[1] for y, uk in zip(x1, u)])
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-9 * max(1.0, np.abs(slow).max()))


def test_the_acceleration_noise_chosen_is_the_one_that_drives_the_joint():
    # a double integrator driven by white acceleration of sigma_a per period (the filter's
    # own model), read by a 4096-count encoder: the likelihood of the innovations is highest
    # at the true level, a candidate here (measured: 31.6 and 316 chosen, the innovations'
    # ratio 1.02 and 1.21, the rounding being no Gaussian; the neighbours score 0.041 and
    # 0.065 worse per sample at the least)
    q = 2.0 * math.pi / 4096
    for sigma_a in (CANDIDATES[4], CANDIDATES[8]):
        rng = np.random.default_rng(11)
        n = 30000
        a = rng.normal(0.0, sigma_a, n)
        x2 = np.cumsum(a) * T
        x1 = np.cumsum(x2) * T + 0.5 * np.cumsum(a) * T * T
        y = np.rint(x1 / q) * q
        lv = noise_levels(y, np.zeros(n), T, (0.0, 0.0, 0.0, 0.0, 0.0), 0, 20.0)
        assert lv.q == pytest.approx(q)
        assert lv.accel_noise == sigma_a, lv.table
        i = CANDIDATES.index(sigma_a)
        for nb in (CANDIDATES[i - 1], CANDIDATES[i + 1]):
            assert lv.nll(nb) - lv.nll(sigma_a) > 0.02, lv.table
        assert 0.7 < lv.consistency < 1.6
        # no disturbance in the data: a disturbance state adds nothing (measured: the
        # likeliest none, the smallest 10 rad/s^3 3e-5 to 2e-4 per sample worse)
        best_d = min(r[2] for r in lv.table if r[1] > 0.0)
        assert best_d - lv.nll(sigma_a) > -1e-3, lv.table


def test_a_random_walk_disturbance_is_found_and_its_level_chosen():
    # the same joint with an acceleration disturbance d' = j, j white of 1000 rad/s^3 held
    # over each period (the filter's fourth state): the likeliest pair is the truth, the
    # likeliest without the state 0.59-0.69 worse per sample, the disturbance's neighbours
    # 0.020-0.024 worse (seeds 11, 12; measured)
    q = 2.0 * math.pi / 4096
    sigma_a, sigma_d = CANDIDATES[4], DISTURBANCE_CANDIDATES[5]
    assert sigma_d == 1000.0
    rng = np.random.default_rng(11)
    n = 30000
    a = rng.normal(0.0, sigma_a, n)
    d = np.cumsum(rng.normal(0.0, sigma_d, n)) * T
    x1 = np.empty(n)
    x = v = 0.0
    for k in range(n):
        x1[k] = x
        acc = a[k] + d[k]
        x += v * T + 0.5 * acc * T * T
        v += acc * T
    lv = noise_levels(np.rint(x1 / q) * q, np.zeros(n), T, (0.0,) * 5, 0, 20.0)
    assert (lv.accel_noise, lv.disturbance_noise) == (sigma_a, sigma_d), lv.table
    none = min(r[2] for r in lv.table if r[1] == 0.0)
    assert none - lv.nll(sigma_a, sigma_d) > 0.3, lv.table
    for nb in (DISTURBANCE_CANDIDATES[4], DISTURBANCE_CANDIDATES[6]):
        assert lv.nll(sigma_a, nb) - lv.nll(sigma_a, sigma_d) > 0.01, lv.table
    assert 0.8 < lv.consistency < 1.25
