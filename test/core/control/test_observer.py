"""The velocity observer against closed forms: Kalata's steady state of the double integrator,
and the error variance a simulated joint gives against the filter's own."""

import math

import numpy as np
import pytest

from pam_control.core.control.observer import (Observer, VelocityObserver, _discretize,
                                                alpha_beta, kalata, kalman_48,
                                                quantization_noise)
from pam_control.core.errors import ConfigError

T = 1e-3


def test_the_double_integrators_filter_is_kalatas_closed_form():
    for sigma_a, sigma_y in ((50.0, 0.5e-3), (5.0, quantization_noise(4096)), (2000.0, 1e-4)):
        obs = kalman_48(0.0, 0.0, 0.0, 0.0, 0.0, T, sigma_a, sigma_y)
        a, b = kalata(sigma_a * T * T / sigma_y)
        assert obs.gain == pytest.approx((a, b / T), rel=1e-9)
        P = obs.covariance
        s2 = sigma_y ** 2
        assert P[0, 0] == pytest.approx(a * s2, rel=1e-9)
        assert P[0, 1] == pytest.approx(b * s2 / T, rel=1e-9)
        assert P[1, 1] == pytest.approx(b * (a - b / 2.0) / (1.0 - a) * s2 / T ** 2, rel=1e-9)


def test_alpha_beta_with_kalatas_gains_is_the_same_filter():
    sigma_a, sigma_y = 20.0, quantization_noise(4096)
    kf = kalman_48(0.0, 0.0, 0.0, 0.0, 0.0, T, sigma_a, sigma_y)
    ab = alpha_beta(*kalata(sigma_a * T * T / sigma_y), T)
    rng = np.random.default_rng(1)
    for y in np.cumsum(rng.normal(0.0, 1e-3, 500)):
        assert kf.step(float(y), 0.3) == pytest.approx(ab.step(float(y), 0.3), rel=1e-9,
                                                        abs=1e-12)


def _joint(obs, phi, gam_u, gam_c, g_a, sigma_a, q, n, seed, u=lambda k: 0.0):
    """Simulate x_{k+1} = phi x_k + gam_u u_k + gam_c + g_a a_k (a_k ~ N(0, sigma_a^2), held),
    the position read by an encoder of step q. Returns, once the observer has settled, its
    errors (x1, x2) and the error of the differenced encoder's velocity."""
    rng = np.random.default_rng(seed)
    acc = rng.normal(0.0, sigma_a, n)
    x = np.zeros(phi.shape[0])
    err = np.empty((n, 3))
    uk, y_last = 0.0, 0.0
    for k in range(n):
        y = math.floor(x[0] / q + 0.5) * q
        e1, e2 = obs.step(y, uk)
        err[k] = e1 - x[0], e2 - x[1], (y - y_last) / T - x[1]
        y_last = y
        uk = u(k)
        x = phi @ x + gam_u * uk + gam_c + g_a * acc[k]
    return err[2000:]


Q4096 = 2.0 * math.pi / 4096


def test_a_double_integrators_velocity_from_quantized_position_has_the_filters_variance():
    # 4096 counts (q = 1.53 mrad): the joint, driven by the random acceleration, crosses counts
    # often enough that the rounding error is close to white with variance q^2 / 12, the
    # filter's R (measured: the empirical variance 0.98-1.00 of the filter's own, sigma_a 20 to
    # 2000, on both models)
    sigma_a = 200.0
    obs = kalman_48(0.0, 0.0, 0.0, 0.0, 0.0, T, sigma_a, quantization_noise(4096))
    phi = np.array([[1.0, T], [0.0, 1.0]])
    err = _joint(obs, phi, np.zeros(2), np.zeros(2), np.array([T * T / 2.0, T]), sigma_a,
                 Q4096, 60_000, 7)
    var = err.var(axis=0)
    P = obs.covariance
    assert var[1] == pytest.approx(P[1, 1], rel=0.15), (var, np.diag(P))
    assert var[0] == pytest.approx(P[0, 0], rel=0.2), (var, np.diag(P))
    assert abs(err[:, 1].mean()) < 0.1 * math.sqrt(P[1, 1])
    # the differenced encoder, for scale: its velocity error's variance is several times the
    # filter's (here about 6 times; 43 at sigma_a = 50, 1.05 at 2000: a joint that fast gives
    # the model nothing to add)
    assert var[2] > 3.0 * var[1], var


def test_the_valves_lag_is_a_third_state_and_the_variance_holds():
    # (48) of physical_sin's order of size with a 40 ms valve, driven by a sine: the three-state
    # filter's velocity error against its own covariance
    d1, d2, b0, c, tau = -30.0, -4.0, 80.0, 1.5, 0.04
    sigma_a = 50.0
    obs = kalman_48(d1, d2, b0, c, tau, T, sigma_a, quantization_noise(4096))
    phi = np.array(obs.phi)
    g_a = _discretize(np.array([[0.0, 1.0, 0.0], [d1, d2, b0], [0.0, 0.0, -1.0 / tau]]),
                      np.array([[0.0], [1.0], [0.0]]), T)[1][:, 0]
    err = _joint(obs, phi, np.array(obs.gamma_u), np.array(obs.gamma_c), g_a, sigma_a, Q4096,
                 40_000, 3, u=lambda k: 0.5 * math.sin(2.0 * math.pi * 0.5 * k * T))
    var = err.var(axis=0)
    P = obs.covariance
    assert var[1] == pytest.approx(P[1, 1], rel=0.15), (var, np.diag(P))
    assert var[2] > 10.0 * var[1], var          # measured: 43 times


