"""Identification of a real rig's valve (pam-identify --valve): the lag and a delay of any
length, the band-pass that keeps a slow load out of them, the gain bound they set, and the
refusals (an excitation below the valve, a rig whose friction and hysteresis (48) cannot
explain)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import yaml

from pam_control.core.bringup.excitation import Excitation
from pam_control.core.bringup.identify import (FitOptions, GainRule, IdentificationError,
                                               controller_parameters, fit, valve_input)
from pam_control.cli.identify import write_params
from pam_control.core.bringup.noise import noise_levels, observer_model, observer_parameters
from pam_control.core.config.scenario import load_dict, load_scenario, params_file_overrides
from pam_control.core.sim.simulator import simulate

# rig_sin with its valve alone (tau 40 ms, delay 7.5 ms): the muscle's hysteresis, the joint's
# dry friction, the deadband and the encoder off; its 0.2 N m load stays on. Excited at the
# default muscle's 1 V (rig.yaml's 2 V moves the joint to 0.59 rad, where the theta^2 gain the
# fit leaves out puts tau 6 % off)
VALVE_ONLY = ['plant.physical.hysteresis=0', 'plant.friction.coulomb=0',
              'plant.friction.static=0', 'plant.valve.deadband=0', 'plant.sensor.counts_per_rev=0',
              'excitation.amplitude=1.0']
T = 1e-3


def excite(*overrides, duration=20.0):
    sc = load_scenario('rig_sin', [f'sim.duration={duration}', f'excitation.duration={duration}',
                                   *overrides])
    r = simulate(sc, Excitation(sc.excitation))
    # what a driver reports: x1 counted by the encoder, x2 from the counts
    return r['t'], r['x1_measured'], r['x2_measured'], r['u_applied'], r['v_cmd']


@pytest.mark.parametrize('tau, delay', [(0.01, 2.3e-3), (0.04, 7.5e-3), (0.0, 3.6e-3),
                                        (0.02, 0.0)])
def test_valve_input_is_the_exact_period_mean_of_the_delayed_lag(tau, delay):
    # a step of u from 0 to 1 at period 10: w = 1 - exp(-(t - t0) / tau) from t0 = 10 T + delay;
    # valve_input gives its mean over each period, to rounding
    u = np.zeros(60)
    u[10:] = 1.0
    w = valve_input(u, T, tau, delay)
    t0 = 10 * T + delay

    def integral(t):                      # of w from 0 to t
        s = max(t - t0, 0.0)
        return s - (tau * (1.0 - math.exp(-s / tau)) if tau else 0.0)
    want = np.array([(integral((k + 1) * T) - integral(k * T)) / T for k in range(60)])
    assert np.max(np.abs(w - want)) < 1e-12


def test_the_valve_lag_and_a_fractional_delay_are_found_and_bound_the_gains():
    t, x1, x2, u, v = excite(*VALVE_ONLY)
    p = fit(t, x1, x2, u, v, FitOptions(valve=True, highpass=1.0))
    assert abs(p.tau / 0.04 - 1.0) < 0.05, p.tau                 # the target: 25 %
    assert abs(p.valve_delay - 0.0075) < T, p.valve_delay        # ...: one period
    assert abs(p.b0 / 84.8655 - 1.0) < 0.03 and abs(p.d1 / -311.0 - 1.0) < 0.03
    assert p.se['tau'] > 0.0 and p.se['valve_delay'] > 0.0 and p.c == 0.0
    # the residual does not follow the direction of motion: nothing but the valve is missing
    assert p.structure['split_to_drive'] < 0.01, p.structure
    # the valve's phase at omega = c bounds c: atan(c tau) + c delay = pi / 4 at 18.8, which
    # cuts the joint's own rule (1.2 omega_n = 21.2) by less than a quarter: no lead
    params = controller_parameters(p, 1000.0)
    c = params['controller.gains.c1']
    assert math.atan(c * p.tau) + c * p.valve_delay == pytest.approx(math.pi / 4, rel=1e-3)
    assert c < 1.2 * p.omega_n and 'controller.compensation.valve_tau' not in params
    # a rule that asks for twice as much: the lead, and its bound 0.5 / (tau / 4 + delay)
    fast = controller_parameters(p, 1000.0, GainRule(bandwidth_ratio=2.4))
    assert fast['controller.compensation.valve_tau'] == pytest.approx(p.tau, abs=1e-6)
    assert fast['controller.gains.c1'] == pytest.approx(
        min(2.4 * p.omega_n, 0.5 / (p.tau / 4 + p.valve_delay)), rel=1e-3)
    assert 'controller.compensation.valve_tau' not in controller_parameters(
        p, 1000.0, GainRule(bandwidth_ratio=2.4, valve_lead=1.0))
    # without the band-pass the 0.2 N m load at 0.3 Hz, which (48) lacks, pulls the lag off
    q = fit(t, x1, x2, u, v, FitOptions(valve=True, min_validation_fit=0.0))
    assert abs(q.tau / 0.04 - 1.0) > 0.1, q.tau


def test_an_excitation_that_does_not_reach_the_valve_is_refused():
    # a multisine to 0.5 Hz of a valve whose corner is 3.4 Hz: noise-free data gave a lag 2x
    # off a 4 % standard error; the power test refuses it and says what to raise (with the
    # limits of b0 and d1 open: their standard errors refuse these data too)
    t, x1, x2, u, v = excite(*VALVE_ONLY, 'excitation.f_high=0.5')
    with pytest.raises(IdentificationError, match='does not reach the valve.*f_high'):
        fit(t, x1, x2, u, v, FitOptions(valve=True, highpass=1.0, max_rel_se_b0=1.0,
                                        max_rel_se_d1=1.0))
    with pytest.raises(IdentificationError):
        fit(t, x1, x2, u, v, FitOptions(valve=True, highpass=1.0))


def test_the_whole_rig_at_1_v_is_refused_not_fitted():
    # hysteresis 7 %, dry friction 3-4 % of the peak torque, the deadband and the encoder on
    # top of the valve: at the default muscle's 1 V the joint sticks near its reversals and the
    # muscles' hysteresis acts as a stiffness; no gains are written (rig.yaml excites at 2 V)
    t, x1, x2, u, v = excite('excitation.amplitude=1.0')
    with pytest.raises(IdentificationError):
        fit(t, x1, x2, u, v, FitOptions(valve=True, highpass=1.0, friction=True))


def test_a_refusal_names_the_options_that_model_what_its_residual_shows():
    # the whole rig (valve lag, friction, hysteresis) fitted with (48) alone, as a new user
    # would first: refused, and the refusal names the flags to try. Which refusal: R^2 is
    # 0.803 against its 0.80 (a CPU's last bits can take either), so either; the held-out
    # prediction (46 % of 60) then refuses here. The flags follow from the residual's split,
    # 0.055 of the drive against 0.02
    t, x1, x2, u, v = excite()
    with pytest.raises(IdentificationError,
                       match='explains only|predicts the held-out data poorly') as e:
        fit(t, x1, x2, u, v, FitOptions(highpass=1.0))
    assert '--valve --friction --hysteresis' in str(e.value), e.value
    # an option already on is not named again
    from pam_control.core.bringup.identify import refusal_hint
    directional = {'direction_share': 0.3, 'split_to_drive': 0.1}
    assert 'fit what the model lacks: --hysteresis (' in \
        refusal_hint(FitOptions(valve=True, friction=True), directional)
    flat = {'direction_share': 0.0, 'split_to_drive': 0.0}
    assert refusal_hint(FitOptions(), flat).endswith('--valve (a valve lag or delay)')
    assert refusal_hint(FitOptions(valve=True), flat) == ''


@pytest.mark.slow
def test_the_whole_rig_is_brought_up_from_data(tmp_path):
    # the chain, offline: rig_sin's excitation (2 V) -> the fit with the valve, the
    # friction and the hysteresis -> the loop from the identified parameters alone
    t, x1, x2, u, v = excite(duration=40.0)
    p = fit(t, x1, x2, u, v, FitOptions(valve=True, highpass=1.0, friction=True,
                                        hysteresis=True, velocity='from_x1'))
    assert abs(p.tau / 0.04 - 1.0) < 0.25, p.tau                  # measured: 2 %
    assert abs(p.valve_delay - 0.0075) < max(T, 0.25 * 0.0075), p.valve_delay   # 0.4 ms
    # the driver's velocity (a filter of the counts) lags: taken for delay, 2.3 ms too much
    q = fit(t, x1, x2, u, v, FitOptions(valve=True, highpass=1.0, friction=True,
                                        hysteresis=True))
    assert q.valve_delay - p.valve_delay > 1e-3, (q.valve_delay, p.valve_delay)
    assert abs(p.fc / 9.0 - 1.0) < 0.3, p.fc                      # 0.45 N m / J = 9 rad/s^2
    assert p.validation_fit > 80.0 and p.r2 > 0.95                # measured: 90 %, 0.986
    params = controller_parameters(p, 1000.0)
    assert params['controller.compensation.coulomb'] == p.fc
    # the lag does not hold c below 0.75 of the joint's rule here: no lead is written
    assert 'controller.compensation.valve_tau' not in params
    assert len(params['controller.compensation.hysteresis_weights']) == 6
    write_params(tmp_path / 'identified.yaml', params, ['test'])
    overrides = params_file_overrides(tmp_path / 'identified.yaml')
    # the observer pam-identify writes from the same data (the position is an encoder's):
    # the model of the fit, the position's noise from the counts' step, the likeliest
    # acceleration noise and disturbance (measured: 10 rad/s^2 and 1000 rad/s^3, the
    # innovations 0.92 of their variance; without the disturbance state the likeliest was
    # 56.2 rad/s^2 alone, 0.14 per sample less likely)
    model, delay = observer_model(p)
    assert delay == 8 and model[4] == p.tau
    lv = noise_levels(x1, np.concatenate([[u[0]], u[:-1]]), T, model, delay, 20.0)
    assert lv.q == pytest.approx(2.0 * math.pi / 4096, rel=1e-9)
    assert 3.0 <= lv.accel_noise <= 300.0 and 0.5 < lv.consistency < 2.0, lv.table
    assert 100.0 <= lv.disturbance_noise <= 1e4, lv.table
    none = min(r[2] for r in lv.table if r[1] == 0.0)
    assert none - min(r[2] for r in lv.table) > 0.05, lv.table
    write_params(tmp_path / 'observed.yaml', {**params,
                                              **observer_parameters(p, lv, 'kalman')}, ['test'])
    observed = params_file_overrides(tmp_path / 'observed.yaml')
    for scenario, rms_max in (('rig_sin', 0.01), ('rig_step', 0.005)):
        data = load_dict(scenario)
        data.pop('controller')                 # nothing of the plant's own coefficients
        m = simulate(load_scenario(data, overrides)).metrics
        # the targets: 0.02 and 0.01 rad (rig_bringup.py: 0.0051 and 0.0020 with the
        # hysteresis compensation, 0.0211 and 0.0001 without it), no limit cycle, no latch
        assert m['rms_error'] <= rms_max, (scenario, m['rms_error'])
        assert m['saturation_fraction'] < 0.05 and not m['limit_cycle'], (scenario, m)
        assert not m['longest_pinned_s'], m
        # with the observer: the same targets, and the command smoother (measured on rig_sin
        # TV(u) 2991 -> 200 V at RMS 0.0051 -> 0.0041 rad, rig_step 68 -> 5 V at 0.0020 ->
        # 0.0002 rad)
        o = simulate(load_scenario(data, observed)).metrics
        assert o['rms_error'] <= rms_max and not o['limit_cycle'], (scenario, o)
        assert o['saturation_fraction'] < 0.05 and not o['longest_pinned_s'], o
        assert o['total_variation_u'] < 0.35 * m['total_variation_u'], (scenario, o, m)


@pytest.mark.slow
def test_pam_identify_valve_writes_the_valve_and_the_bounded_gains(tmp_path):
    ex, out = tmp_path / 'excite', tmp_path / 'identified.yaml'
    sets = [a for o in VALVE_ONLY for a in ('--set', o)]
    r = subprocess.run([sys.executable, '-m', 'pam_control.cli.sim', 'rig_sin', '--excite',
                        '--no-plots', '--set', 'excitation.duration=20.0', *sets, '--out',
                        str(ex)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([sys.executable, '-m', 'pam_control.cli.identify', str(ex), '--valve',
                        '--out', str(out), '--report', str(tmp_path / 'rep')],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert 'valve: tau = 0.04' in r.stdout and 'residual by direction of motion' in r.stdout
    params = yaml.safe_load(out.read_text())['/**/adaptive_controller']['ros__parameters']
    fit_ = json.loads((tmp_path / 'rep' / 'fit.json').read_text())['fit']
    c = params['controller.gains.c1']
    assert math.atan(c * fit_['tau']) + c * fit_['valve_delay'] == pytest.approx(
        math.pi / 4, rel=1e-3)
    assert 'controller.compensation.valve_tau' not in params
    lead = subprocess.run([sys.executable, '-m', 'pam_control.cli.identify', str(ex), '--valve',
                           '--bandwidth-ratio', '2.4', '--out', str(tmp_path / 'lead.yaml')],
                          capture_output=True, text=True, timeout=300)
    assert lead.returncode == 0 and 'valve lead makes the lag 4x faster' in lead.stdout
    bad = subprocess.run([sys.executable, '-m', 'pam_control.cli.identify', str(ex), '--valve',
                          '--highpass', '30', '--out', str(tmp_path / 'x.yaml')],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and '--highpass must be in' in bad.stderr


def test_stop_operators_follow_then_saturate_and_reverse_from_where_they_are():
    from pam_control.core.bringup.identify import stop_operators
    x = np.concatenate([np.linspace(0.0, 0.3, 31), np.linspace(0.3, 0.1, 21)[1:]])
    s = stop_operators(x, (0.05, 1.0))
    assert np.allclose(s[:6, 0], x[:6])                  # elastic: follows x
    assert np.allclose(s[5:31, 0], 0.05)                 # plastic: held at +r
    assert np.allclose(s[31:, 0], 0.05 - (0.3 - x[31:]).clip(max=0.1))   # back down by dx
    assert np.allclose(s[:, 1], x)                       # a threshold never reached: x itself


def test_the_coulomb_compensation_cancels_dry_friction_and_is_off_by_default():
    base = ['plant.friction.coulomb=0.45', 'plant.friction.static=0.6']
    off = simulate(load_scenario('physical_sin', base)).metrics
    on = simulate(load_scenario('physical_sin', [*base, 'controller.compensation.coulomb=9.0']
                                )).metrics
    plain = simulate(load_scenario('physical_sin', [])).metrics
    assert on['rms_error'] < 0.8 * off['rms_error'], (on['rms_error'], off['rms_error'])
    assert on['rms_error'] < 1.2 * plain['rms_error']
    zero = simulate(load_scenario('physical_sin', ['controller.compensation.coulomb=0.0']))
    assert zero.metrics['rms_error'] == plain['rms_error']          # 0 = the paper's law


@pytest.mark.parametrize('amp, hz, noise, cycle', [(5e-3, 7.0, 0.0, True),
                                                  (5e-3, 3.3, 0.0, True),
                                                  (1e-3, 7.0, 0.0, False),
                                                  (0.0, 7.0, 5e-3, False),
                                                  # the 7th harmonic of a 1 rad/s reference
                                                  (3e-3, 7.0 / (2 * math.pi), 0.0, False)])
def test_a_limit_cycle_is_a_sustained_peak_above_2_hz(amp, hz, noise, cycle):
    from pam_control.core.sim.metrics import oscillation
    t = np.arange(0.0, 20.0, T)
    rng = np.random.default_rng(0)
    e = 0.01 * np.sin(1.0 * t) + amp * np.sin(2 * np.pi * hz * t) + noise * rng.standard_normal(
        t.size)
    o = oscillation(t, e, 10.0)
    assert o['limit_cycle'] is cycle, o
    if cycle:
        assert abs(o['oscillation_hz'] - hz) < 0.2
        assert o['oscillation_rms'] == pytest.approx(amp / math.sqrt(2.0), rel=0.05)


def test_a_valve_faster_than_the_excitation_is_reported_as_its_sum_not_refused():
    # the delay alone (7.5 ms, no lag): its corner, 21 Hz, lies above the excitation (to
    # 5 Hz), so tau and delta are not told apart; their sum is, and the fit goes on
    t, x1, x2, u, v = excite(*VALVE_ONLY, 'plant.valve.tau=0')
    p = fit(t, x1, x2, u, v, FitOptions(valve=True, highpass=1.0))
    assert p.valve_split is False
    assert abs(p.tau + p.valve_delay - 0.0075) < 0.25 * 0.0075, (p.tau, p.valve_delay)
    assert abs(p.b0 / 84.8655 - 1.0) < 0.05
