"""valve_driver over DDS with pam-fake-device behind a pseudo-terminal: the whole loop through
bytes (controller -> valve_driver -> pty -> emulated board -> pty -> valve_driver ->
joint_states), in lockstep against the offline run, and in wall mode under each fault."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from pam_control.core.config.scenario import load_scenario
from pam_control.core.sim.simulator import simulate

import dds

pytestmark = pytest.mark.dds


def start_device(tmp_path, *args: str, scenario: str = 'rig_sin'
                 ) -> tuple[subprocess.Popen, str]:
    """pam-fake-device (its stdin takes the fault commands); the link's path."""
    link = str(tmp_path / 'valve')
    p = subprocess.Popen([sys.executable, '-m', 'pam_control.cli.fake_device', scenario,
                          '--link', link, '--stats', str(tmp_path / 'device.json'), *args],
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         stderr=(tmp_path / 'device.log').open('wb'), env=dds.env(),
                         start_new_session=True, text=True)
    line = p.stdout.readline()
    assert 'pam-fake-device:' in line, line + (tmp_path / 'device.log').read_text()
    return p, link


def stop_device(p: subprocess.Popen) -> dict:
    if p.poll() is None:
        p.terminate()
    p.communicate(timeout=30)
    return p.returncode


def test_lockstep_through_the_emulated_board_equals_the_offline_rig_run(tmp_path):
    # the board in step mode integrates one control period per SET_VOLTAGE with the offline
    # simulator's RK4 and counts the encoder; the driver turns the counts into x1 and x2 as the
    # offline run's encoder model does: the same floats, counts included
    dev, link = start_device(tmp_path, '--step')
    params = {'/**': {'scenario': 'rig_sin'},
              'valve_driver': {'node.mode': 'lockstep', 'node.duration': 4.0,
                               'node.port': link, 'node.lockstep_timeout': 10.0,
                               'node.wait_for_subscribers': 2,
                               'node.stats_file': str(tmp_path / 'stats.json')},
              'adaptive_controller': {'node.sync': 'lockstep', 'use_sim_time': True},
              'reference': {'use_sim_time': True}}
    col = dds.Collector(tmp_path, topics=['joint_states', 'valve_applied'])
    procs = [dds.start_node('adaptive_controller', params, tmp_path),
             dds.start_node('reference', params, tmp_path),
             dds.start_node('valve_driver', params, tmp_path)]
    try:
        assert procs[2].wait(timeout=300) == 0, dds.explain(tmp_path)
    finally:
        data = col.stop()
        dds.stop(*procs)
        assert stop_device(dev) == 0, (tmp_path / 'device.log').read_text()
    stats = json.loads((tmp_path / 'stats.json').read_text())
    assert stats['joint_states_published'] == 4001 and stats['commands_received'] == 4001, stats
    assert stats['lockstep_timeouts'] == 0 and stats['bad_frames'] == 0, stats
    board = json.loads((tmp_path / 'device.json').read_text())
    assert board['applied'] == 4001 and board['bad_frames'] == 0, board
    off = simulate(load_scenario('rig_sin', ['sim.duration=4.0'])).data
    t_off = np.round(off['t'] * 1e6).astype(np.int64)
    got = {int(round(r[1] * 1e6)): (r[2][0], r[3][0]) for r in data['joint_states']}
    k = np.isin(t_off, list(got))
    assert k.sum() >= 0.9 * len(t_off)
    x1 = np.array([got[t][0] for t in t_off[k]])
    np.testing.assert_array_equal(x1, off['x1_measured'][k])
    q = 2 * np.pi / 4096
    np.testing.assert_array_equal(np.round(x1 / q), np.round(off['x1_measured'][k] / q))
    np.testing.assert_allclose([got[t][1] for t in t_off[k]], off['x2_measured'][k], rtol=0,
                               atol=1e-9)


def check_driver(tmp_path, *extra: str) -> subprocess.CompletedProcess:
    # the default thresholds; up to 10 s for a joint to settle before the checks
    return subprocess.run([sys.executable, '-m', 'pam_control.cli.check_driver',
                           '--json', str(tmp_path / 'check.json'), '--timeout', '60',
                           '--settle', '10', *extra],
                          env=dds.env(), capture_output=True, text=True, timeout=240)


def verdicts(tmp_path) -> dict[str, str]:
    return {c['name']: c['verdict']
            for c in json.loads((tmp_path / 'check.json').read_text())['checks']}


