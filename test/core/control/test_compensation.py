"""What the controller adds for a real rig, from identified values (docs/rig.md): the valve
lead that cancels the fitted lag, the hysteresis cancelled from the fitted stop operators,
and what they leave alone."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pam_control.core.control.controller import (AdaptiveBacksteppingController, Compensation,
                                                 ControllerConfig)
from pam_control.core.errors import ConfigError
from pam_control.core.bringup.excitation import Excitation
from pam_control.core.bringup.identify import (FitOptions, GainRule, IdentificationError,
                                               controller_parameters, fit, phase_bound,
                                               stop_operators)
from pam_control.core.config.scenario import load_dict, load_scenario
from pam_control.core.sim.simulator import simulate

VALVE_ONLY = ['plant.physical.hysteresis=0', 'plant.friction.coulomb=0',
              'plant.friction.static=0', 'plant.valve.deadband=0', 'plant.sensor.counts_per_rev=0',
              'excitation.amplitude=1.0']
DOUBLED = [*VALVE_ONLY, 'plant.valve.tau=0.08', 'plant.valve.delay=0.015']


def _loop(scenario, plant_sets, params):
    """``scenario``'s plant and reference under ``plant_sets``, closed by ``params`` alone."""
    data = load_dict(scenario)
    data.pop('controller')
    sets = [*plant_sets, *(f'{k}={v}' for k, v in params.items())]
    return simulate(load_scenario(data, sets))


def test_the_lead_leaves_delta_u_at_zero_while_nothing_clips():
    # the lead changes what is sent, not what (14) sees: the valve applies every command, so
    # delta_u, seen through the lead's inverse, is exactly 0 and r1, r2 stay 0
    r = simulate(load_scenario('rig_sin', [*VALVE_ONLY, 'controller.compensation.valve_tau=0.04',
                                           'sim.duration=8']))
    assert np.max(np.abs(r['v_cmd'] - r['v'])) > 0.05       # the lead is at work
    assert np.all(r['delta_u'] == 0.0) and np.all(r['r1'] == 0.0) and np.all(r['r2'] == 0.0)
    assert np.array_equal(r['u_applied'], r['v_cmd'])


def test_the_lead_is_off_by_default_and_at_a_ratio_of_one():
    plain = simulate(load_scenario('rig_sin', ['sim.duration=4'])).metrics
    one = simulate(load_scenario('rig_sin', ['sim.duration=4',
                                             'controller.compensation.valve_tau=0.04',
                                             'controller.compensation.valve_lead=1'])).metrics
    assert one['rms_error'] == plain['rms_error']


def test_the_lead_lets_the_loop_past_the_bound_of_a_slow_valve():
    # rig_sin's valve alone, doubled (80 ms, 15 ms): without the lead the phase bound holds c
    # at 9.4 and rig_sin tracks at 0.03 rad; the lead's bound 0.5 / (tau / 4 + delay) gives
    # 14.3 and 0.0064 rad. The same c without the lead cycles.
    sc = load_scenario('rig_sin', [*DOUBLED, 'sim.duration=20', 'excitation.duration=20'])
    ex = simulate(sc, Excitation(sc.excitation))
    p = fit(ex['t'], ex['x1_measured'], ex['x2_measured'], ex['u_applied'], ex['v_cmd'],
            FitOptions(valve=True, highpass=1.0))
    assert p.valve_split and abs(p.tau / 0.08 - 1.0) < 0.05
    lead = controller_parameters(p, 1000.0)
    bound = controller_parameters(p, 1000.0, GainRule(valve_lead=1.0))
    assert lead['controller.compensation.valve_tau'] == pytest.approx(p.tau, abs=1e-6)
    assert 'controller.compensation.valve_tau' not in bound
    assert lead['controller.gains.c1'] == pytest.approx(
        0.5 / (p.tau / 4.0 + p.valve_delay), rel=1e-3)
    c = bound['controller.gains.c1']
    assert math.atan(c * p.tau) + c * p.valve_delay == pytest.approx(math.pi / 4, rel=1e-3)
    m_lead = _loop('rig_sin', DOUBLED, lead).metrics
    m_bound = _loop('rig_sin', DOUBLED, bound).metrics
    assert m_lead['rms_error'] < 0.01 and not m_lead['limit_cycle'], m_lead   # 0.0064
    assert m_bound['rms_error'] > 0.02 and not m_bound['limit_cycle'], m_bound   # 0.0315
    no_lead_same_c = {k: v for k, v in lead.items() if 'valve_' not in k}
    m = _loop('rig_sin', DOUBLED, no_lead_same_c).metrics
    # it oscillates: 4.07 mrad at 3.8 Hz (the criterion's 2 mrad twice over); its concentration
    # (0.82) is within 3 % of the limit-cycle verdict's 0.80, so the verdict is not asserted
    assert m['oscillation_rms'] > 2e-3 and 3.0 < m['oscillation_hz'] < 5.0, m


