"""The nodes over real DDS: real processes, real topics, no mocks.

Margins are for a loaded 2-core machine: counts within wide bands, timeouts of tens of seconds.
Every process is stopped in ``finally``. DDS traffic is isolated per test run (test/dds.py).
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pam_control.bag_io import loop_series, read_bag
from pam_control.core.config.scenario import load_scenario
from pam_control.core.sim.simulator import simulate

import dds

pytestmark = pytest.mark.dds


def pam_run(tmp, *args, timeout=300):
    return subprocess.run([sys.executable, '-m', 'pam_control.cli.run', *args,
                           '--out', str(tmp / 'run')], env=dds.env(), capture_output=True,
                          text=True, timeout=timeout)


def series(collected, topic, name):
    recs = collected[topic]
    names = recs[0][2]
    i = names.index(name)
    return np.array([r[1] for r in recs]), np.array([r[3][i] for r in recs])


@pytest.mark.parametrize('scenario, composed', [
    ('case1_sin', []), ('case1_sin', ['--composed']), ('physical_sin', ['--composed']),
    ('physical_sin', ['--composed', '--dds-delivery']), ('rig_sin', ['--composed'])],
    ids=['separate', 'composed', 'physical_composed', 'physical_composed_dds', 'rig_composed'])
def test_lockstep_loop_tracks_and_matches_the_offline_simulator(tmp_path, scenario, composed):
    # case1_sin (and physical_sin, composed: intra-process, and through DDS between its nodes)
    # for 12 s in lockstep. The plant's t and the reference's sample times are the offline
    # simulator's very floats: the psi_sgn term of (26) (slope 1/delta0^4) turns a last-bit
    # difference into 1e-6 rad within seconds. The loop itself must complete every step (the
    # plant's own count: 12001 samples, 12001 commands, no time-out), and every step, as the
    # run's own recorder holds it (pam-run --record: the bag has every step, which a collector
    # outside the run does not when the run's writers exit before it has read their last
    # messages: 1790 of the last 2001 under two suites' load), must equal the offline run (same
    # RK4, same ZOH, same controller code) at its stamp to 1e-9. The error after t = 10 s stays
    # within the offline bound of test_scenarios (rms < 0.03 rad). rig_sin: every effect of the
    # rig (the valve's lag, delay and deadband, hysteresis, friction, the encoder) lives in
    # PlantLoop, which plant_sim and the simulator share: the same floats again.
    r = pam_run(tmp_path, scenario, '--duration', '12', '--record',
                '--set', 'node.lockstep_timeout=10.0', *composed)
    assert r.returncode == 0, dds.explain(r, tmp_path / 'run')
    stats = json.loads((tmp_path / 'run' / 'loop_stats.json').read_text())
    assert stats['delivery'] == ('intra-process' if composed[-1:] == ['--composed'] else 'dds')
    assert stats['joint_states_published'] == 12001 and stats['commands_received'] == 12001
    assert stats['lockstep_timeouts'] == 0 and stats['ignored_commands'] == 0
    info, msgs = read_bag(tmp_path / 'run' / 'bag')
    assert info.recovered is None
    assert info.counts['/joint_states'] == 12001, info.counts
    rec = loop_series(msgs)
    off = simulate(load_scenario(scenario, ['sim.duration=12.0']))
    t = rec['t']
    assert len(t) == 12001
    k = np.rint(t * 1000).astype(int)
    np.testing.assert_array_equal(k, np.arange(12001))
    np.testing.assert_allclose(t, off['t'], rtol=0, atol=1e-9)
    rig = scenario.startswith('rig')
    if rig:     # the encoder's x1, as the controller measured it offline (e = y1 - y_r)
        np.testing.assert_allclose(rec['x1'], off['e'] + off['y_r'], rtol=0, atol=1e-9)
    else:
        np.testing.assert_allclose(rec['x1'], off['x1'], rtol=0, atol=1e-9)
        np.testing.assert_allclose(rec['x2'], off['x2'], rtol=0, atol=1e-9)
    for name in ('v', 'v_cmd', 'e'):
        np.testing.assert_allclose(rec[name], off[name], rtol=0, atol=1e-9, err_msg=name)
    tail = k >= 10000
    assert float(np.sqrt(np.mean(rec['e'][tail] ** 2))) < (0.06 if rig else 0.03)  # test_scenario


def test_wall_clock_loop_runs_at_200_hz_for_10_s(tmp_path):
    col = dds.Collector(tmp_path)
    try:
        r = pam_run(tmp_path, 'physical_sin', '--mode', 'wall', '--duration', '10',
                    '--set', 'node.publish_rate=200.0')
        assert r.returncode == 0, dds.explain(r, tmp_path)
    finally:
        data = col.stop()
    n_cmd = len(data['valve_command'])
    # wall mode starts publishing at once; the collector is matched by discovery a few seconds
    # later, so measure the rate over what it received: 200 Hz within 10 %
    t = np.array([m[1] for m in data['joint_states']])
    assert len(t) > 1000
    rate = (len(t) - 1) / (t[-1] - t[0])
    assert 180.0 < rate < 210.0, rate
    assert 0.004 < np.median(np.diff(t)) < 0.006
    plant = [d for d in data['diagnostics'] if d[2].startswith('/plant_sim')]
    assert any(180.0 < float(d[5]['publish_rate_hz']) < 210.0 for d in plant)
    # the controller commands from the moment discovery has matched it with the reference
    # (seconds, on a loaded machine); from then on it answers every joint state
    t_first = data['valve_command'][0][0]
    n_js_after = sum(1 for r in data['joint_states'] if r[0] >= t_first)
    assert n_js_after > 600
    assert n_cmd >= 0.95 * n_js_after, (n_cmd, n_js_after)
    x1 = np.array([m[2][0] for m in data['joint_states']])
    assert np.all(np.abs(x1) < 1.3)
    # OK at the end of the run (its very end is an input gap: the plant has stopped)
    ctrl = [d for d in data['diagnostics'] if d[2].startswith('/adaptive_controller')
            and d[0] <= data['joint_states'][-1][0]]
    assert ctrl and ctrl[-1][3] == 0, ctrl[-1:]


def test_plant_watchdog_engages_when_the_controller_is_killed(tmp_path):
    params = {'/**': {'scenario': 'physical_sin'},
              'plant_sim': {'node.publish_rate': 200.0}}
    col = dds.Collector(tmp_path)
    procs = [dds.start_node(n, params, tmp_path) for n in
             ('adaptive_controller', 'reference', 'plant_sim')]
    try:
        # the loop runs with commands: 3 s of them at 200 Hz
        assert dds.wait_for(lambda: col.count('valve_command') > 600, 90), dds.explain(tmp_path)
        procs[0].send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        n_kill = col.count('valve_applied')
        d_kill = col.count('diagnostics:/plant_sim')
        # 3 s more of the plant at 200 Hz, and two of its reports since the kill
        assert dds.wait_for(lambda: col.count('valve_applied') > n_kill + 600
                            and col.count('diagnostics:/plant_sim') >= d_kill + 2, 90), \
            dds.explain(tmp_path)
    finally:
        data = col.stop()
        dds.stop(*procs)
    applied = [(r[0], r[2]) for r in data['valve_applied']]
    before = [u for t, u in applied if t < t_kill - 0.2]
    after = [u for t, u in applied if t > t_kill + 0.5 + 1.0]    # watchdog 0.5 s, 1 s margin
    assert any(abs(u) > 1e-6 for u in before)                     # it was being controlled
    assert len(after) > 100                                       # joint_states keep coming
    assert all(u == 0.0 for u in after)                           # the safe voltage
    js_after = [r for r in data['joint_states'] if r[0] > t_kill + 1.5]
    assert len(js_after) > 100
    plant = [d for d in data['diagnostics'] if d[2].startswith('/plant_sim')]
    assert any(d[3] == 1 and 'watchdog' in d[4] for d in plant)


def test_corrupted_joint_states_and_references_are_dropped_and_flagged(tmp_path):
    params = {'/**': {'scenario': 'physical_sin'}, 'plant_sim': {'node.publish_rate': 200.0}}
    col = dds.Collector(tmp_path)
    procs = [dds.start_node(n, params, tmp_path) for n in
             ('adaptive_controller', 'reference', 'plant_sim')]
    try:
        # the loop commands (1 s of it at 200 Hz) before the injection
        assert dds.wait_for(lambda: col.count('valve_command') > 200, 90), dds.explain(tmp_path)
        inj = subprocess.run([sys.executable, str(dds.HERE / 'inject.py'), '20'],
                             env=dds.env(), capture_output=True, text=True, timeout=120)
        assert 'injected' in inj.stdout, inj.stdout + inj.stderr
        # after it, two reports of the controller (the second counts every bad message) and
        # 1.5 s of commands at 200 Hz
        n0, d0 = col.count('valve_command'), col.count('diagnostics:/adaptive_controller')
        assert dds.wait_for(lambda: col.count('valve_command') > n0 + 300
                            and col.count('diagnostics:/adaptive_controller') >= d0 + 2, 90), \
            dds.explain(tmp_path)
        alive = procs[0].poll() is None
    finally:
        data = col.stop()
        dds.stop(*procs)
    assert alive, dds.explain(tmp_path)
    cmds = [r[2] for r in data['valve_command']]
    assert all(math.isfinite(c) for c in cmds)
    ctrl = [d for d in data['diagnostics'] if d[2].startswith('/adaptive_controller')]
    rejected = max(int(d[5]['rejected_inputs']) for d in ctrl)
    assert rejected >= 180                      # 20 rounds of 5 bad joint states, 4 bad windows
    assert any(d[3] == 1 for d in ctrl)         # WARN raised
    assert not any(d[3] == 2 for d in ctrl)     # never ERROR: the loop is fine
    # the loop kept commanding during and after the injection
    t_end = data['valve_command'][-1][0]
    assert sum(1 for r in data['valve_command'] if r[0] > t_end - 1.0) > 100
    log = (tmp_path / 'adaptive_controller.log').read_text()
    assert log.count('input not used') < 20     # throttled, not one line per message


def test_invalid_parameters_are_rejected(tmp_path):
    # at start: a params file with a negative gain, an int for a float, a NaN
    for bad in ({'controller.gains.c1': -1.0}, {'controller.gains.c1': 'abc'},
                {'controller.robust.delta_c': float('nan')}, {'scenario': 'nope'}):
        p = dds.start_node('adaptive_controller', {'adaptive_controller': bad}, tmp_path)
        try:
            assert p.wait(timeout=60) == 2
        finally:
            dds.stop(p)
        log = (tmp_path / 'adaptive_controller.log').read_text()
        key = next(iter(bad))
        lines = [x for x in log.splitlines() if 'configuration error' in x]
        # one line "configuration error: <key>: <reason>", the key said once
        assert len(lines) == 1 and lines[0].startswith(f'configuration error: {key}: '), log
        assert lines[0].count(f'{key}:') == 1, lines[0]
        assert 'Traceback' not in log
    # at run time: rejected with a reason, the node keeps its value
    p = dds.start_node('adaptive_controller', {'adaptive_controller': {}}, tmp_path)
    try:
        def set_(name, value):
            r = subprocess.run([sys.executable, str(dds.HERE / 'set_param.py'),
                                'adaptive_controller', name, value], env=dds.env(),
                               capture_output=True, text=True, timeout=90)
            return json.loads(r.stdout.strip().splitlines()[-1])
        r = set_('controller.gains.c1', '-1.0')
        assert r['successful'] is False
        assert r['reason'] == 'controller.gains.c1: -1.0 is out of range: must be > 0.0', r
        r = set_('controller.gains.c1', '3')                  # an integer for a float
        assert r['successful'] is True, r
        r = set_('controller.robust.d_term', 'sgn')
        assert r['successful'] is False and 'd_term' in r['reason']
        r = set_('controller.gains.c1', '"abc"')
        assert r['successful'] is False
        r = set_('controller.adaptation.l_d1', '.nan')
        assert r['successful'] is False
        r = set_('controller.initial.d1_hat', '1.0')
        assert r['successful'] is False                       # read-only
        r = set_('controller.gains.c1', '2.0')
        assert r['successful'] is True
        assert p.poll() is None
    finally:
        dds.stop(p)


@pytest.mark.parametrize('name', ['plant_sim', 'adaptive_controller', 'reference'])
def test_each_node_runs_alone_with_no_params_file_and_stops_on_sigint(tmp_path, name):
    # `ros2 run pam_control <name>` with no params file: the default scenario, no error
    log = tmp_path / f'{name}.log'
    col = dds.Collector(tmp_path, topics=['diagnostics'])
    p = subprocess.Popen([sys.executable, '-m', f'pam_control.nodes.{name}'], env=dds.env(),
                         stdout=log.open('wb'), stderr=subprocess.STDOUT,
                         start_new_session=True)
    try:
        # up, and its timers run: two of its statuses on /diagnostics (one a second)
        assert dds.wait_for(lambda: col.count(f'diagnostics:/{name}') >= 2
                            or p.poll() is not None, 90), dds.explain(log)
        assert p.poll() is None, dds.explain(log)
        p.send_signal(signal.SIGINT)
        assert p.wait(timeout=30) == 0
    finally:
        dds.stop(p)
        col.stop()
    assert 'Traceback' not in log.read_text()


def test_integers_for_floats_and_misspelled_names(tmp_path):
    # -p controller.gains.c1:=2 (an integer) starts the node with c1 = 2.0; a misspelled name
    # gets a WARN naming the closest valid one, and the node still runs
    log = tmp_path / 'adaptive_controller.log'
    p = subprocess.Popen([sys.executable, '-m', 'pam_control.nodes.adaptive_controller',
                          '--ros-args', '-p', 'controller.gains.c1:=2',
                          '-p', 'controller.gains.c9:=1.0', '-p', 'node.dt_mx:=0.1'],
                         env=dds.env(), stdout=log.open('wb'), stderr=subprocess.STDOUT,
                         start_new_session=True)
    try:
        assert dds.wait_for(lambda: 'b0 =' in log.read_text(), 60), dds.explain(log)
        out = subprocess.run([sys.executable, str(dds.HERE / 'param_roundtrip.py'),
                              'adaptive_controller', str(tmp_path / 'dump.yaml')],
                             env=dds.env(), capture_output=True, text=True, timeout=180)
        assert p.poll() is None, dds.explain(log)
    finally:
        dds.stop(p)
    text = log.read_text()
    assert 'controller.gains.c9: unknown parameter, ignored; did you mean controller.gains.c' \
        in text, text
    assert 'node.dt_mx: unknown parameter, ignored; did you mean node.dt_max?' in text, text
    before = json.loads(out.stdout.strip().splitlines()[-1])['before']
    assert before['controller.gains.c1'] == '2.0'


@pytest.mark.parametrize('name,scenario', [('plant_sim', 'physical_sin'),
                                           ('adaptive_controller', 'physical_sin'),
                                           ('adaptive_controller', 'case1_sin'),
                                           ('reference', 'case1_sin')])
def test_param_dump_loads_back(tmp_path, name, scenario):
    # ros2 param dump, then ros2 param load of that file, with rclpy's own client and parser:
    # every writable parameter loads back (inf, 1e-05 and controller.b0 included), read-only ones
    # are refused only for being read-only, and no value changes
    p = dds.start_node(name, {name: {'scenario': scenario}}, tmp_path)
    try:
        out = subprocess.run([sys.executable, str(dds.HERE / 'param_roundtrip.py'), name,
                              str(tmp_path / 'dump.yaml')], env=dds.env(),
                             capture_output=True, text=True, timeout=180)
        assert out.returncode == 0, dds.explain(out, tmp_path)
    finally:
        dds.stop(p)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    dump = (tmp_path / 'dump.yaml').read_text()
    failed = {k: why for k, (ok, why) in r['loaded'].items() if not ok}
    assert all('read-only' in why for why in failed.values()), failed
    assert len(r['loaded']) - len(failed) >= 4
    assert r['before'] == r['after']
    if name == 'adaptive_controller':
        assert 'controller.v_limit' not in failed
        assert scenario != 'case1_sin' or 'v_limit: .inf' in dump
        assert 'node.dt_min' not in failed and 'controller.b0' not in failed


def loop_process(tmp, *ros_args, code=''):
    """The composed executable ``loop`` (optionally after ``code``, run first in its process)."""
    script = f'{code}\nimport sys\nfrom pam_control.nodes.loop import main\n' \
             'sys.exit(main(sys.argv[1:]))'
    log = tmp / 'loop.log'
    proc = subprocess.Popen([sys.executable, '-c', script, '--ros-args', *ros_args],
                            env=dds.env(), stdout=log.open('wb'), stderr=subprocess.STDOUT,
                            start_new_session=True)
    return proc, log


def test_composed_loop_stops_on_sigint(tmp_path):
    # wall mode, no end: SIGINT stops all three nodes of the one process, exit 0, no traceback,
    # and the plant's statistics are written (its close() ran)
    col = dds.Collector(tmp_path, topics=['valve_command'])
    proc, log = loop_process(tmp_path, '-p', 'scenario:=physical_sin',
                             '-p', f'node.stats_file:={tmp_path / "stats.json"}')
    try:
        # the loop commands: 600 commands seen outside (the plant counts more)
        assert dds.wait_for(lambda: col.count('valve_command') > 600
                            or proc.poll() is not None, 90), dds.explain(log)
        assert proc.poll() is None, dds.explain(log)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0, dds.explain(log)
    finally:
        dds.stop(proc)
        col.stop()
    stats = json.loads((tmp_path / 'stats.json').read_text())
    assert stats['commands_received'] > 500, stats
    assert 'Traceback' not in log.read_text()


def test_composed_loop_ends_when_a_callback_raises(tmp_path):
    # a fault inside a node of the composed process: the process says so, closes every node
    # (the plant still writes its statistics) and ends with exit 1, instead of spinning on
    code = ('from pam_control.core.control import control_loop as cl\n'
            'step = cl.ControllerLoop.step_sample\n'
            'def faulty(self, *a):\n'
            '    if self.steps >= 500:\n'
            '        raise RuntimeError("injected fault")\n'
            '    return step(self, *a)\n'
            'cl.ControllerLoop.step_sample = faulty\n')
    proc, log = loop_process(tmp_path, '-p', 'node.mode:=lockstep', '-p', 'node.duration:=20.0',
                             '-p', f'node.stats_file:={tmp_path / "stats.json"}', code=code)
    try:
        assert proc.wait(timeout=120) == 1, dds.explain(log)
    finally:
        dds.stop(proc)
    text = log.read_text()
    assert 'injected fault' in text and 'error, stopping every node' in text, text
    assert json.loads((tmp_path / 'stats.json').read_text())['joint_states_published'] >= 500


@pytest.mark.parametrize('action', ['report', 'safe_voltage', 'remedy'])
def test_recoverable_margin_on_diagnostics(tmp_path, action):
    # case1_exp in lockstep: offline, the paper's law leaves the recoverable region at
    # t = 1.157 s and |x| < 50 only at 7.1 s. The controller must say so when it happens: ERROR
    # on /diagnostics for the right reason, then the configured action; with the remedy the
    # state never leaves, and nothing says ERROR.
    extra = {'report': [],
             # 8 s: the process lives 0.5 s of wall time after the latch, for an outside
             # reader to take the last batches of controller_state before its writer exits
             # (4 s: a clean clone's collector once ended at 1.099 s, six batches short)
             'safe_voltage': ['--set', 'node.unrecoverable_action=safe_voltage',
                              '--duration', '8'],
             'remedy': ['--set', 'controller.saturation.remedy=filter']}[action]
    col = dds.Collector(tmp_path, topics=['valve_command', 'diagnostics', 'controller_state'])
    try:
        r = pam_run(tmp_path, 'case1_exp', '--duration', '4', '--composed',
                    '--set', 'node.wait_for_subscribers=2', '--set', 'node.lockstep_timeout=10.0',
                    *extra)
        assert r.returncode == 0, dds.explain(r, tmp_path / 'run')
    finally:
        data = col.stop()
    ctrl = [d for d in data['diagnostics'] if d[2].startswith('/adaptive_controller')]
    assert len(ctrl) >= 2, ctrl
    assert all(d[5]['recoverable_region'] == 'strip' for d in ctrl)
    margins = [float(d[5]['recoverable_margin_min']) for d in ctrl]
    assert all(math.isfinite(m) for m in margins)
    tc, margin = series(data, 'controller_state', 'margin')
    assert np.all(np.isfinite(margin))
    log = (tmp_path / 'run' / 'loop.log').read_text()      # composed: one process, one log
    if action == 'remedy':
        assert not any(d[3] == 2 for d in ctrl), ctrl
        assert margin.min() > 0.0
        assert sum(int(d[5]['remedy_active_steps']) for d in ctrl) > 100
        assert 'recoverable region' not in log
        return
    # left the region between 1.1 and 1.3 s of sim time (offline: 1.157 s); with safe_voltage
    # the step that left it is the first not recorded (its command was the safe voltage)
    t_out = tc[np.argmax(margin < 0.0)] if action == 'report' else tc[-1]
    assert 1.1 < t_out < 1.3, t_out
    assert any(d[3] == 2 and 'recoverable region' in d[4] for d in ctrl), ctrl
    assert int(ctrl[-1][5]['steps_outside_region']) > 0
    assert 'left the recoverable region' in log
    if action == 'safe_voltage':
        assert 'diverged: state left the recoverable region' in log
        assert any(d[3] == 2 and d[4].startswith('diverged') for d in ctrl)
        # latched at t_out: no controller_state after it, and the safe voltage from then on
        # (2.8 s of the 4 s: the collector's last 1000 commands)
        assert margin.min() > 0.0
        cmds = [c[2] for c in data['valve_command']]
        assert len(cmds) > 2000 and all(c == 0.0 for c in cmds[-1000:])


def test_composed_lockstep_plant_reports_diagnostics_every_sim_second(tmp_path):
    # seen: with mode:=lockstep composed:=true, plant_sim's status came once in 15 s (its
    # sim-time timer starved on the events executor); now both nodes report per sim second
    col = dds.Collector(tmp_path, topics=['diagnostics', 'joint_states'])
    proc, log = loop_process(tmp_path, '-p', 'node.mode:=lockstep', '-p', 'node.duration:=8.0',
                             '-p', 'node.wait_for_subscribers:=2')
    try:
        assert proc.wait(timeout=180) == 0, dds.explain(log)
    finally:
        dds.stop(proc)
    data = col.stop()
    names = [d[2] for d in data['diagnostics']]
    plant = [n for n in names if n.startswith('/plant_sim')]
    ctrl = [n for n in names if n.startswith('/adaptive_controller')]
    ref = [n for n in names if n.startswith('/reference')]
    # 8 whole sim seconds: one report each (a margin of 2 for the collector's best effort); the
    # reference too (seen: 2 reports in 80 s of sim time, its wall timer starved)
    assert len(plant) >= 6 and len(ctrl) >= 6 and len(ref) >= 6, \
        (len(plant), len(ctrl), len(ref), dds.explain(log))
    # every status on the one clock of the run, sim time (seen: plant_sim in wall time,
    # 1797727499.8, beside the controller's 31.0)
    stamps = [d[1] for d in data['diagnostics']]
    assert all(0.0 < s <= 9.0 for s in stamps), sorted(stamps)


@pytest.mark.parametrize('scenario, order', [
    ('case1_sin', ('plant_sim', 'reference', 'adaptive_controller')),
    ('case2_sin', ('adaptive_controller', 'reference', 'plant_sim')),
    ('case2_sin', ('reference', 'adaptive_controller', 'plant_sim'))],
    ids=['case1_plant_first', 'case2_controller_first', 'case2_reference_first'])
def test_nodes_started_in_any_order_seconds_apart_close_the_loop(tmp_path, scenario, order):
    # seen with ros2 run: plant_sim first, the others 1 s later, and case1's open-loop unstable
    # plant had run away at the safe voltage before the first command (the controller latched
    # "diverged" within 3 s); a reference started 5 s early made case2_sin diverge offline too.
    # Now the plant rests at x0 and the reference plays y_r(0) until the first command, so the
    # loop starts as the offline run does, at t = 0, whatever the order
    params = {'/**': {'scenario': scenario},
              'plant_sim': {'node.publish_rate': 200.0, 'node.physics_rate': 1000.0,
                            'node.stats_file': str(tmp_path / 'stats.json')}}
    col = dds.Collector(tmp_path, topics=['controller_state', 'diagnostics'])
    procs = []
    try:
        for i, name in enumerate(order):
            if i:
                time.sleep(3.0)  # what the test is about: each node 3 s after the one before
            procs.append(dds.start_node(name, params, tmp_path))
        # the loop runs 8 s from its first command on: 1600 steps at 200 Hz
        assert dds.wait_for(lambda: col.count('controller_state') >= 1600
                            or any(p.poll() is not None for p in procs), 120), \
            dds.explain(tmp_path)
        assert all(p.poll() is None for p in procs), dds.explain(tmp_path)
    finally:
        dds.stop(*procs)
        data = col.stop()
    stats = json.loads((tmp_path / 'stats.json').read_text())
    # waiting for the first command is not a trip, so a trip is a stall of the running loop: a
    # loaded host makes one now and then (seen in a clean-clone suite, 2026-12-17: 1 trip, 133
    # of 1822 commands late); what this test asks is that the loop starts at t = 0 and tracks
    assert stats['watchdog_trips'] <= 2, stats
    assert 3.0 < stats['sim_time_s'] < 12.0, stats        # from the first command, not the start
    ctrl = [d for d in data['diagnostics'] if d[2].startswith('/adaptive_controller')]
    assert not any('diverged' in d[4] for d in ctrl), [d[4] for d in ctrl]
    t, e = series(data, 'controller_state', 'e')
    assert len(t) > 1000 and np.all(np.abs(e) < 4.0), float(np.max(np.abs(e)))
    # the offline run's error over the same seconds, with a margin for wall-clock timing
    off = simulate(load_scenario(scenario, ['sim.duration=8.0', 'sim.control_rate=200.0']))
    last = t >= t[-1] - 3.0
    rms = float(np.sqrt(np.mean(e[last] ** 2)))
    rms_off = float(np.sqrt(np.mean(off['e'][off['t'] >= 5.0] ** 2)))
    assert rms < 3.0 * rms_off + 0.02, (rms, rms_off)


def test_a_gap_of_the_reference_is_not_called_a_gap_of_joint_states(tmp_path):
    # seen: with the reference gone, the controller logged "input gap: no joint_states"
    params = {'/**': {'scenario': 'physical_sin'}, 'plant_sim': {'node.publish_rate': 200.0}}
    col = dds.Collector(tmp_path, topics=['valve_command'])
    procs = [dds.start_node(n, params, tmp_path)
             for n in ('adaptive_controller', 'reference', 'plant_sim')]
    log = tmp_path / 'adaptive_controller.log'
    try:
        # the loop runs: 2 s of commands at 200 Hz
        assert dds.wait_for(lambda: col.count('valve_command') > 400, 90), dds.explain(tmp_path)
        # a loaded host stalls the plant now and then (gaps of joint_states, rightly named as
        # such, seen before the kill in CI); what counts is what the reference's gap is called
        n0 = len(log.read_text())
        procs[1].kill()
        assert dds.wait_for(lambda: 'no current reference (joint_states arrive)'
                            in log.read_text()[n0:], 30), dds.explain(log)
    finally:
        dds.stop(*procs)
        col.stop()


def test_wall_mode_saturation_counts_only_real_saturation(tmp_path):
    # seen: a loop that never saturated (largest command 1.76 V of u_M 5 V) reported
    # saturation_fraction 0.094: each command was compared with a valve_applied value of
    # another command. Now each applied value is paired with its command by the stamp
    params = {'/**': {'scenario': 'physical_sin'}, 'plant_sim': {'node.publish_rate': 500.0}}
    col = dds.Collector(tmp_path, topics=['diagnostics', 'controller_state'])
    procs = [dds.start_node(n, params, tmp_path)
             for n in ('adaptive_controller', 'reference', 'plant_sim')]
    try:
        # 8 s of the loop at 500 Hz, and five of the controller's reports
        assert dds.wait_for(lambda: col.count('controller_state') >= 4000
                            and col.count('diagnostics:/adaptive_controller') >= 5, 120), \
            dds.explain(tmp_path)
    finally:
        dds.stop(*procs)
        data = col.stop()
    _, v_cmd = series(data, 'controller_state', 'v_cmd')
    assert len(v_cmd) > 1000 and float(np.max(np.abs(v_cmd))) < 5.0    # never saturated
    fractions = [float(d[5]['saturation_fraction']) for d in data['diagnostics']
                 if d[2].startswith('/adaptive_controller') and 'saturation_fraction' in d[5]]
    assert len(fractions) >= 4 and max(fractions) == 0.0, fractions
    _, du = series(data, 'controller_state', 'delta_u')
    assert float(np.max(np.abs(du))) < 1e-6, float(np.max(np.abs(du)))   # (14) sees no deficit


def test_lockstep_starts_when_the_reference_matches_after_the_first_clock(tmp_path):
    # seen in the suite (twice on 2026-12-16): a recorder's /clock subscription let plant_sim
    # start the lockstep loop before the reference had matched; the reference never got
    # /clock(0), published no window for step 0, and step 0 waited the whole lockstep_timeout
    # and ran at the safe voltage (commands_received one short). Now /clock(t_k) is sent again
    # while a step waits, so a late reference starts the loop as soon as it matches; and the
    # reference answers a repeated /clock with its window again (seen 2026-12-17, 3 runs in 6
    # on a loaded host: the controller matched the reference after its one window of step 0).
    params = {'/**': {'scenario': 'case1_sin'},
              'plant_sim': {'node.mode': 'lockstep', 'node.duration': 2.0,
                            'node.lockstep_timeout': 60.0, 'node.wait_for_subscribers': 1,
                            'node.stats_file': str(tmp_path / 'stats.json')},
              'adaptive_controller': {'node.sync': 'lockstep', 'use_sim_time': True},
              'reference': {'use_sim_time': True},
              'recorder': {'use_sim_time': True, 'output': str(tmp_path / 'bag'),
                           'qos': 'reliable'}}
    procs = {n: dds.start_node(n, params, tmp_path)
             for n in ('recorder', 'adaptive_controller', 'plant_sim')}
    try:
        # the loop has started (its first /clock is out) before the reference exists
        assert dds.wait_for(lambda: 'lockstep' in (tmp_path / 'plant_sim.log').read_text(), 60)
        time.sleep(3.0)      # what the test is about: a reference 3 s late
        procs['reference'] = dds.start_node('reference', params, tmp_path)
        # the 60 s timeout would end step 0 only after this (25 s were too few for 2 s of
        # the loop under two suites' load)
        try:
            rc = procs['plant_sim'].wait(timeout=50)
        except subprocess.TimeoutExpired:
            rc = None
        assert rc == 0, dds.explain(tmp_path)
    finally:
        dds.stop(*procs.values())
    stats = json.loads((tmp_path / 'stats.json').read_text())
    assert stats['lockstep_timeouts'] == 0 and stats['commands_received'] == 2001, stats


def test_two_loops_in_two_namespaces_are_told_apart_on_diagnostics(tmp_path):
    # seen: with -r __ns:=/left and /right, /diagnostics carried two identical entries
    # "adaptive_controller: loop" [pam_joint]; the status is now named after the node's fully
    # qualified name (diagnostic_updater's convention), its hardware_id the joint
    params = {'/**': {'scenario': 'case1_sin', 'node.publish_rate': 200.0}}
    col = dds.Collector(tmp_path, topics=['diagnostics'])
    procs = []
    try:
        for ns in ('left', 'right'):
            (tmp_path / ns).mkdir()
            procs += [dds.start_node(n, params, tmp_path / ns, remaps=[f'__ns:=/{ns}'])
                      for n in ('plant_sim', 'adaptive_controller', 'reference')]
        want = {f'/{ns}/{n}' for ns in ('left', 'right')
                for n in ('plant_sim: valve and joint', 'adaptive_controller: loop',
                          'reference: limits')}

        def seen() -> set[str]:
            try:
                counts = json.loads(Path(str(col.out) + '.progress').read_text())
            except (OSError, ValueError):
                return set()
            return {k.split(':', 1)[1] for k in counts if k.startswith('diagnostics:')}
        assert dds.wait_for(lambda: want <= seen(), 90), (seen(), dds.explain(tmp_path))
    finally:
        data = col.stop()
        dds.stop(*procs)
    by_name = {d[2]: d for d in data['diagnostics']}
    assert want <= set(by_name), sorted(by_name)
    assert not any(n.startswith(('adaptive_controller', 'plant_sim')) for n in by_name)
    for ns in ('left', 'right'):
        assert 'tracking_rms' in by_name[f'/{ns}/adaptive_controller: loop'][5]
