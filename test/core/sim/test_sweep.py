"""The sweeps' loop (core.sim.sweep) against the full simulator, pure and compiled, on every
shipped scenario; what it leaves to the full simulator, and the fallback without numba."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from pam_control.core.config.scenario import load_scenario, scenario_names
from pam_control.core.errors import ConfigError
from pam_control.core.sim import sweep
from pam_control.core.sim.simulator import COLUMNS, _run_sampled, simulate

SHIPPED = scenario_names()
#: what a real loop adds, all at once: noise, delay, a plant that changes mid-run
REAL = ['sim.noise_x1=0.002', 'sim.noise_x2=0.01', 'sim.noise_seed=7',
        'sim.measurement_delay=0.003', 'sim.change_at=4.0', 'sim.change=plant.linear.b0=1.5']


def _full(sc):
    rows, why, t = _run_sampled(sc)
    return np.array(rows, dtype=float).reshape(-1, len(COLUMNS)).T, why, t


def _covered(name, overrides=()):
    sc = load_scenario(name, list(overrides))
    return sc, sweep.unsupported(sc)


def _equal_to_the_bit(name, overrides):
    """The lean loop in Python against the full simulator: the same samples, reasons, times."""
    sc, why = _covered(name, overrides)
    assert why is None, why
    full, why_full, t_full = _full(sc)
    rows, why_lean, t_lean = sweep.simulate_series(sc)
    assert (why_lean, t_lean) == (why_full, t_full)
    assert rows.shape == full.shape and np.array_equal(rows, full)


@pytest.mark.parametrize('name', SHIPPED)
def test_the_loop_in_python_is_the_full_simulator_to_the_bit(name):
    _equal_to_the_bit(name, ['sim.duration=8.0'])


#: each of the rig's effects alone, with what a real loop adds, and the controller's
#: compensation
RIG = {
    'lag': ('physical_sin', ['plant.valve.tau=0.04']),
    'delay': ('physical_sin', ['plant.valve.delay=0.0075']),
    'deadband': ('physical_sin', ['plant.valve.deadband=0.05']),
    'friction': ('physical_sin', ['plant.friction.coulomb=0.45', 'plant.friction.static=0.6']),
    'hysteresis': ('physical_sin', ['plant.physical.hysteresis=0.07']),
    'encoder': ('physical_sin', ['plant.sensor.counts_per_rev=4096']),
    'linear': ('case1_sin', ['plant.friction.coulomb=0.3', 'plant.valve.tau=0.03',
                             'plant.valve.delay=0.0025', 'plant.sensor.counts_per_rev=2048']),
    'substeps-delay-noise': ('rig_sin', ['sim.substeps=3', 'sim.measurement_delay=0.002',
                                         'sim.noise_x1=0.001', 'sim.noise_seed=3']),
    'change': ('rig_step', ['sim.change_at=3.0', 'sim.change=plant.physical.hysteresis=0.12']),
    # the controller's compensation of them (what pam-identify writes)
    'lead': ('rig_sin', ['controller.compensation.valve_tau=0.04']),
    'stops': ('rig_step', ['controller.compensation.hysteresis_thresholds=[0.01, 0.03, 0.08]',
                           'controller.compensation.hysteresis_weights=[0.5, -0.2, 0.3]',
                           'controller.compensation.valve_tau=0.03',
                           'controller.compensation.valve_lead=3.0', 'controller.v_limit=3.0']),
    # the controller's observer (controller.observer): the Kalman filter with the valve's lag
    # and delay, on the rig with noise; alpha-beta on the linear plant
    'observer-kalman': ('rig_sin', ['controller.observer.kind=kalman',
                                    'controller.observer.d1=-265.0',
                                    'controller.observer.d2=-6.4', 'controller.observer.c=0.1',
                                    'controller.observer.valve_tau=0.039',
                                    'controller.observer.valve_delay=0.008',
                                    'controller.observer.accel_noise=60.0',
                                    'sim.noise_x1=0.0005', 'sim.noise_seed=5']),
    'observer-disturbance': ('rig_sin', ['controller.observer.kind=kalman',
                                         'controller.observer.d1=-265.0',
                                         'controller.observer.d2=-6.4',
                                         'controller.observer.valve_tau=0.039',
                                         'controller.observer.valve_delay=0.008',
                                         'controller.observer.accel_noise=20.0',
                                         'controller.observer.disturbance_noise=1000.0']),
    'observer-alpha-beta': ('case1_sin', ['controller.observer.kind=alpha_beta',
                                          'plant.sensor.counts_per_rev=2048']),
}


@pytest.mark.parametrize('effect', RIG)
def test_the_loop_in_python_is_the_full_simulator_on_each_rig_effect(effect):
    base, overrides = RIG[effect]
    _equal_to_the_bit(base, ['sim.duration=6.0', *overrides])


#: the PID baseline in each anti-windup form, on the plants, the rig and where it diverges
PIDS = {
    'back-calculation': ('case1_sin', dict(kp=20.0, ki=5.0, kd=2.0)),
    'conditional': ('case1_exp', dict(kp=40.0, ki=30.0, kd=1.0, anti_windup='conditional')),
    'none-limited': ('physical_sin', dict(kp=30.0, ki=10.0, kd=1.5, anti_windup='none',
                                          v_limit=3.0)),
    'rig-feedforward': ('rig_sin', dict(kp=30.0, ki=10.0, kd=1.5, kff=0.1,
                                        tracking_time=0.2)),
    'overflows': ('case1_sin', dict(kp=1e308, kd=1e308)),
    'rig-observer': ('rig_sin', dict(kp=30.0, ki=10.0, kd=1.5)),
}


def _pid(effect):
    from pam_control.core.control.baselines import PIDConfig, PIDController
    name, gains = PIDS[effect]
    obs = ['controller.observer.kind=alpha_beta'] if 'observer' in effect else []
    return load_scenario(name, ['sim.duration=6.0', *obs]), PIDController(PIDConfig(**gains))


@pytest.mark.parametrize('effect', PIDS)
def test_the_loop_in_python_is_the_full_simulator_with_the_pid(effect):
    sc, pid = _pid(effect)
    assert sweep.unsupported(sc, pid) is None
    with np.errstate(all='ignore'):
        rows, why_lean, t_lean = sweep.simulate_series(sc, controller=pid)
        rows_full, why_full, t_full = _run_sampled(sc, pid)
    full = np.array(rows_full, dtype=float).reshape(-1, len(COLUMNS)).T
    assert (why_lean, t_lean) == (why_full, t_full)
    assert rows.shape == full.shape and np.array_equal(rows, full)
    if effect == 'overflows':        # at the first step: it never stepped
        assert why_full.startswith('numerical error: PID output overflowed'), why_full
        assert sweep.unsupported(sc, pid) is None
    else:                            # a PID that has stepped keeps its state: the full
        assert 'has stepped' in sweep.unsupported(sc, pid)      # simulator runs it


def test_the_compiled_pid_equals_the_pure_one():
    _compiled()
    for effect in PIDS:
        sc, pid = _pid(effect)
        with np.errstate(all='ignore'):
            a = simulate(sc, pid, engine='pure')
            sc, pid = _pid(effect)
            b = simulate(sc, pid, engine='compiled')
        assert b.metrics['engine']['path'] == 'compiled'
        assert (b.metrics['reason'], b.metrics['t_unbounded']) == \
            (a.metrics['reason'], a.metrics['t_unbounded'])
        for col in COLUMNS:
            np.testing.assert_allclose(b[col], a[col], rtol=1e-12, atol=1e-12,
                                       err_msg=f'{effect}: {col}')


@pytest.mark.parametrize('base,overrides', [
    ('case1_sin', REAL),
    ('case1_exp', ['sim.duration=13.0', 'sim.state_bound=1e308', 'sim.signal_bound=1e308']),
    ('case1_sin', ['limits.position=[-0.8, 0.8]', 'limits.velocity=0.9'])],
    ids=['noise-delay-change', 'diverges-to-overflow', 'limits'])
def test_the_loop_in_python_follows_the_full_simulator_where_it_stops_and_clamps(base,
                                                                                 overrides):
    sc, why = _covered(base, ['sim.duration=8.0', *overrides])
    assert why is None
    with np.errstate(all='ignore'):          # the overflow, of the eta table's numpy floats
        full, why_full, t_full = _full(sc)
        rows, why_lean, t_lean = sweep.simulate_series(sc)
    assert (why_lean, t_lean) == (why_full, t_full)
    assert rows.shape == full.shape and np.array_equal(rows, full)
    if 'diverges' in ''.join(overrides) or base == 'case1_exp':
        assert why_full.startswith('numerical error: controller state overflowed'), why_full


def test_what_the_loop_leaves_to_the_full_simulator_is_said():
    cases = {'rig_sin --sim.change_at=2.0 --sim.change=plant.valve.tau=0.05': "rig's valve",
             'rig_sin --controller.observer.kind=kalman --controller.observer.period=0.002':
             'another period',
             'case1_sin --controller.saturation.remedy=filter': 'remedy',
             'case1_sin --sim.applied_input=command': 'applied_input',
             'case1_sin --plant.disturbance=[{kind: noise, amplitude: 0.1}]': 'noise',
             'case1_sin --sim.mode=continuous': 'continuous'}
    for spec, words in cases.items():
        name, *over = spec.split(' --')
        sc = load_scenario(name, over)
        why = sweep.unsupported(sc)
        assert why is not None and words in why, (spec, why)
        assert simulate(sc).metrics['engine'] == {'path': 'pure', 'why': why}
        if sc.sim.mode == 'sampled':
            with pytest.raises(ConfigError, match='the compiled path cannot run this'):
                simulate(sc, engine='compiled')


def _compiled():
    pytest.importorskip('numba', reason='the compiled path needs pam_control[fast] (numba)')


@pytest.mark.parametrize('name', SHIPPED)
def test_compiled_equals_pure_on_every_shipped_scenario(name):
    _compiled()
    sc = load_scenario(name)
    if sweep.unsupported(sc) is not None:
        assert simulate(sc, engine='auto').metrics['engine']['path'] == 'pure'
        return
    a, b = simulate(sc, engine='pure'), simulate(sc, engine='compiled')
    assert b.metrics['engine']['path'] == 'compiled' and 'numba' in b.metrics['engine']['why']
    for col in COLUMNS:
        np.testing.assert_allclose(b[col], a[col], rtol=1e-12, atol=1e-12, err_msg=col)
    ma, mb = dict(a.metrics), dict(b.metrics)
    ma.pop('engine'), mb.pop('engine')
    assert _close(ma, mb)


def _close(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, float) and isinstance(b, float):
        return a == pytest.approx(b, rel=1e-12, abs=1e-12) or (a != a and b != b)
    return a == b


def test_compiled_equals_pure_with_noise_delay_change_and_a_divergence():
    _compiled()
    for base, over in (('case1_sin', REAL), ('case1_exp', []), *RIG.values()):
        sc = load_scenario(base, ['sim.duration=10.0', *over])
        a, b = simulate(sc, engine='pure'), simulate(sc, engine='compiled')
        assert (b.metrics['reason'], b.metrics['t_unbounded']) == \
            (a.metrics['reason'], a.metrics['t_unbounded'])
        for col in COLUMNS:
            np.testing.assert_allclose(b[col], a[col], rtol=1e-12, atol=1e-12, err_msg=col)
        # case1_exp leaves its bound (x1 > 50)
        assert a.metrics['bounded'] is (base != 'case1_exp'), (base, over)


BLOCK_NUMBA = """
import sys
class _Block:
    def find_spec(self, name, path=None, target=None):
        if name == 'numba' or name.startswith('numba.'):
            raise ImportError('numba blocked by the test')
sys.meta_path.insert(0, _Block())
"""


def test_without_numba_everything_runs_the_pure_path_and_says_why(tmp_path):
    code = BLOCK_NUMBA + """
from pam_control.cli.sim import main
sys.exit(main(sys.argv[1:]))
"""
    env = dict(os.environ)
    env.pop('PAM_CONTROL_ENGINE', None)
    r = subprocess.run([sys.executable, '-c', code, 'case1_sin', '--no-plots', '--format', 'npz',
                        '--out', str(tmp_path / 'a'), '--set', 'sim.duration=120.0'],
                       capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stderr
    assert 'engine pure: the pure path: numba is not importable' in r.stdout, r.stdout
    m = json.loads((tmp_path / 'a' / 'metrics.json').read_text())
    assert m['engine']['path'] == 'pure' and 'numba blocked by the test' in m['engine']['why']
    r = subprocess.run([sys.executable, '-c', code, 'case1_sin', '--no-plots', '--out',
                        str(tmp_path / 'b'), '--engine', 'compiled'],
                       capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 2 and 'numba is not importable' in r.stderr, r.stderr