def test_the_disturbance_state_removes_the_bias_a_wrong_model_leaves():
    # (48) with a 40 ms valve, and an acceleration the filter's model lacks: a constant 20
    # rad/s^2 plus a slow 0.5 Hz sine of 10 (what dry friction, hysteresis and a load add on a
    # rig). Without the fourth state the velocity's estimate carries a bias; with it, the mean
    # error is a small part of the filter's own standard deviation, and its variance is near
    # the covariance the filter reports for the white part (the disturbance's is not white).
    d1, d2, b0, c, tau = -30.0, -4.0, 80.0, 0.0, 0.04
    sigma_a, q = 50.0, Q4096
    A = np.array([[0.0, 1.0, 0.0], [d1, d2, b0], [0.0, 0.0, -1.0 / tau]])
    B = np.array([[0.0, 0.0], [0.0, 1.0], [1.0 / tau, 0.0]])
    phi, gam = _discretize(A, B, T)
    n = 30_000
    rng = np.random.default_rng(4)
    acc = rng.normal(0.0, sigma_a, n)
    k = np.arange(n)
    dist = 20.0 + 10.0 * np.sin(2.0 * math.pi * 0.5 * k * T)
    errs = {}
    for name, dn in (('white', 0.0), ('state', 2000.0)):
        obs = kalman_48(d1, d2, b0, c, tau, T, sigma_a, quantization_noise(4096),
                        disturbance_noise=dn)
        assert len(obs.gain) == (3 if dn == 0.0 else 4)
        x = np.zeros(3)
        e = np.empty(n)
        uk = 0.0
        for i in range(n):
            y = math.floor(x[0] / q + 0.5) * q
            e[i] = obs.step(y, uk)[1] - x[1]
            uk = 0.5 * math.sin(2.0 * math.pi * 0.5 * i * T)
            x = phi @ x + gam[:, 0] * uk + gam[:, 1] * (acc[i] + dist[i])
        errs[name] = (e[3000:], obs.covariance)
    e, P = errs['white']
    sd = math.sqrt(P[1, 1])
    assert abs(e.mean()) > 0.4 * sd, (e.mean(), sd)         # measured: 0.75-0.78 sd
    e, P = errs['state']
    sd = math.sqrt(P[1, 1])
    assert abs(e.mean()) < 0.05 * sd, (e.mean(), sd)        # measured: 0.0003-0.0009 sd
    # measured 0.92-0.93 of the filter's own variance (seeds 4-6)
    assert e.var() == pytest.approx(P[1, 1], rel=0.25), (e.var(), P[1, 1])


def test_the_disturbance_state_without_a_valve_lag_and_in_the_loop():
    # tau = 0: four states, w's row and column zero; the loop's VelocityObserver builds it
    f = kalman_48(-30.0, -4.0, 80.0, 0.0, 0.0, T, 50.0, 4.4e-4, disturbance_noise=100.0)
    assert len(f.gain) == 4 and f.gain[2] == 0.0 and all(v == 0.0 for v in f.phi[2])
    ob = VelocityObserver(Observer(kind='kalman', valve_tau=0.04, disturbance_noise=500.0), 80.0)
    ob.x2(0.1, 0.7, 1.0, 0.0, None)
    ob.x2(0.1007, 0.7, 1.0, T, T)
    assert len(ob.f.gain) == 4 and ob.f.x[3] == 0.0       # d starts at 0
    assert math.isfinite(ob.x2(0.1014, 0.7, 1.0, T, T))
    with pytest.raises(ConfigError, match='disturbance_noise'):
        kalman_48(0.0, 0.0, 1.0, 0.0, 0.0, T, 1.0, 1e-3, disturbance_noise=-1.0)


def test_bad_inputs_are_clear_errors():
    with pytest.raises(ConfigError, match='accel_noise'):
        kalman_48(0.0, 0.0, 1.0, 0.0, 0.0, T, 0.0, 1e-3)
    with pytest.raises(ConfigError, match='tau'):
        kalman_48(0.0, 0.0, 1.0, 0.0, -0.1, T, 1.0, 1e-3)
    with pytest.raises(ConfigError, match='alpha'):
        alpha_beta(1.2, 0.5, T)
    with pytest.raises(ConfigError):
        quantization_noise(0)
    obs = alpha_beta(0.5, 0.2, T)
    obs.step(0.1, 0.0)
    state = list(obs.x)
    with pytest.raises(ValueError, match='non-finite'):
        obs.step(float('nan'), 0.0)
    assert obs.x == state