def failed(tmp_path) -> set[str]:
    return {c['name'] for c in json.loads((tmp_path / 'check.json').read_text())['checks']
            if not c['ok']}


def passes_or_cannot_judge(r: subprocess.CompletedProcess, tmp_path) -> None:
    """A reference driver at 1 kHz with the default thresholds: every check passes, or (the
    suite's load on this 2-core machine) the checker says it was too slow to judge a timing
    check (exit 4), never that one failed; what needs no timing passes in any case."""
    assert r.returncode in (0, 4), r.stdout + r.stderr
    v = verdicts(tmp_path)
    assert 'FAIL' not in v.values() and 'SKIP' not in v.values(), v
    assert all(v[c] == 'PASS' for c in ('qos', 'old command', 'out of order', 'watchdog',
                                        'lifecycle')), v
    if r.returncode == 4:
        assert v['checker'] == 'INCONCLUSIVE' and 'too busy' in r.stdout, r.stdout
    else:
        assert '8 of 8 checks passed' in r.stdout and failed(tmp_path) == set()


# 500 Hz: the margins of a machine that runs the suite (at 1 kHz valve_driver's worst quiet run
# was 0.34 periods inside the delay limit: benchmarks/check_driver.py, docs/protocol.md)
RATE = 500.0


def test_check_driver_passes_plant_sim(tmp_path):
    params = {'plant_sim': {'scenario': 'case1_sin', 'node.publish_rate': RATE,
                            'node.physics_rate': 1000.0}}
    p = dds.start_node('plant_sim', params, tmp_path)
    try:
        r = check_driver(tmp_path, '--max-voltage', '0.3')
    finally:
        dds.stop(p)
    passes_or_cannot_judge(r, tmp_path)


def test_check_driver_passes_valve_driver_and_the_emulated_board(tmp_path):
    # rig_step: a constant load the joint settles under, at rest on its friction
    dev, link = start_device(tmp_path, scenario='rig_step')
    params = {'valve_driver': {'scenario': 'rig_step', 'node.port': link,
                               'node.publish_rate': RATE}}
    p = dds.start_node('valve_driver', params, tmp_path)
    try:
        r = check_driver(tmp_path, '--max-voltage', '0.5')
    finally:
        dds.stop(p)
        stop_device(dev)
    passes_or_cannot_judge(r, tmp_path)


def test_a_command_subscription_no_controller_reaches_is_one_failure(tmp_path):
    # seen: plant_sim with node.loop_qos reliable, which no best-effort command reaches, failed
    # qos, and applied, delay and watchdog too ("still the last command 0.0 V after 1.5 s",
    # though no command was ever applied): one cause, four failures. Now qos fails, and what
    # depends on a command reaching the driver is not judged
    params = {'plant_sim': {'scenario': 'case1_sin', 'node.publish_rate': RATE,
                            'node.loop_qos': 'reliable'}}
    p = dds.start_node('plant_sim', params, tmp_path)
    try:
        r = check_driver(tmp_path, '--max-voltage', '0.3')
    finally:
        dds.stop(p)
    assert r.returncode == 1, r.stdout + r.stderr
    v = verdicts(tmp_path)
    assert v['qos'] == 'FAIL' and 'reliable' in r.stdout, r.stdout
    assert {v[c] for c in ('applied', 'delay', 'old command', 'out of order', 'watchdog')} == \
        {'SKIP'}, v
    assert 'not judged: no command of the checker reached the driver (see qos)' in r.stdout


@pytest.mark.parametrize('publish_applied', [False, True], ids=['no-applied', 'applied'])
def test_check_driver_fails_a_broken_driver_naming_each_check(tmp_path, publish_applied):
    from pathlib import Path
    helper = Path(__file__).resolve().parents[1] / 'helpers' / 'broken_driver.py'
    p = subprocess.Popen([sys.executable, str(helper),
                          *(['--publish-applied'] if publish_applied else [])],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=dds.env(),
                         start_new_session=True, text=True)
    try:
        assert 'broken driver ready' in p.stdout.readline()
        r = check_driver(tmp_path, '--max-voltage', '0.5')
    finally:
        dds.stop(p)
    assert r.returncode == 1, r.stdout + r.stderr
    assert failed(tmp_path) == {'applied', 'delay', 'old command', 'out of order', 'watchdog'}
    assert 'not passed: applied, delay, old command, out of order, watchdog' in r.stdout
    v = verdicts(tmp_path)
    if publish_applied:      # seen applied, not only unverifiable
        assert 'a command 0.2 s old was applied' in r.stdout
        assert 'still the last command' in r.stdout
        assert v['old command'] == v['watchdog'] == 'FAIL', v
    else:                    # one cause, reported once: the rest is not judged
        assert v['applied'] == 'FAIL' and v['old command'] == v['watchdog'] == 'SKIP', v
        assert 'not judged: no valve_applied' in r.stdout


