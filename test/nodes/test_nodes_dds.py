"""The wall-clock loop over real DDS: real processes, real topics, no mocks: its rate, the plant's
watchdog, bad inputs dropped and flagged, each node alone, any start order, gaps named by what
they lack, saturation counted only when real, two loops in two namespaces.

Margins are for a loaded 2-core machine: counts within wide bands, timeouts of tens of seconds.
Every process is stopped in ``finally``. DDS traffic is isolated per test (test/helpers/dds.py).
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

from pam_control.core.config.scenario import load_scenario
from pam_control.core.sim.simulator import simulate

import dds
from loops import pam_run, series

pytestmark = pytest.mark.dds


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
    off = simulate(load_scenario(scenario, ['sim.duration=8.0', 'sim.control_rate=200.0']),
                   engine='pure')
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