# -- the observer in the loop (controller.observer) -------------------------------------------
#: the model pam-identify fits on rig_sin's excitation (docs/rig.md), rounded
RIG_MODEL = ['controller.observer.d1=-265.0', 'controller.observer.d2=-6.4',
             'controller.observer.valve_tau=0.039', 'controller.observer.valve_delay=0.008']


def test_the_observer_is_off_by_default_and_the_loop_has_none():
    import dataclasses
    from pam_control.core.config.scenario import load_scenario, resolve_b0
    from pam_control.core.config.settings import ControllerNodeSettings
    from pam_control.core.control.control_loop import ControllerLoop
    sc = load_scenario('rig_sin')
    assert sc.controller.observer == Observer() and Observer().kind == 'none'
    cfg = dataclasses.replace(sc.controller, b0=resolve_b0(sc))
    loop = ControllerLoop(cfg, ControllerNodeSettings())
    assert loop.observer is None
    on = dataclasses.replace(cfg, observer=Observer(kind='kalman'))
    loop.reconfigure(on)
    assert isinstance(loop.observer, VelocityObserver) and loop.observer.b0 == cfg.b0
    loop.reconfigure(cfg)
    assert loop.observer is None


def test_the_velocity_observer_starts_from_the_joint_states_x2_and_again_after_a_gap():
    ob = VelocityObserver(Observer(kind='kalman', valve_tau=0.04), 80.0)
    assert ob.x2(0.1, 0.7, 1.0, 0.0, None) == 0.7        # the first sample: no period yet
    assert ob.x2(0.1007, 0.8, 1.0, T, T) == 0.8          # the period known: the filter starts
    assert ob.T == T and len(ob.f.gain) == 3
    x2 = ob.x2(0.1014, 0.9, 1.0, T, T)
    assert x2 != 0.9 and math.isfinite(x2)               # from here on, its estimate
    assert ob.x2(0.2, -0.3, 1.0, 0.0, T) == -0.3         # dt 0 (a gap): started again
    ob.reset()
    assert ob.x2(0.2, 0.25, 1.0, T, T) == 0.25
    # a period 10 % off the filter's: discretized again (wall mode, observer.period 0)
    ob.x2(0.2002, 0.25, 1.0, 2 * T, 2 * T)
    assert ob.T == 2 * T
    fixed = VelocityObserver(Observer(kind='alpha_beta', period=T), 80.0)
    fixed.x2(0.0, 0.0, 0.0, 0.0, None)
    fixed.x2(0.0, 0.0, 0.0, 2 * T, 2 * T)
    assert fixed.T == T                                  # observer.period: kept
    lam = 50.0 * T * T / 4.4e-4                          # the defaults' tracking index
    a, b = kalata(lam)
    assert fixed.f.gain == pytest.approx((a, b / T), rel=1e-12)
    with pytest.raises(ValueError, match='non-finite'):
        fixed.x2(math.nan, 0.0, 0.0, T, T)


@pytest.mark.parametrize('kind, sets', [('kalman', RIG_MODEL + ['controller.observer.'
                                                                'accel_noise=100.0']),
                                        ('alpha_beta', [])])
def test_the_observer_smooths_the_command_on_a_rig_at_the_same_error(kind, sets):
    # rig_sin for 20 s with its scenario's gains: x2 differenced from 4096 counts through the
    # driver's 100 Hz filter (off) against the observer's. Measured 2026-12-22: TV(u) 2106 V
    # off, 546 with the Kalman filter (accel_noise 100), 299 with alpha-beta (the defaults);
    # RMS 0.0399, 0.0430, 0.0396 rad. Margins: TV(u) below 0.4 of off, RMS within 1.25.
    from pam_control.core.config.scenario import load_scenario
    from pam_control.core.sim.simulator import simulate
    off = simulate(load_scenario('rig_sin'), engine='pure').metrics
    on = simulate(load_scenario('rig_sin', [f'controller.observer.kind={kind}', *sets]),
                  engine='pure').metrics
    assert on['engine']['path'] == 'pure'
    assert on['total_variation_u'] < 0.4 * off['total_variation_u'], (on, off)
    assert on['rms_error'] < 1.25 * off['rms_error']
    assert on['bounded'] and not on['limit_cycle'] and on['saturation_fraction'] == 0.0


def test_the_observer_needs_the_sampled_mode_and_the_control_period_for_the_compiled_loop():
    # the sweeps' loop runs the same kernel (core.control.observer.observe: test_sweep.py
    # compares it to the bit); a filter discretized at another period is left to the full
    # simulator
    from pam_control.core.config.scenario import load_scenario
    from pam_control.core.sim import sweep
    from pam_control.core.sim.simulator import simulate
    sc = load_scenario('case1_sin', ['controller.observer.kind=alpha_beta'])
    assert sweep.unsupported(sc) is None
    sc = load_scenario('case1_sin', ['controller.observer.kind=alpha_beta',
                                     'controller.observer.period=0.002'])
    assert 'another period' in sweep.unsupported(sc)
    with pytest.raises(ConfigError, match='sampled mode'):
        simulate(load_scenario('case1_sin', ['controller.observer.kind=alpha_beta',
                                             'sim.mode=continuous']))