def test_check_driver_refuses_without_max_voltage_or_a_still_joint(tmp_path):
    r = subprocess.run([sys.executable, '-m', 'pam_control.cli.check_driver'], env=dds.env(),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 3 and '--max-voltage is missing' in r.stderr
    # plant_sim integrating from the start at the safe voltage: case1's plant drifts away
    params = {'plant_sim': {'scenario': 'case1_sin', 'node.publish_rate': 200.0,
                            'node.hold_until_command': False}}
    p = dds.start_node('plant_sim', params, tmp_path)
    try:
        time.sleep(1.0)             # what the test is about: the joint drifts for a second
        r = check_driver(tmp_path, '--max-voltage', '0.3')
    finally:
        dds.stop(p)
    assert r.returncode == 3, r.stdout + r.stderr
    assert 'refusing to run: the joint is not still' in r.stderr


def test_each_fault_over_dds_is_counted_and_the_loop_recovers(tmp_path):
    # the closed loop in wall mode at 200 Hz through the emulated board; each fault injected
    # in turn on the board's stdin; /diagnostics counts each, and the loop goes on (after the
    # disconnect: joint_states again, and commands applied again, without a restart)
    dev, link = start_device(tmp_path)
    params = {'/**': {'scenario': 'rig_sin'},
              'valve_driver': {'node.port': link, 'node.publish_rate': 200.0,
                               'node.reconnect_interval': 0.1,
                               'node.stats_file': str(tmp_path / 'stats.json')},
              'reference': {'node.start': 'now'}}
    col = dds.Collector(tmp_path, topics=['joint_states', 'diagnostics', 'valve_applied'])
    procs = [dds.start_node('valve_driver', params, tmp_path),
             dds.start_node('adaptive_controller', params, tmp_path),
             dds.start_node('reference', params, tmp_path)]
    marks = {}
    try:
        assert dds.wait_for(lambda: col.count('joint_states') > 400, 90), dds.explain(tmp_path)
        for kind in ('crc 20', 'drop 20', 'late 20', 'garbage 20', 'crc_in 20', 'reset',
                     'disconnect 0.5'):
            marks[kind.split()[0]] = time.monotonic()   # the collector's clock
            dev.stdin.write(kind + '\n')
            dev.stdin.flush()
            time.sleep(2.0)         # each fault in a 2 s window of its own
        # the loop after the last: 2 s of joint_states at 200 Hz
        n_last = col.count('joint_states')
        assert dds.wait_for(lambda: col.count('joint_states') >= n_last + 400, 90), \
            dds.explain(tmp_path)
        alive = [p.poll() is None for p in procs]
    finally:
        data = col.stop()
        dds.stop(*procs)
        stop_device(dev)
    assert all(alive), dds.explain(tmp_path)
    diags = [d for d in data['diagnostics'] if d[2] == '/valve_driver: valve board']
    last = diags[-1][5]
    assert int(last['bad_frames']) >= 20 and int(last['missed_replies']) >= 20, last
    assert int(last['stale_replies']) >= 10 and int(last['device_bad_frames']) >= 20, last
    assert last['device_resets'] == '1' and last['disconnects'] == '1', last
    assert last['reconnects'] == '1' and last['link'] == 'up', last
    # each fault's ERROR reaches /diagnostics, though the report after it may find it over
    assert any(d[3] == 2 and 'line down' in d[4] for d in diags), 'no ERROR at the cut'
    assert sum(d[3] == 2 and 'no valid reply' in d[4] for d in diags) >= 3
    # after the disconnect: joint states again within 1 s of the board's return (0.5 s)
    back = marks['disconnect'] + 0.5
    js = [r[0] for r in data['joint_states'] if r[0] > back]
    assert js and js[0] - back < 1.0, js[:3]
    # ... and the controller's commands applied again (the applied voltage moves)
    late = {round(r[2], 6) for r in data['valve_applied'] if r[0] > back + 1.0}
    assert len(late) > 10
    board = json.loads((tmp_path / 'device.json').read_text())
    assert board['disconnects'] == 1 and board['resets'] == 1
