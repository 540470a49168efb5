"""adaptive_controller as a managed node over DDS: arm, disarm, re-arm, refused transitions,
and ~/reset of a latched ERROR, with the calls ``ros2 lifecycle`` and ``ros2 service call`` make
(test/helpers/lifecycle_call.py). Wall mode, physical_sin at 200 Hz; margins for a loaded
2-core machine (seconds, not periods); the arming test runs with one core kept busy."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import dds

pytestmark = pytest.mark.dds

HERE = Path(__file__).resolve().parents[1] / 'helpers'


def lifecycle(*actions: str) -> list[dict]:
    r = subprocess.run([sys.executable, str(HERE / 'lifecycle_call.py'), 'adaptive_controller',
                        *actions], env=dds.env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    return [json.loads(line) for line in r.stdout.splitlines()]


def set_param(name: str, value: str) -> dict:
    r = subprocess.run([sys.executable, str(HERE / 'set_param.py'), 'adaptive_controller', name,
                        value], env=dds.env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads(r.stdout.splitlines()[-1])


def start_loop(tmp_path, controller: dict) -> dict:
    params = {'/**': {'scenario': 'physical_sin'}, 'plant_sim': {'node.publish_rate': 200.0},
              'adaptive_controller': controller}
    names = ('adaptive_controller', 'reference', 'plant_sim')
    return dict(zip(names, (dds.start_node(n, params, tmp_path) for n in names)))


def signal_series(data, name):
    recs = data['controller_state']
    i = recs[0][2].index(name)
    return np.array([r[0] for r in recs]), np.array([r[3][i] for r in recs])


def test_arm_disarm_rearm_and_refused_transitions(tmp_path):
    # under load: a process keeps one of the two cores busy the whole time
    col = dds.Collector(tmp_path, topics=['valve_command_stamped', 'controller_state'])
    procs = start_loop(tmp_path, {'node.autostart': False})
    hog = subprocess.Popen([sys.executable, '-c', 'while True: pass'], start_new_session=True)
    try:
        assert dds.wait_for(lambda: 'node.autostart is false' in
                            (tmp_path / 'adaptive_controller.log').read_text(), 60), \
            dds.explain(tmp_path)
        time.sleep(3.0)             # an absence is watched over a time: 3 s unconfigured
        assert col.count('valve_command_stamped') == 0          # unconfigured: no command
        got = lifecycle('get', 'configure', 'get', 'activate', 'get')
        assert [g.get('state') or g.get('success') for g in got] == [
            'unconfigured', True, 'inactive', True, 'active'], got
        assert dds.wait_for(lambda: col.count('valve_command_stamped') > 400, 60)
        t_armed_1 = time.monotonic()
        # the envelope before the disarm: 3 s of controller_state at 200 Hz
        n_armed = col.count('controller_state')
        assert dds.wait_for(lambda: col.count('controller_state') >= n_armed + 600, 90)
        got = lifecycle('deactivate', 'bogus', 'id:99', 'get')
        t_off = time.monotonic()
        assert [g.get('state', g.get('success')) for g in got] == [
            True, False, False, 'inactive'], got
        time.sleep(3.0)             # an absence is watched over a time: 5 s disarmed
        n_off = col.count('valve_command_stamped')
        time.sleep(2.0)
        assert col.count('valve_command_stamped') == n_off       # nothing while disarmed
        assert lifecycle('activate')[0]['success'] is True
        assert dds.wait_for(lambda: col.count('valve_command_stamped') > n_off + 400, 60)
        # the 2 s after the re-arm in controller_state: 400 steps at 200 Hz, and some more
        n_on = col.count('controller_state')
        assert dds.wait_for(lambda: col.count('controller_state') >= n_on + 200, 90)
        alive = all(p.poll() is None for p in procs.values())
        got = lifecycle('deactivate', 'cleanup', 'get', 'shutdown', 'get')
        assert [g.get('state', g.get('success')) for g in got] == [
            True, True, 'unconfigured', True, 'finalized'], got
    finally:
        data = col.stop()
        dds.stop(*procs.values(), hog)
    assert alive, dds.explain(tmp_path)
    cmds = data['valve_command_stamped']
    rx = np.array([c[0] for c in cmds])
    # disarm: the pause is the longest silence (the calls return a moment after they act); the
    # command right before it is the safe voltage (physical_sin: 0 V), and it lasts from
    # before the 5 s in which no command came until the re-arm
    k = int(np.argmax(np.diff(rx)))
    assert rx[k] < t_off + 0.5 and rx[k + 1] > t_off + 5.0, (rx[k] - t_off, rx[k + 1] - t_off)
    assert cmds[k][2] == [0.0], [(c[0] - t_off, c[2]) for c in cmds[k - 3:k + 2]]
    t_on = rx[k + 1]
    # re-arm is bumpless: |r2| and |v| after it within 2x their envelope before the disarm
    t, r2 = signal_series(data, 'r2')
    _, v = signal_series(data, 'v_cmd')
    assert np.all(np.isfinite(r2)) and np.all(np.isfinite(v))
    before = (t > t_armed_1) & (t < rx[k] - 0.5)
    after = (t > t_on) & (t < t_on + 2.0)
    assert before.sum() > 100 and after.sum() > 100, (before.sum(), after.sum())
    assert np.max(np.abs(r2[after])) <= 2.0 * max(np.max(np.abs(r2[before])), 0.05)
    assert np.max(np.abs(v[after])) <= 2.0 * np.max(np.abs(v[before]))


def test_reset_clears_a_divergence_and_refuses_while_unsafe(tmp_path):
    # node.state_bound 0.3 on a 0.5 rad sine: diverged within a second, safe voltage from then
    col = dds.Collector(tmp_path, topics=['valve_command_stamped', 'diagnostics'])
    procs = start_loop(tmp_path, {'node.state_bound': 0.3})
    log = tmp_path / 'adaptive_controller.log'
    try:
        assert dds.wait_for(lambda: 'diverged' in log.read_text(), 60), dds.explain(tmp_path)
        time.sleep(2.0)             # the joint comes to rest under the safe voltage
        # the joint (near 0 under the safe voltage) beyond limits set now: refused, with why
        assert set_param('node.position_limits', '[0.9, 1.0]')['successful']
        (r,) = lifecycle('reset')
        assert r['success'] is False and 'beyond node.position_limits' in r['message'], r
        assert set_param('node.position_limits', '[-1.1, 1.1]')['successful']
        assert set_param('node.state_bound', '50.0')['successful']
        n0 = col.count('valve_command_stamped')
        (r,) = lifecycle('reset')
        assert r['success'] is True and 'cleared' in r['message'], r
        t_reset = time.monotonic()
        assert dds.wait_for(lambda: col.count('valve_command_stamped') > n0 + 400, 60)
        # two reports of the loop from 1.5 s after the reset on
        d0 = col.count('diagnostics:/adaptive_controller: loop')
        assert dds.wait_for(lambda: col.count('diagnostics:/adaptive_controller: loop')
                            >= d0 + 2, 90)
        alive = all(p.poll() is None for p in procs.values())
    finally:
        data = col.stop()
        dds.stop(*procs.values())
    assert alive, dds.explain(tmp_path)
    after = [c[2][0] for c in data['valve_command_stamped'] if c[0] > t_reset + 0.5]
    assert len(after) > 200 and any(v != 0.0 for v in after)       # controlling again
    diag = [d for d in data['diagnostics'] if d[2] == '/adaptive_controller: loop'
            and d[0] > t_reset + 1.5]
    assert diag and all(d[3] != 2 for d in diag), [d[4] for d in diag]
    assert int(diag[-1][5]['resets']) == 1
