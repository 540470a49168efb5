"""Baselines and the comparison harness: the PID and its anti-windup, the controller without
auxiliary system, measurement noise / delay / plant change in the simulator, the PID tuning,
the Monte Carlo through an injected executor, and the numpy law used for the speed figure."""

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pam_control import compare
from pam_control.core.control.baselines import PIDConfig, PIDController
from pam_control.core.errors import ConfigError
from pam_control.core.config.scenario import load_scenario
from pam_control.core.sim.simulator import simulate


def _windup(form: str, seconds: float = 5.0) -> float:
    """The integrator after `seconds` with the valve stuck at +0.75 V and e = 0.5 rad."""
    c = PIDController(PIDConfig(kp=1.0, ki=2.0, kd=0.5, anti_windup=form))
    u = None
    for _ in range(int(seconds * 1000)):
        sig = c.step(0.0, 0.0, 0.5, 0.0, 0.0, u, 1e-3)
        u = max(min(sig.v_cmd, 0.75), -0.75)
    return c.integral


def test_pid_law_and_no_windup():
    c = PIDController(PIDConfig(kp=2.0, ki=3.0, kd=0.5, kff=0.1))
    s = c.step(0.1, 0.2, 0.3, 0.4, 0.5, None, 1e-3)
    assert_allclose(s.v, 2.0 * 0.2 + 0.5 * 0.2 + 0.1 * 0.5)        # no integral yet
    s = c.step(0.1, 0.2, 0.3, 0.4, 0.5, s.v, 1e-3)                  # unsaturated: u = v
    assert_allclose(c.integral, 1e-3 * 0.2)
    assert s.e == pytest.approx(0.1 - 0.3) and s.delta_u == 0.0
    plain, back, cond = (_windup(f) for f in ('none', 'back_calculation', 'conditional'))
    assert plain == pytest.approx(0.5 * 5.0, rel=1e-3)               # e * t: wound up
    # conditional: integrates until v = kp e + ki I reaches u_M, then freezes there
    assert cond == pytest.approx((0.75 - 0.5) / 2.0, abs=2e-3)
    assert 0.0 < back < 0.2 * plain                                # held back by (u - v) / T_t
    assert _windup('back_calculation', 10.0) == pytest.approx(back, rel=1e-3)   # it settles


def test_pid_rejects_nan():
    with pytest.raises(Exception, match='non-finite'):
        PIDController(PIDConfig()).step(math.nan, 0.0, 0.0, 0.0, 0.0, None, 1e-3)


def test_without_auxiliary_r_stays_zero_and_equals_paper_when_unsaturated():
    off = simulate(load_scenario('case1_sin', ['controller.auxiliary=disabled']))
    assert off.metrics['saturation_fraction'] > 0.0
    assert np.all(off['r1'] == 0.0) and np.all(off['r2'] == 0.0)
    on = simulate(load_scenario('case1_sin'))
    assert np.any(on['r1'] != 0.0)
    # no saturation (u_M large): delta_u = 0, so r1 = r2 = 0 anyway and the runs are equal
    big = ['plant.u_M=100.0', 'sim.duration=3.0']
    a = simulate(load_scenario('case1_sin', big + ['controller.auxiliary=disabled']))
    b = simulate(load_scenario('case1_sin', big))
    assert_allclose(a['x1'], b['x1'], rtol=0, atol=1e-12)


def test_measurement_noise_delay_and_change():
    base = ['sim.duration=2.0']
    clean = simulate(load_scenario('case1_sin', base))
    noisy = simulate(load_scenario('case1_sin', base + ['sim.noise_x1=0.01']))
    again = simulate(load_scenario('case1_sin', base + ['sim.noise_x1=0.01']))
    assert_allclose(noisy['x1'], again['x1'], rtol=0, atol=0)      # seeded
    meas = noisy['e'] + noisy['y_r'] - noisy['x1']                 # what the controller saw
    assert 0.005 < np.std(meas) < 0.02 and not np.allclose(noisy['x1'], clean['x1'])
    d = simulate(load_scenario('case1_sin', base + ['sim.measurement_delay=0.005']))
    seen = d['e'] + d['y_r']
    assert_allclose(seen[5:], d['x1'][:-5], rtol=0, atol=1e-15)    # 5 periods late
    assert np.all(seen[:5] == d['x1'][0])
    ch = ['sim.change=plant.linear.d2=0.975 plant.linear.b0=1.6']
    now = simulate(load_scenario('case1_sin', base + ch + ['sim.change_at=0.0']))
    direct = simulate(load_scenario('case1_sin', base + [
        'plant.linear.d2=0.975', 'plant.linear.b0=1.6', 'controller.b0=2.0']))
    assert_allclose(now['x1'], direct['x1'], rtol=0, atol=0)
    late = simulate(load_scenario('case1_sin', base + ch + ['sim.change_at=1.0']))
    k = 1000
    assert_allclose(late['x1'][:k + 1], clean['x1'][:k + 1], rtol=0, atol=0)
    assert not np.allclose(late['x1'][k + 50:], clean['x1'][k + 50:])


