"""The recoverable region of (48) against brute force (bang-bang from a grid of initial
states), the margin the controller reports, the remedy, and the Monte Carlo's feasibility."""

import math

import numpy as np
import pytest

from pam_control import compare
from pam_control.core.control.controller import AdaptiveBacksteppingController, ControllerConfig
from pam_control.core.errors import ConfigError
from pam_control.core.plant.model import disturbance_bound
from pam_control.core.params import build
from pam_control.core.control.recoverable import margin, region, region_or_plane, safe_limit
from pam_control.core.config.scenario import load_scenario
from pam_control.core.sim.simulator import simulate


def bang_bang(d1, d2, b0, u_M, eta_max, r, x1, x2, T=15.0, h=1e-3):
    """The strongest recovery there is for the unstable mode, u = -u_M sign(w x), against the
    worst disturbance, eta = +eta_max sign(w x); returns |w x| over time."""
    out = []
    for _ in range(int(T / h)):
        xi = r.w1 * x1 + r.w2 * x2
        s = 1.0 if xi >= 0.0 else -1.0
        u, eta = -u_M * s, eta_max * s
        x1, x2 = x1 + h * x2, x2 + h * (d1 * x1 + d2 * x2 + b0 * u + eta)
        out.append(abs(r.w1 * x1 + r.w2 * x2))
        if out[-1] > 100 * r.bound:
            break
    return np.array(out)


@pytest.mark.parametrize('d1,d2,b0,u_M,eta_max', [
    (0.1, 0.65, 2.0, 0.75, 0.0),       # Case 1
    (0.1, 0.65, 2.0, 0.75, 0.3),       # Case 1, |eta| <= D + delta = 0.3
    (0.88, 0.3, 3.0, 0.75, 0.2),       # Case 2
    (2.0, -1.0, 1.0, 1.0, 0.0),        # one unstable mode with damping
])
def test_strip_against_bang_bang(d1, d2, b0, u_M, eta_max):
    r = region(d1, d2, b0, u_M, eta_max)
    assert r.kind == 'strip'
    lam = r.lambda_u
    np.testing.assert_allclose(lam * lam - d2 * lam - d1, 0.0, atol=1e-12)
    # w is a left eigenvector: w A = lambda w
    np.testing.assert_allclose([r.w2 * d1, r.w1 + r.w2 * d2], [lam * r.w1, lam * r.w2],
                               atol=1e-12)
    inside = outside = 0
    for x1 in np.linspace(-4.0, 4.0, 9):
        for x2 in np.linspace(-4.0, 4.0, 9):
            m = margin(r, x1, x2)
            if abs(m) < 0.05:           # too close to the boundary for a finite simulation
                continue
            xi = bang_bang(d1, d2, b0, u_M, eta_max, r, x1, x2)
            if m > 0:
                inside += 1
                assert xi[-1] < 0.05 * r.bound + 1e-3, (x1, x2, m, xi[-1])
            else:
                outside += 1
                assert xi[-1] > 10 * r.bound, (x1, x2, m, xi[-1])
    assert inside >= 5 and outside >= 5


def test_the_other_cases():
    assert region(-311.0, -7.0, 84.9, 5.0).kind == 'plane'          # the physical joint
    assert margin(region(-311.0, -7.0, 84.9, 5.0), 100.0, 100.0) == 1.0
    assert region(-1.0, 0.0, 1.0, 1.0).kind == 'plane'              # a centre
    assert region(-1.0, 0.5, 1.0, 1.0).kind == 'unsupported'        # an unstable focus
    assert math.isnan(margin(region(-1.0, 0.5, 1.0, 1.0), 0.0, 0.0))
    assert region(-0.1, 1.0, 1.0, 1.0).kind == 'unsupported'        # two unstable real modes
    r = region(0.1, 0.65, 2.0, 0.75, eta_max=2.0)                    # disturbance beats u_M
    assert r.kind == 'empty' and margin(r, 0.0, 0.0) == -math.inf
    # case1_exp starts inside the strip, x(0) = (2.5, 0); it diverges because the paper's law
    # overshoots out of it (x2 about -2.5 rad/s near x1 = 0.5 at t = 1.5 s; docs/paper.md,
    # Section V)
    case1 = region(0.1, 0.65, 2.0, 0.75)
    assert margin(case1, 2.5, 0.0) > 0.8 and margin(case1, 0.5, -2.5) < 0.0
    with pytest.raises(ValueError):
        region(0.1, 0.65, 0.0, 0.75)
    with pytest.raises(ValueError):
        region(0.1, math.nan, 2.0, 0.75)


# -- the margin in the controller and the remedy ---------------------------------------------


def test_safe_limit_is_admissible_on_the_kept_edge_and_forbids_growth_there():
    r = region(0.1, 0.65, 2.0, 0.75, 0.2)
    keep, gamma, eta = 0.3, 2.0, 0.2
    edge = (1.0 - keep) * r.bound
    for xi in (edge, -edge):
        x2 = xi                                   # x1 = 0: w x = x2
        lim = safe_limit(r, 0.0, x2, 2.0, eta, keep, gamma)
        assert -0.75 <= lim < 0.0                 # pushing back, within u_M
        # at the limit, even the worst disturbance cannot make |xi| grow
        assert r.lambda_u * abs(xi) + 2.0 * lim + eta <= 1e-12
    assert safe_limit(region(-1.0, -1.0, 1.0, 1.0), 5.0, 5.0, 1.0, 0.0, 0.3, 2.0) == math.inf