def test_the_hysteresis_compensation_cancels_the_fitted_stop_operators_exactly():
    r, h = (0.01, 0.05), (3.0, -2.0)
    base = ControllerConfig()
    comp = dataclasses.replace(base, compensation=Compensation(hysteresis_thresholds=r,
                                                               hysteresis_weights=h))
    a, b = AdaptiveBacksteppingController(base, 2.0), AdaptiveBacksteppingController(comp, 2.0)
    t = np.arange(0.0, 3.0, 1e-3)
    x1 = 0.08 * np.sin(2.0 * t) * np.exp(-0.3 * t)      # reversals of shrinking amplitude
    s = stop_operators(x1, r)
    for k, tk in enumerate(t):
        # u = None: no delta_u, so the two controllers' states stay the same
        sa = a.step(float(x1[k]), 0.0, 0.0, 0.0, 0.0, None, 1e-3)
        sb = b.step(float(x1[k]), 0.0, 0.0, 0.0, 0.0, None, 1e-3)
        want = sa.alpha_bar - (h[0] * s[k, 0] + h[1] * s[k, 1])
        assert sb.alpha_bar == pytest.approx(want, abs=1e-12), tk
        assert sb.v == pytest.approx(want / 2.0, abs=1e-12)


@pytest.mark.parametrize('sets, match', [
    (['controller.compensation.hysteresis_weights=[1.0, 2.0]'], 'one weight per threshold'),
    (['controller.compensation.hysteresis_weights=[1.0]'], 'must be > 0 under the weight'),
    (['controller.compensation.valve_lead=0.5'], 'valve_lead'),
])
def test_a_compensation_that_does_not_hold_together_is_refused(sets, match):
    with pytest.raises(ConfigError, match=match):
        load_scenario('rig_sin', sets)


def test_the_continuous_mode_refuses_the_sampled_compensations():
    for s in ('controller.compensation.valve_tau=0.04',
              'controller.compensation.hysteresis_thresholds=[0.01]'
              ';controller.compensation.hysteresis_weights=[1.0]'):
        sc = load_scenario('case1_sin', ['sim.mode=continuous', *s.split(';')])
        with pytest.raises(ConfigError, match='sampled controller'):
            simulate(sc)


def test_a_lead_switched_on_at_run_time_starts_without_a_bump():
    base = ControllerConfig()
    lead = dataclasses.replace(base, compensation=Compensation(valve_tau=0.04))
    c = AdaptiveBacksteppingController(base, 2.0)
    for k in range(200):
        s = c.step(0.1 * np.sin(k * 1e-3), 0.0, 0.0, 0.0, 0.0, None, 1e-3)
    c = c.reconfigured(lead, 2.0)
    n = c.step(0.1 * np.sin(200e-3), 0.0, 0.0, 0.0, 0.0, s.v_cmd, 1e-3)
    # the lead starts from the v last sent: its output is v, not 4 v
    assert abs(n.v_cmd - n.v) < 0.05 * abs(n.v), (n.v_cmd, n.v)
    assert abs(n.delta_u) < 0.05 * abs(n.v), n.delta_u


def test_the_phase_bound_is_the_root_of_the_valves_phase():
    assert phase_bound(0.04, 0.0, math.pi / 4) == pytest.approx(25.0)         # c tau = 1
    assert phase_bound(0.0, 0.01, 0.5) == pytest.approx(50.0)                 # c delay = 0.5
    c = phase_bound(0.04, 0.0075, math.pi / 4)
    assert math.atan(c * 0.04) + c * 0.0075 == pytest.approx(math.pi / 4, abs=1e-12)
    assert phase_bound(0.0, 0.0, 0.5) == math.inf
    with pytest.raises(ValueError):
        phase_bound(0.04, 0.0, 0.0)


def _excite_fit(sets):
    sc = load_scenario('rig_sin', [*sets, 'sim.duration=20', 'excitation.duration=20'])
    ex = simulate(sc, Excitation(sc.excitation))
    return fit(ex['t'], ex['x1_measured'], ex['x2_measured'], ex['u_applied'], ex['v_cmd'],
               FitOptions(valve=True, highpass=1.0, friction=True, hysteresis=True,
                          velocity='from_x1'))


def test_a_delay_four_times_the_rigs_is_tracked_with_its_oscillation_bounded():
    # 30 ms of delay behind the rig's 40 ms lag: the bound c <= 1 / (tau + delta) held a
    # limit cycle of 4.8 mrad, and so did the lead (2.4 mrad at 6.1 Hz). The phase bound's
    # gains track, but hold a 6.2 mrad oscillation at 5.0 Hz whose concentration (0.8006 on an
    # AMD EPYC, 0.80058 on an Intel Xeon) sits on the limit-cycle criterion's 0.80: which side
    # it falls on is the last bit of the fit, so this test asserts what holds with margin, the
    # tracking (0.0119 rad, 2.5x inside) and the oscillation's size (2x inside), not the verdict
    sets = ['plant.valve.delay=0.03']
    p = _excite_fit(sets)
    params = controller_parameters(p, 1000.0)
    assert 'controller.compensation.valve_tau' not in params      # delay > tau / 4
    m = _loop('rig_sin', sets, params).metrics
    assert m['rms_error'] < 0.03 and m['oscillation_rms'] < 0.0125, m


def test_a_valve_beyond_the_search_is_refused_not_fitted():
    # 80 ms of delay, beyond --max-valve-delay (50 ms): no gains are written
    with pytest.raises(IdentificationError, match='bound of the search'):
        _excite_fit(['plant.valve.delay=0.08'])
