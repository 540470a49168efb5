"""Bring-up from data, offline: the excitation, the identification and its refusals, the
controller configured from the identified file only, the adaptation's time constants and the
end-stop latch."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
import yaml

from pam_control.core.control.controller import Adaptation, AdaptiveBacksteppingController
from pam_control.core.errors import ConfigError
from pam_control.core.bringup.excitation import FORMS, Excitation, ExcitationConfig
from pam_control.core.bringup.identify import (FitOptions, IdentificationError,
                                               controller_parameters, fit)
from pam_control.core.plant.model import derived_coefficients
from pam_control.core.params import build
from pam_control.core.config.scenario import load_dict, load_scenario, params_file_overrides
from pam_control.core.sim.simulator import simulate

MUSCLES = {'physical': ('physical_sin', 'physical_step'), 'dmsp10': ('dmsp10_sin', 'dmsp10_step')}


def run_excitation(scenario, *overrides, duration=20.0):
    sc = load_scenario(scenario, [f'sim.duration={duration}', f'excitation.duration={duration}',
                                  *overrides])
    ex = Excitation(sc.excitation)
    return sc, ex, simulate(sc, ex)


# -- the excitation ---------------------------------------------------------------------------

@pytest.mark.parametrize('form', FORMS)
def test_each_form_stays_within_its_amplitude_and_v_limit_and_starts_and_ends_at_safe(form):
    cfg = ExcitationConfig(form=form, amplitude=2.0, safe_voltage=0.5, v_limit=2.0,
                           duration=10.0, ramp_time=1.0, position_limit=math.inf,
                           velocity_limit=math.inf)
    ex = Excitation(cfg)
    v = np.array([ex.step(0.0, 0.0, 0.0, 0.0, 0.0, None, 1e-3).v_cmd for _ in range(12001)])
    assert np.all(np.abs(v) <= 2.0 + 1e-12)
    assert np.all(np.abs(v - 0.5) <= 2.0 + 1e-9)           # amplitude around safe_voltage
    assert v[0] == 0.5 and np.all(v[10001:] == 0.5)         # starts and ends at safe
    assert np.all(np.abs(v[:50] - 0.5) < 0.02)               # ramped: no jump at the start
    assert np.all(np.abs(v[9950:10001] - 0.5) < 0.02)        # ...nor at the end
    assert np.std(v[2000:8000]) > 0.3                       # and it does excite
    assert ex.done and ex.stopped is None
    again = Excitation(cfg)
    w = [again.step(0.0, 0.0, 0.0, 0.0, 0.0, None, 1e-3).v_cmd for _ in range(3000)]
    assert np.array_equal(w, v[:3000])                       # same seed, same signal


def test_a_position_or_velocity_limit_commands_the_safe_voltage_and_ends_with_the_reason():
    cfg = ExcitationConfig(amplitude=1.0, duration=10.0, position_limit=0.3, velocity_limit=5.0,
                           safe_voltage=-0.25)
    ex = Excitation(cfg)
    for _ in range(2000):
        ex.step(0.1, 0.0, 0.0, 0.0, 0.0, None, 1e-3)
    assert not ex.done
    s = ex.step(0.31, 0.0, 0.0, 0.0, 0.0, None, 1e-3)
    assert ex.done and 'position_limit' in ex.stopped and s.v_cmd == -0.25
    s = ex.step(0.0, 0.0, 0.0, 0.0, 0.0, None, 1e-3)      # ended: stays at safe
    assert s.v_cmd == -0.25
    ex = Excitation(cfg)
    ex.step(0.0, 5.5, 0.0, 0.0, 0.0, None, 1e-3)
    assert 'velocity_limit' in ex.stopped


def test_the_pd_hold_pulls_toward_its_set_point():
    cfg = ExcitationConfig(amplitude=0.01, duration=10.0, hold_kp=2.0, hold_kd=0.1,
                           hold_setpoint=0.2)
    ex = Excitation(cfg)
    for _ in range(3000):
        s = ex.step(0.0, 0.0, 0.0, 0.0, 0.0, None, 1e-3)
    assert s.v_cmd == pytest.approx(0.4, abs=0.02)


@pytest.mark.parametrize('bad, key', [({'f_low': 5.0, 'f_high': 1.0}, 'f_high'),
                                      ({'duration': 2.0, 'ramp_time': 1.0}, 'ramp_time'),
                                      ({'safe_voltage': 3.0, 'v_limit': 2.0}, 'safe_voltage'),
                                      ({'form': 'square'}, 'form')])
def test_a_bad_excitation_is_refused_naming_the_key(bad, key):
    with pytest.raises(ConfigError, match=key):
        build(ExcitationConfig, bad, 'excitation')


# -- identification ---------------------------------------------------------------------------

@pytest.mark.parametrize('muscle', MUSCLES)
def test_bring_up_from_data_offline_reaches_the_targets_on_both_muscles(muscle, tmp_path):
    # excite -> identify -> a params file -> the closed loop configured from that file only:
    # the scenario's controller section (which knows the plant) is dropped first
    sin, step = MUSCLES[muscle]
    sc, ex, r = run_excitation(sin)
    assert ex.done and ex.stopped is None
    d = r.data
    p = fit(d['t'], d['x1'], d['x2'], d['u_applied'], d['v_cmd'])
    true = derived_coefficients(sc.plant.physical)
    assert abs(p.b0 / true.b0 - 1.0) < 0.15, (p.b0, true.b0)
    assert abs(p.d1 / true.d1 - 1.0) < 0.15
    assert p.r2 > 0.9 and p.validation_fit > 70.0
    params = controller_parameters(p, 1000.0)
    path = tmp_path / 'identified.yaml'
    path.write_text(yaml.safe_dump({'/**/adaptive_controller': {'ros__parameters': params}}))
    overrides = params_file_overrides(path)
    for name in (sin, step):
        data = load_dict(name)
        data.pop('controller')                      # nothing of the plant's own coefficients
        closed = load_scenario(data, overrides)
        assert closed.controller.b0_source == 'value' and closed.controller.b0 == p.b0
        m = simulate(closed).metrics
        assert m['bounded']
        if name == sin:
            assert m['rms_error'] <= 0.02, m['rms_error']
        else:
            assert m['longest_pinned_s'] < 0.5 and m['saturation_fraction'] < 0.2, m


def test_the_theta2_gain_and_an_input_delay_are_found():
    sc, ex, r = run_excitation('physical_sin', 'excitation.amplitude=1.5')
    d = r.data
    p = fit(d['t'], d['x1'], d['x2'], d['u_applied'], d['v_cmd'],
            FitOptions(theta2=True, max_delay=3))
    true = derived_coefficients(sc.plant.physical)
    assert p.delay == 0 and p.b2 is not None and p.b2 > 0.0
    assert abs(p.b2 / true.b2 - 1.0) < 0.5, (p.b2, true.b2)
    # the same data as if the valve acted two periods after the recorded command (the
    # recorded u leads the motion by 2 periods): the fit must find the delay, and the same b0
    u = np.concatenate([d['u_applied'][2:], np.zeros(2)])
    q = fit(d['t'], d['x1'], d['x2'], u, None, FitOptions(max_delay=4))
    assert q.delay == 2 and abs(q.b0 / true.b0 - 1.0) < 0.05, (q.delay, q.b0)


def _excited():
    _, _, r = run_excitation('dmsp10_sin', duration=12.0)
    d = r.data
    return d['t'], d['x1'], d['x2'], d['u_applied'], d['v_cmd']


def test_refusals_name_what_is_missing():
    t, x1, x2, u, v = _excited()
    with pytest.raises(IdentificationError, match='too short'):
        fit(t[:300], x1[:300], x2[:300], u[:300], v[:300])
    with pytest.raises(IdentificationError, match='barely moves'):
        fit(t, x1, x2, np.full_like(u, 0.7), None)
    with pytest.raises(IdentificationError, match='saturated'):
        fit(t, x1, x2, np.clip(u, -0.05, 0.05), v)
    with pytest.raises(IdentificationError, match='b0 comes out'):
        fit(t, x1, x2, -u, None)
    # a joint that does not follow the input (the state of another run): no confident fit
    rng = np.random.default_rng(1)
    with pytest.raises(IdentificationError, match='cannot identify'):
        fit(t, x1, x2, rng.permutation(u), None)
    # a velocity drowned in noise: the acceleration is not explained
    with pytest.raises(IdentificationError, match='explains only|too little excitation'):
        fit(t, x1, x2 + 3.0 * rng.standard_normal(len(t)), u, v)
    with pytest.raises(IdentificationError, match='not strictly increasing'):
        fit(t[::-1], x1, x2, u, v)
    with pytest.raises(IdentificationError, match='non-finite'):
        fit(t, np.where(t > 5, np.nan, x1), x2, u, v)


def test_noise_on_the_measurement_keeps_b0_within_15_percent():
    t, x1, x2, u, v = _excited()
    rng = np.random.default_rng(3)
    p = fit(t, x1 + 2e-4 * rng.standard_normal(len(t)), x2 + 5e-3 * rng.standard_normal(len(t)),
            u, v)
    assert abs(p.b0 / 156.0 - 1.0) < 0.15


# -- adaptation on a physical scale -----------------------------------------------------------

def test_time_constants_set_the_rates_and_leakage_of_28():
    a = Adaptation(tau_d1=2.0, tau_d2=4.0, tau_leak=30.0, x1_scale=0.1, x2_scale=2.0)
    e = a.effective(20.0)
    assert e.eta_d1 == pytest.approx(20.0 / (2.0 * 0.01))
    assert e.eta_d2 == pytest.approx(20.0 / (4.0 * 4.0))
    assert e.eta_d1 * e.l_d1 == pytest.approx(1.0 / 30.0)
    assert e.eta_d2 * e.l_d2 == pytest.approx(1.0 / 30.0)
    assert Adaptation().effective(20.0) is not None and Adaptation().effective(20.0).eta_d1 == 1.0


def _halving(res, name, target):
    err = np.abs(res[name] - target)
    below = np.nonzero(err < 0.5 * err[0])[0]
    return res['t'][below[0]] if len(below) else math.inf


@pytest.mark.parametrize('centres', [False, True], ids=['start', 'start_and_centres'])
def test_a_stiffness_wrong_by_2x_is_corrected_within_a_second_on_the_second_muscle(centres):
    # dmsp10_sin, the controller from a fit, but d1_hat, d2_hat started at twice the fit (and,
    # second case, centred there: the leakage pulls toward the wrong values). With the time
    # constants d1_hat halves its error in < 1 s (measured 0.47 s) and the sine is tracked
    # within 0.02 rad; with a right centre d2_hat halves its error in < 5 s (3.56 s); the
    # paper's rates (eta = 1) take > 3 s for d1_hat (5.70 s), never with the wrong centres.
    sc, _, r = run_excitation('dmsp10_sin')
    d = r.data
    p = fit(d['t'], d['x1'], d['x2'], d['u_applied'], d['v_cmd'])
    params = controller_parameters(p, 1000.0)
    wrong = {'controller.initial.d1_hat': 2 * p.d1, 'controller.initial.d2_hat': 2 * p.d2}
    if centres:
        wrong.update({'controller.adaptation.d10': 2 * p.d1,
                      'controller.adaptation.d20': 2 * p.d2})
    true = derived_coefficients(sc.plant.physical)
    out = {}
    for label, extra in (('tau', {}), ('paper', {'controller.adaptation.tau_d1': 0.0,
                                                 'controller.adaptation.tau_d2': 0.0,
                                                 'controller.adaptation.tau_leak': 0.0})):
        ov = [f'{k}={v}' for k, v in {**params, **wrong, **extra}.items()]
        res = simulate(load_scenario('dmsp10_sin', ov + ['sim.duration=20']))
        out[label] = (_halving(res, 'd1_hat', true.d1), _halving(res, 'd2_hat', true.d2),
                      res.metrics['rms_error'])
    assert out['tau'][0] < 1.0 and out['tau'][2] < 0.02, out
    assert out['paper'][0] > 3.0, out
    if centres:
        assert out['paper'][0] == math.inf and out['paper'][2] > 0.02, out
    else:
        assert out['tau'][1] < 5.0, out


def test_the_controller_runs_the_effective_rates():
    sc = load_scenario('dmsp10_sin', ['controller.adaptation.tau_d1=2.0',
                                      'controller.adaptation.x1_scale=0.1'])
    ctrl = AdaptiveBacksteppingController(sc.controller, 156.0)
    assert ctrl.gains.eta_d1 == pytest.approx(sc.controller.gains.c2 / (2.0 * 0.01))


# -- the end-stop latch -----------------------------------------------------------------------

def test_a_reference_beyond_the_end_stop_pins_the_joint_offline():
    # with the joint limits set beyond the end stop, as a rig with wrong limits has them
    wide = ['reference.final=1.4', 'limits.position=[-2.0, 2.0]']
    m = simulate(load_scenario('physical_step', wide)).metrics
    assert m['longest_pinned_s'] > 15.0
    assert simulate(load_scenario('physical_step')).metrics['longest_pinned_s'] == 0.0
    # with the default limits (0.9 of the stops) the reference is clamped: nothing pins
    assert simulate(load_scenario('physical_step', wide[:1])).metrics['longest_pinned_s'] == 0.0


# -- the command lines ------------------------------------------------------------------------

def _cli(*args):
    return subprocess.run([sys.executable, '-m', *args], capture_output=True, text=True,
                          timeout=300)


def test_pam_sim_excite_then_pam_identify_then_the_loop_from_the_file(tmp_path):
    ex, ident = tmp_path / 'excite', tmp_path / 'identified.yaml'
    r = _cli('pam_control.cli.sim', 'dmsp10_sin', '--excite', '--no-plots', '--set',
             'excitation.duration=15.0', '--out', str(ex))
    assert r.returncode == 0 and 'excitation multisine complete' in r.stdout, r.stderr
    r = _cli('pam_control.cli.identify', str(ex), '--out', str(ident), '--report',
             str(tmp_path / 'report'))
    assert r.returncode == 0, r.stderr
    text = ident.read_text()
    assert text.startswith('# adaptive_controller parameters identified')
    params = yaml.safe_load(text)['/**/adaptive_controller']['ros__parameters']
    assert set(params) >= {'controller.b0', 'controller.gains.c1', 'controller.adaptation.d10',
                           'controller.initial.d1_hat'}
    # the excitation never saturated the valve: only a lower bound of u_M, so none is written
    assert 'controller.saturation.u_M' not in params
    assert 'u_M: not written: the valve never saturated' in r.stdout, r.stdout
    assert (tmp_path / 'report' / 'validation.png').stat().st_size > 10_000
    import json
    rep = json.loads((tmp_path / 'report' / 'fit.json').read_text())
    assert abs(rep['errors_percent']['b0']) < 15.0
    r = _cli('pam_control.cli.sim', 'dmsp10_sin', '--params-file', str(ident), '--no-plots',
             '--out', str(tmp_path / 'closed'))
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / 'closed' / 'metrics.json').read_text())
    assert m['parameters']['controller']['b0'] == pytest.approx(params['controller.b0'])
    assert m['rms_error'] <= 0.02


def test_pam_identify_refuses_bad_input_with_a_clear_message(tmp_path):
    r = _cli('pam_control.cli.identify', str(tmp_path / 'nothing'), '--out',
             str(tmp_path / 'x.yaml'))
    assert r.returncode == 2 and 'no such bag' in r.stderr
    # a run too short to identify anything
    short = tmp_path / 'short'
    r = _cli('pam_control.cli.sim', 'physical_sin', '--excite', '--no-plots', '--set',
             'excitation.duration=3.0', '--out', str(short))
    assert r.returncode == 0, r.stderr
    r = _cli('pam_control.cli.identify', str(short), '--out', str(tmp_path / 'x.yaml'))
    assert r.returncode == 3 and 'too short' in r.stderr, r.stderr
    assert not (tmp_path / 'x.yaml').exists()
    # a closed-loop run of the paper's tracking: x1 follows y_r, u barely excites (no refusal
    # is wrong here if the fit is good; a confident wrong fit is): either exit 0 with b0 within
    # 15 %, or a refusal
    closed = tmp_path / 'closed'
    _cli('pam_control.cli.sim', 'physical_step', '--no-plots', '--out', str(closed))
    r = _cli('pam_control.cli.identify', str(closed), '--out', str(tmp_path / 'y.yaml'),
             '--report', str(tmp_path / 'rep'))
    if r.returncode == 0:
        import json
        rep = json.loads((tmp_path / 'rep' / 'fit.json').read_text())
        assert abs(rep['errors_percent']['b0']) < 15.0, rep
    else:
        assert r.returncode == 3 and 'cannot identify' in r.stderr, r.stderr


def test_pam_identify_names_the_missing_topic_of_a_bag(tmp_path):
    from test_bag_io import _write_bag
    _write_bag(tmp_path / 'bag')          # joint_states and valve_command, no valve_applied
    r = _cli('pam_control.cli.identify', str(tmp_path / 'bag'), '--out', str(tmp_path / 'x.yaml'))
    assert r.returncode == 2, r.stderr
    assert 'no valve_applied messages' in r.stderr and 'joint_states' in r.stderr, r.stderr
    assert 'Traceback' not in r.stderr and not (tmp_path / 'x.yaml').exists()


def test_a_loop_delay_is_not_saturation_and_no_unseen_bound_is_written():
    # seen: pam-identify on a 0.3 V excitation bag of a wall-mode loop said "the valve saturated
    # 2.2 % of the time" (each applied value belongs to an earlier command) and wrote u_M 0.3
    t, x1, x2, u, v = _excited()
    late = np.concatenate([v[1:], v[-1:]])     # the command of the next period beside each u
    p = fit(t, x1, x2, u, late)
    assert p.saturated_fraction == 0.0
    assert 'controller.saturation.u_M' not in controller_parameters(p, 1000.0)
    # a valve that clips: seen, and its level written
    lim = 0.8 * float(np.max(np.abs(u)))
    q = fit(t, x1, x2, np.clip(u, -lim, lim), v, FitOptions(max_saturated=0.9))
    assert q.saturated_fraction > 0.0
    assert controller_parameters(q, 1000.0)['controller.saturation.u_M'] == pytest.approx(lim)


def test_only_the_experiment_is_fitted_and_a_poor_held_out_fit_is_refused():
    # seen: a hardware recording with idle time before and after the experiment gave b0 -18 %
    # and a held-out fit of 35.5 %, not refused
    t, x1, x2, u, v = _excited()
    ref = fit(t, x1, x2, u, v)
    T = float(np.median(np.diff(t)))
    n = int(round(10.0 / T))
    pre = t[0] - T * np.arange(n, 0, -1)
    post = t[-1] + T * np.arange(1, n + 1)
    padded = fit(np.concatenate([pre, t, post]),
                 np.concatenate([np.full(n, x1[0]), x1, np.full(n, x1[-1])]),
                 np.concatenate([np.zeros(n), x2, np.zeros(n)]),
                 np.concatenate([np.full(n, u[0]), u, np.full(n, u[-1])]),
                 np.concatenate([np.full(n, v[0]), v, np.full(n, v[-1])]))
    assert padded.idle_trimmed == pytest.approx(20.0, abs=0.1)
    assert padded.b0 == pytest.approx(ref.b0, rel=0.01)
    assert abs(padded.validation_fit - ref.validation_fit) < 1.0
    # the last part from another joint (half the input gain): the fit of the first part does
    # not predict it
    k = int(0.75 * len(t))
    x1b = x1.copy()
    x1b[k:] = x1[k] + 0.5 * (x1[k:] - x1[k]) + 0.2 * np.sin(7.0 * (t[k:] - t[k]))
    with pytest.raises(IdentificationError, match='held-out'):
        fit(t, x1b, x2, u, v, FitOptions(min_r2=0.0, max_rel_se_b0=1.0, max_rel_se_d1=1.0))