def test_region_or_plane_handles_unknown_bound_and_bad_estimates():
    assert region_or_plane(0.1, 0.65, 2.0, math.inf, 0.2).kind == 'plane'
    assert region_or_plane(math.nan, 0.65, 2.0, 0.75, 0.2).kind == 'unsupported'
    assert region_or_plane(0.1, 0.65, 2.0, 0.75, 5.0).kind == 'empty'


def test_margin_signal_is_finite_and_one_without_a_bound():
    cfg = ControllerConfig()
    c = AdaptiveBacksteppingController(cfg, 2.0)
    assert c.step(2.5, 0.0, 1.0, 0.0, 0.0, None, 0.001).margin == 1.0
    sat = build(ControllerConfig, {'saturation': {'u_M': 0.75, 'model': 'nominal', 'd1': 0.1,
                                                  'd2': 0.65, 'eta': 'value',
                                                  'eta_max': 0.2}}, 'controller')
    c = AdaptiveBacksteppingController(sat, 2.0)
    r = region(0.1, 0.65, 2.0, 0.75, 0.2)
    s = c.step(2.5, 0.0, 1.0, 0.0, 0.0, None, 0.001)
    assert s.margin == pytest.approx(1.0 - abs(r.w1 * 2.5) / r.bound)
    s = c.step(40.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.001)
    assert s.margin < 0.0 and math.isfinite(s.margin)
    empty = build(ControllerConfig, {'saturation': {'u_M': 0.01, 'model': 'nominal',
                                                    'd1': 0.1, 'd2': 0.65}}, 'controller')
    assert AdaptiveBacksteppingController(empty, 2.0).step(
        0.0, 0.0, 0.0, 0.0, 0.0, None, 0.001).margin == -1000.0


def test_the_remedy_needs_a_valve_bound():
    with pytest.raises(ConfigError, match='saturation.u_M'):
        build(ControllerConfig, {'saturation': {'remedy': 'filter'}}, 'controller')


def test_observed_saturation_lowers_the_known_bound():
    cfg = build(ControllerConfig, {'saturation': {'u_M': 2.0, 'u_M_observed': True}},
                'controller')
    c = AdaptiveBacksteppingController(cfg, 2.0)
    s = c.step(2.5, 0.0, 0.0, 0.0, 0.0, None, 0.001)
    assert abs(s.v_cmd) > 0.6
    c.step(2.5, 0.0, 0.0, 0.0, 0.0, math.copysign(0.6, s.v_cmd), 0.001)
    assert c.u_M_known == pytest.approx(0.6)


PAPER = ('case1_sin', 'case1_exp', 'case2_sin', 'case2_exp')


def test_remedy_keeps_case1_exp_bounded_and_costs_the_others_at_most_10_percent():
    for name in PAPER:
        base = simulate(load_scenario(name)).metrics
        res = simulate(load_scenario(name, ['controller.saturation.remedy=filter']))
        m = res.metrics
        assert m['bounded'], name
        assert np.all(res['margin'] > 0.0) or name.startswith('case2'), name
        if name == 'case1_exp':
            assert not base['bounded']                  # the paper's law diverges
            e = np.abs(res['x1'] - res['y_r'])
            assert e[-2000:].max() < 1e-5               # and this converges
        else:
            assert m['rms_error'] <= 1.1 * base['rms_error'], name


def test_the_margin_warns_before_the_state_diverges():
    res = simulate(load_scenario('case1_exp'))
    t_out = res['t'][np.argmax(res['margin'] < 0.0)]
    # the warning seconds ahead: 5.9 s (t_unbounded 7.1 of an open-loop unstable plant, whose
    # last digits a CPU can move; > 7.0 here was 1.4 % from its threshold)
    assert 1.0 < t_out < 1.5 and res.metrics['t_unbounded'] - t_out > 5.0


def test_feasibility_of_the_paper_cases():
    f = compare.feasibility(load_scenario('case1_sin'))
    assert f['verdict'] == 'feasible'
    # sin t on d1 = 0.1, d2 = 0.65: |y_r'' - d1 y_r - d2 y_r'| peaks at sqrt(1.1^2 + 0.65^2)
    assert f['reference_need'] == pytest.approx(math.hypot(1.1, 0.65) + 0.2, rel=1e-4)
    assert f['authority'] == pytest.approx(1.5)
    # Case 2 starts just outside the strip that holds against every |eta| <= 0.1
    f = compare.feasibility(load_scenario('case2_sin'))
    assert f['verdict'] == 'infeasible' and 'x0' in f['why'] and f['x0_margin'] < 0.0
    f = compare.feasibility(load_scenario('case1_sin', ['plant.u_M=0.5']))
    assert f['verdict'] == 'infeasible' and 'reference' in f['why']
    assert disturbance_bound(load_scenario('case1_sin').plant.disturbance) == 0.2
    noisy = load_scenario('case1_sin', ['plant.disturbance=[{kind: noise, amplitude: 0.1}]'])
    assert compare.feasibility(noisy)['verdict'] == 'unknown'


def test_feasible_draws_and_summary():
    case = next(c for c in compare.CASES if c.label == 'case1_exp')
    feas = compare.monte_carlo_feasibility(case, 6, 3)
    assert len(feas) == 6 and all(f['verdict'] in ('feasible', 'infeasible') for f in feas)
    assert all(0.5 <= f['d2'] <= 1.5 and 0.7 <= f['u_M'] <= 1.3 for f in feas)
    runs = [{'bounded': i % 2 == 0, 'rms_error': 0.1} for i in range(6)]
    s = compare.summarise(runs, feas)
    assert s['feasible_n'] + s['infeasible_n'] + s['unknown_n'] == 6
    with pytest.raises(ValueError):
        compare.summarise(runs, feas[:3])