def test_bad_comparison_inputs_are_clear():
    with pytest.raises(ConfigError, match='only plant'):
        load_scenario('case1_sin', ['sim.change=controller.gains.c1=2.0'])
    with pytest.raises(ConfigError, match='sampled mode'):
        simulate(load_scenario('case1_sin', ['sim.mode=continuous', 'sim.noise_x1=0.1']))
    with pytest.raises(ConfigError, match='expected one of'):
        compare.task_for(compare.CASES[0], 'lqr', None)
    with pytest.raises(ConfigError, match='gains'):
        compare.task_for(compare.CASES[0], 'pid', None)
    with pytest.raises(ConfigError, match='linear'):
        compare.draws(load_scenario('physical_sin'), 3, 0)


def test_draws_are_seeded_and_in_their_ranges():
    sc = load_scenario('case1_sin')
    a, b = compare.draws(sc, 50, 3), compare.draws(sc, 50, 3)
    assert a == b and a != compare.draws(sc, 50, 4)
    for d in a:
        s = load_scenario('case1_sin', list(d))
        assert 0.05 <= s.plant.linear.d1 <= 0.15 and 0.325 <= s.plant.linear.d2 <= 0.975
        assert 1.6 <= s.plant.linear.b0 <= 2.4 and 0.525 <= s.plant.u_M <= 0.975
        assert abs(s.plant.x0[0] - 2.5) <= 0.5 and abs(s.plant.x0[1]) <= 0.5
        assert s.controller.b0 == 2.0               # the controller keeps the nominal b0


def test_monte_carlo_through_any_executor(monkeypatch):
    case = compare.Case('c', 'case1_sin', ('sim.duration=1.0', 'metrics.t_start=0.5'))
    pid = PIDConfig(kp=20.0, kd=1.0)
    serial = compare.monte_carlo(case, ['paper_sign', 'pid'], 4, 11, {'case1': pid},
                                 executor=_Serial())
    with ThreadPoolExecutor(2) as ex:
        threaded = compare.monte_carlo(case, ['paper_sign', 'pid'], 4, 11, {'case1': pid},
                                       executor=ex)
    assert serial == threaded
    s = compare.summarise(serial['paper_sign'])
    assert s['n'] == 4 and 0.0 <= s['bounded_share'] <= 1.0


@pytest.mark.slow
def test_pid_tuning_is_reproducible_and_keeps_the_noise_budget():
    # pam-tune's search (compare.tune_pid is its caller) on a small budget: 3 generations
    with ThreadPoolExecutor(2) as ex:
        p1, r1 = compare.tune_pid('case1_sin', ex, budget=45)
        p2, r2 = compare.tune_pid('case1_sin', ex, budget=45)
    assert p1 == p2 and r1 == r2 and r1['candidates'] == 45 and 0 < r1['runs'] <= 45
    assert math.hypot(p1.kp * compare.SIGMA_X1, p1.kd * compare.SIGMA_X2) <= 0.1 * 0.75
    m = compare.run_task(compare.task_for(compare.CASES[0], 'pid', p1))
    assert m['bounded'] and m['rms_error'] == pytest.approx(r1['rms_error'])


class _Serial:
    """A minimal concurrent.futures-style executor that runs at submit (for the test)."""

    def submit(self, fn, *args):
        class F:
            def __init__(self, v):
                self.v = v

            def result(self):
                return self.v
        return F(fn(*args))


def test_solve_ivp_loop_simulates_the_same_loop():
    sc = load_scenario('case1_sin', ['sim.duration=0.5'])
    a = simulate(sc)
    b = compare.solve_ivp_loop(sc, 0.5)
    assert len(b['t']) == len(a['t']) == 501
    assert np.max(np.abs(a['x1'] - b['x1'])) < 1e-3      # RK45 at its default tolerances
