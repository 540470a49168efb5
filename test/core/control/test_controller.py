"""The controller: every equation of Section III, Lemma 1, the z2 identity, finiteness."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from numpy.testing import assert_allclose

from pam_control.core.control.controller import (AdaptiveBacksteppingController, ControllerConfig,
                                                 Robust, command, law, psi_sgn, rates)
from pam_control.core.errors import NumericalError
from pam_control.core.plant.model import LinearPlant, LinearPlantConfig, sat
from pam_control.core.params import build

CFG = ControllerConfig()


def test_psi_sgn_27():
    d0 = 0.1
    assert psi_sgn(0.5, d0) == 1.0 and psi_sgn(-0.1, d0) == -1.0
    assert psi_sgn(0.0, d0) == 0.0
    xi = 0.05
    assert_allclose(psi_sgn(xi, d0), xi / ((d0 ** 2 - xi ** 2) ** 2 + xi))
    assert_allclose(psi_sgn(-xi, d0), -psi_sgn(xi, d0))
    assert abs(psi_sgn(d0 - 1e-12, d0) - 1.0) < 1e-9       # continuous at |xi| = delta0


@pytest.mark.parametrize('delta0', [0.01, 0.1, 1.0, 3.0])
@pytest.mark.parametrize('eps', [1e-3, 0.1, 1.0, 10.0])
def test_lemma_1_over_a_grid(delta0, eps):
    # (29): |xi| - xi psi_sgn(xi / eps) <= eps delta0 for all xi
    xi = np.concatenate([np.linspace(-5 * eps * delta0, 5 * eps * delta0, 20001),
                         np.linspace(-100, 100, 2001)])
    gap = np.array([abs(x) - x * psi_sgn(x / eps, delta0) for x in xi])
    assert gap.max() <= eps * delta0 * (1 + 1e-12)
    assert gap.min() >= -1e-12          # psi_sgn never overshoots sign


def test_law_by_hand():
    x1, x2, yr, yrd, yrdd, r1, r2, d1h, d2h, Dh = 0.7, -0.2, 0.3, 0.9, -0.3, 0.05, -0.1, 0.2, \
        0.5, 0.03
    lw = law(CFG, 2.0, x1, x2, yr, yrd, yrdd, r1, r2, d1h, d2h, Dh)
    z1 = x1 - yr - r1                                        # (15)
    alpha1 = -1.0 * z1 - 1.0 * r1                            # (19)
    z2 = x2 - alpha1 - yrd - r2                              # (15)
    a1d = -1.0 * (x2 - yrd - (r2 - r1)) - 1.0 * (r2 - r1)    # d/dt (19) with (14), (16)
    delta = 0.1
    ab = (-z1 - z2 - d1h * x1 - d2h * x2 + yrdd - math.copysign(1, z2) * Dh - r2 + a1d
          - delta * psi_sgn(z2 * delta / 0.1, 0.1))          # (26)
    assert_allclose([lw.z1, lw.alpha1, lw.z2, lw.alpha1_dot, lw.alpha_bar],
                    [z1, alpha1, z2, a1d, ab], rtol=1e-14)
    assert_allclose(command(CFG, 2.0, ab), (ab / 2.0, ab / 2.0))     # (25), v = alpha_bar/b0
    lit = build(ControllerConfig, {'v_form': 'literal'})
    assert command(lit, 2.0, ab) == (ab, ab)                          # (25) as printed


def test_rates_14_28():
    out = rates(CFG, 2.0, 0.7, -0.2, 0.4, 0.05, -0.1, 0.2, 0.5, 0.03, -0.25)
    a = CFG.adaptation
    assert_allclose(out, (-0.1 - 0.05, 0.1 + 2.0 * -0.25,
                          a.eta_d1 * (0.4 * 0.7 - a.l_d1 * (0.2 - a.d10)),
                          a.eta_d2 * (0.4 * -0.2 - a.l_d2 * (0.5 - a.d20)),
                          a.eta_D * (0.4 - a.l_D * (0.03 - a.D0))))


@pytest.mark.parametrize('saturated', [False, True])
@pytest.mark.parametrize('d_term', ['sign', 'tanh', 'psi_sgn'])
def test_closed_loop_identity_for_z2_dot(saturated, d_term):
    # With v = alpha_bar / b0: z2_dot = -z1 - c2 z2 + d1~ x1 + d2~ x2 + eta - D_term - delta psi.
    # (14) absorbs delta_u, so it also holds when the valve saturates.
    cfg = build(ControllerConfig, {'robust': {'d_term': d_term}})
    d1, d2, b0 = 0.1, 0.65, 2.0
    eta = lambda t, x1, x2: 0.2 * math.sin(x1 + x2) * math.cos(t)  # noqa: E731
    plant = LinearPlant(LinearPlantConfig(d1=d1, d2=d2, b0=b0), 0.75, eta)
    rng = np.random.default_rng(1)
    for _ in range(200):
        t, x1, x2, r1, r2 = rng.uniform(-2, 2, 5)
        d1h, d2h, Dh = rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0, 1)
        yr, yrd, yrdd = math.sin(t), math.cos(t), -math.sin(t)
        lw = law(cfg, b0, x1, x2, yr, yrd, yrdd, r1, r2, d1h, d2h, Dh)
        v, _ = command(cfg, b0, lw.alpha_bar)
        u = sat(v, 0.75 if saturated else 1e9)
        _, x2dot = plant.deriv(t, x1, x2, u)
        _, r2dot, _, _, _ = rates(cfg, b0, x1, x2, lw.z2, r1, r2, d1h, d2h, Dh, u - v)
        z2dot = x2dot - lw.alpha1_dot - yrdd - r2dot                           # from (15)
        if d_term == 'sign':
            dt = math.copysign(1.0, lw.z2) * Dh
        elif d_term == 'tanh':
            dt = math.tanh(lw.z2 / cfg.robust.boundary_layer) * Dh
        else:
            dt = psi_sgn(lw.z2 / cfg.robust.boundary_layer, cfg.robust.delta0) * Dh
        delta = cfg.robust.delta_c
        rhs = (-lw.z1 - cfg.gains.c2 * lw.z2 + (d1 - d1h) * x1 + (d2 - d2h) * x2
               + eta(t, x1, x2) - dt - delta * psi_sgn(lw.z2 * delta / 0.1, 0.1))
        assert_allclose(z2dot, rhs, atol=1e-12)


def test_alpha1_dot_is_the_derivative_of_alpha1_along_a_trajectory():
    # Integrate plant + controller finely (continuous), differentiate alpha1 numerically.
    from pam_control.core.config.scenario import load_scenario
    from pam_control.core.sim.simulator import simulate
    res = simulate(load_scenario('case1_sin', ['sim.mode=continuous', 'sim.duration=3.0',
                                               'sim.continuous_step=1e-4']))
    t, a1, a1d = res['t'], res['alpha1'], res['alpha1_dot']
    num = np.gradient(a1, t)
    assert_allclose(a1d[10:-10], num[10:-10], atol=2e-3)


def test_step_is_euler_of_rates_then_law():
    c = AdaptiveBacksteppingController(CFG, 2.0)
    s0 = c.step(0.5, 0.1, 0.0, 1.0, 0.0, None, 0.001)
    s1 = c.step(0.51, 0.12, 0.001, 1.0, -0.001, 0.75, 0.001)
    du = 0.75 - s0.v
    rr = rates(CFG, 2.0, 0.5, 0.1, s0.z2, 0.0, 0.0, 0.2, 0.5, 0.0, du)
    st = [0.001 * r for r in rr]
    assert_allclose([s1.r1, s1.r2, s1.d1_hat, s1.d2_hat, s1.D_hat],
                    [st[0], st[1], 0.2 + st[2], 0.5 + st[3], max(st[4], 0.0)], rtol=1e-14)
    assert s1.delta_u == du and s1.u == 0.75
    lw = law(CFG, 2.0, 0.51, 0.12, 0.001, 1.0, -0.001, s1.r1, s1.r2, s1.d1_hat, s1.d2_hat,
             s1.D_hat)
    assert_allclose(s1.alpha_bar, lw.alpha_bar)


def test_v_limit_bounds_the_command_but_not_delta_u():
    cfg = build(ControllerConfig, {'v_limit': 1.0})
    c = AdaptiveBacksteppingController(cfg, 2.0)
    s = c.step(30.0, 0.0, 0.0, 0.0, 0.0, None, 0.001)
    assert s.v < -1.0 and s.v_cmd == -1.0
    s2 = c.step(30.0, 0.0, 0.0, 0.0, 0.0, -0.75, 0.001)
    assert s2.delta_u == -0.75 - s.v       # u - v with the designed v


def test_bad_inputs_raise_clearly():
    c = AdaptiveBacksteppingController(CFG, 2.0)
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(NumericalError):
            c.step(bad, 0.0, 0.0, 0.0, 0.0, None, 0.001)
    c.step(0.0, 0.0, 0.0, 0.0, 0.0, None, 0.001)
    with pytest.raises(ValueError, match='dt'):
        c.step(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(NumericalError):
        c.step(0.0, 0.0, 0.0, 0.0, 0.0, math.nan, 0.001)
    with pytest.raises(ValueError):
        AdaptiveBacksteppingController(CFG, 0.0)


def test_projection_keeps_estimates_in_their_box():
    cfg = build(ControllerConfig, {'adaptation': {'projection_bound': 1.0, 'eta_d1': 1e3}})
    c = AdaptiveBacksteppingController(cfg, 2.0)
    for _ in range(100):
        s = c.step(5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.01)
    assert abs(s.d1_hat) <= 1.0 and 0.0 <= s.D_hat <= 1.0


finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(finite, finite, finite, finite, finite, finite), min_size=1,
                max_size=5),
       st.floats(1e-6, 0.1), st.sampled_from(['sign', 'tanh', 'psi_sgn']),
       st.sampled_from(['inverse_b0', 'literal']))
def test_output_is_finite_for_any_finite_inputs(samples, dt, d_term, v_form):
    cfg = ControllerConfig(v_form=v_form, robust=Robust(d_term=d_term))
    c = AdaptiveBacksteppingController(cfg, 2.0)
    for x1, x2, yr, yrd, yrdd, u in samples:
        s = c.step(x1, x2, yr, yrd, yrdd, u, dt)
        assert all(math.isfinite(v) for v in s)
