"""The controller plugged in the ros2_control way, over DDS: a multi-joint ``/joint_states``
from joint_state_broadcaster, commands to a forward_command_controller as
std_msgs/Float64MultiArray, no valve_applied (Δu of (14) from the command and the known u_M).
ros2_control is not installable here: test/helpers/ros2_control_standin.py stands in for the
two controllers (types, QoS, topic names, joint order), with plant_sim as the hardware."""

from __future__ import annotations

import json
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

pytestmark = pytest.mark.dds

HERE = Path(__file__).resolve().parents[1] / 'helpers'
JOINTS = 'shoulder,pam_joint,wrist'          # pam_joint in the middle: picked by name
PLANT_REMAPS = ['joint_states:=plant/joint_states', 'valve_command:=plant/valve_command']
CONTROLLER = {'node.command_output': 'forward_command_controller',
              'node.applied_input': 'command'}


def start_standin(tmp_path, lockstep: bool, wait_subscribers: int = 0) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, str(HERE / 'ros2_control_standin.py'), '--joints',
                          JOINTS, *(['--lockstep'] if lockstep else []),
                          '--wait-subscribers', str(wait_subscribers)],
                         stdout=subprocess.PIPE, stderr=(tmp_path / 'standin.log').open('wb'),
                         env=dds.env(), start_new_session=True, text=True)
    line = p.stdout.readline()
    assert 'standin ready' in line, line + (tmp_path / 'standin.log').read_text()
    return p


def standin_counts(p: subprocess.Popen) -> dict:
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
    out, _ = p.communicate(timeout=60)
    return json.loads(out.strip().splitlines()[-1])


def test_wall_mode_at_200_hz_through_the_ros2_control_topics(tmp_path):
    params = {'/**': {'scenario': 'physical_sin'},
              'plant_sim': {'node.publish_rate': 200.0, 'node.command_input': 'plain',
                            'node.stats_file': str(tmp_path / 'stats.json')},
              'adaptive_controller': CONTROLLER,
              'reference': {'node.start': 'now'}}     # no valve_command_stamped to start from
    col = dds.Collector(tmp_path, topics=['joint_states', 'controller_state',
                                          'valve_command_stamped'])
    standin = start_standin(tmp_path, lockstep=False)
    procs = [dds.start_node('adaptive_controller', params, tmp_path),
             dds.start_node('reference', params, tmp_path),
             dds.start_node('plant_sim', params, tmp_path, remaps=PLANT_REMAPS)]
    try:
        assert dds.wait_for(lambda: col.count('controller_state') > 2000, 90), \
            dds.explain(tmp_path)
        t0 = time.monotonic()
        # 10 s more of the loop at 200 Hz
        n0 = col.count('controller_state')
        assert dds.wait_for(lambda: col.count('controller_state') >= n0 + 2000
                            or any(p.poll() is not None for p in procs), 120), \
            dds.explain(tmp_path)
        alive = all(p.poll() is None for p in procs)
    finally:
        data = col.stop()
        dds.stop(*procs)
        counts = standin_counts(standin)
    assert alive, dds.explain(tmp_path)
    # the controller picked pam_joint out of three joints and commanded only through
    # /valve_controller/commands, one value per message
    js = data['joint_states']
    assert js and all(len(r[2]) == 3 for r in js)
    assert not data['valve_command_stamped']
    assert counts['bad_size'] == 0 and counts['non_finite'] == 0, counts
    stats = json.loads((tmp_path / 'stats.json').read_text())
    # the loop closed at the plant's rate: commands for >= 80 % of its samples (a loaded
    # machine loses some best-effort samples and stalls a process now and then)
    assert stats['commands_received'] >= 0.8 * stats['joint_states_published'], stats
    rx = np.array([r[0] for r in data['controller_state']])
    i = data['controller_state'][0][2].index('e')
    e = np.array([r[3][i] for r in data['controller_state']])
    late = rx > t0 + 4.0
    assert late.sum() > 0.5 * 200 * 6, late.sum()           # ~200 Hz over the last 6 s
    assert np.all(np.isfinite(e)) and np.sqrt(np.mean(e[late] ** 2)) < 0.05


def test_lockstep_through_the_ros2_control_topics_equals_the_offline_run(tmp_path):
    # plant_sim in lockstep advances on each plain command the stand-in forwards; the
    # controller takes u from its own command (applied_input: command), and so does the
    # offline run (sim.applied_input: command): the same floats
    params = {'/**': {'scenario': 'physical_sin'},
              'plant_sim': {'node.mode': 'lockstep', 'node.duration': 5.0,
                            'node.command_input': 'plain', 'node.lockstep_timeout': 10.0,
                            'node.stats_file': str(tmp_path / 'stats.json')},
              'adaptive_controller': {**CONTROLLER, 'node.sync': 'lockstep',
                                      'use_sim_time': True},
              'reference': {'use_sim_time': True}}
    # the plant's one subscriber is the stand-in, which subscribes once the controller and the
    # collector read its /joint_states (with wait_for_subscribers 2 the plant waited out its
    # 30 s startup_timeout: it has no second subscriber under plant/)
    col = dds.Collector(tmp_path, topics=['joint_states'])
    standin = start_standin(tmp_path, lockstep=True, wait_subscribers=2)
    procs = [dds.start_node('adaptive_controller', params, tmp_path),
             dds.start_node('reference', params, tmp_path),
             dds.start_node('plant_sim', params, tmp_path, remaps=PLANT_REMAPS)]
    try:
        assert procs[2].wait(timeout=300) == 0, dds.explain(tmp_path)
    finally:
        data = col.stop()
        dds.stop(*procs)
        counts = standin_counts(standin)
    assert 'peers not matched' not in (tmp_path / 'plant_sim.log').read_text()
    stats = json.loads((tmp_path / 'stats.json').read_text())
    assert stats['joint_states_published'] == 5001 and stats['commands_received'] == 5001, stats
    assert stats['lockstep_timeouts'] == 0
    assert counts['commands'] == 5001 and counts['bad_size'] == 0, counts
    off = simulate(load_scenario('physical_sin', ['sim.duration=5.0',
                                                  'sim.applied_input=command']))
    t_off = np.round(off['t'] * 1e6).astype(np.int64)
    got = {int(round(r[1] * 1e6)): r[2][1] for r in data['joint_states']}   # pam_joint: 2nd
    k = np.isin(t_off, list(got))
    assert k.sum() >= 0.9 * len(t_off)
    np.testing.assert_allclose([got[t] for t in t_off[k]], off['x1'][k], rtol=0, atol=1e-9)


def test_joint_states_without_the_controllers_joint_get_a_warn_and_no_command(tmp_path):
    # node.joint names a joint the broadcaster does not publish: every joint state is rejected
    # (WARN, throttled, counted on /diagnostics), no command is sent, and the hardware stays
    # at its safe voltage (plant_sim: waiting for a first command; later, its watchdog)
    params = {'/**': {'scenario': 'physical_sin'},
              'plant_sim': {'node.publish_rate': 200.0, 'node.command_input': 'plain',
                            'node.hold_until_command': False},
              'adaptive_controller': {**CONTROLLER, 'node.joint': 'elbow'},
              'reference': {'node.start': 'now'}}
    col = dds.Collector(tmp_path, topics=['diagnostics'])
    standin = start_standin(tmp_path, lockstep=False)
    procs = [dds.start_node('adaptive_controller', params, tmp_path),
             dds.start_node('reference', params, tmp_path),
             dds.start_node('plant_sim', params, tmp_path, remaps=PLANT_REMAPS)]
    try:
        # 8 reports, 8 s: the stand-in forwarded 155 joint states in the 3 s of 3 reports under
        # the suite's load (52 a second, of 200); 8 s gives the > 200 below twice over there
        assert dds.wait_for(lambda: col.count('diagnostics:/adaptive_controller') >= 8, 120)
        alive = all(p.poll() is None for p in procs)
    finally:
        data = col.stop()
        dds.stop(*procs)
        counts = standin_counts(standin)
    assert alive, dds.explain(tmp_path)
    assert counts['commands'] == 0 and counts['joint_states'] > 200, counts
    log = (tmp_path / 'adaptive_controller.log').read_text()
    assert "input not used: joint_states without 'elbow'" in log
    ctrl = [d for d in data['diagnostics'] if d[2] == '/adaptive_controller: loop']
    assert int(ctrl[-1][5]['rejected_inputs']) > 200 and ctrl[-1][3] == 1     # WARN
    assert 'applying the safe voltage 0.0 V until then' in \
        (tmp_path / 'plant_sim.log').read_text()


def test_check_driver_on_the_ros2_control_contract(tmp_path):
    # pam-check-driver --contract ros2_control against the stand-in of joint_state_broadcaster
    # and forward_command_controller: the rate of /joint_states (the joint picked by name) and
    # the commands' subscription pass; the checks that need stamps or an applied voltage are
    # not applicable, said so, and do not fail
    params = {'/**': {'scenario': 'physical_sin'},
              'plant_sim': {'node.publish_rate': 200.0, 'node.command_input': 'plain'}}
    standin = start_standin(tmp_path, lockstep=False)
    p = dds.start_node('plant_sim', params, tmp_path, remaps=PLANT_REMAPS)
    try:
        r = subprocess.run([sys.executable, '-m', 'pam_control.cli.check_driver',
                            '--max-voltage', '0.5', '--contract', 'ros2_control', '--timeout',
                            '60',
                            '--json', str(tmp_path / 'check.json')], env=dds.env(),
                           capture_output=True, text=True, timeout=240)
    finally:
        dds.stop(p)
        standin_counts(standin)
    assert r.returncode == 0, r.stdout + r.stderr
    assert '3 of 3 checks passed (5 not applicable to the ros2_control contract)' in r.stdout
    checks = {c['name']: c for c in json.loads((tmp_path / 'check.json').read_text())['checks']}
    assert checks['rate']['ok'] and 190 < checks['rate']['figures']['rate_hz'] < 210
    assert 'ros2_control_standin' in checks['qos']['detail']
    assert not checks['watchdog']['applicable']


def test_a_command_to_ros2_control_is_bounded_unless_asked_otherwise(tmp_path):
    # seen: forward_command_controller output with v_limit inf (case1_sin's default) and no
    # valve closing the loop sent -48.8 V; the hardware interface may pass any number on
    log = tmp_path / 'adaptive_controller.log'
    p = dds.start_node('adaptive_controller', {'/**': {'scenario': 'case1_sin'},
                                               'adaptive_controller': CONTROLLER}, tmp_path)
    try:
        rc = p.wait(timeout=60)
    finally:
        dds.stop(p)
    text = log.read_text()
    assert rc == 2 and 'configuration error: controller.v_limit' in text, text
    assert '0.75 V' in text and 'node.unbounded_command' in text and 'Traceback' not in text
    # physical_sin bounds it (10 V); setting it to inf at run time is refused with the reason,
    # and asked for at start (node.unbounded_command) an unbounded one runs
    p = dds.start_node('adaptive_controller', {'/**': {'scenario': 'physical_sin'},
                                               'adaptive_controller': CONTROLLER}, tmp_path)
    try:
        r = subprocess.run([sys.executable, str(HERE / 'set_param.py'), 'adaptive_controller',
                            'controller.v_limit', '.inf'], env=dds.env(), capture_output=True,
                           text=True, timeout=120)
        assert r.returncode == 0, r.stdout + r.stderr
        out = json.loads(r.stdout.splitlines()[-1])
        assert out['successful'] is False and 'unbounded' in out['reason'], out
        r = subprocess.run([sys.executable, str(HERE / 'set_param.py'), 'adaptive_controller',
                            'controller.v_limit', '8.0'], env=dds.env(), capture_output=True,
                           text=True, timeout=120)
        assert json.loads(r.stdout.splitlines()[-1])['successful'] is True, r.stdout
    finally:
        dds.stop(p)
    (tmp_path / 'asked').mkdir()
    p = dds.start_node('adaptive_controller', {'/**': {'scenario': 'case1_sin'},
                                               'adaptive_controller': {
                                                   **CONTROLLER, 'node.unbounded_command': True}},
                       tmp_path / 'asked')
    try:
        assert dds.wait_for(lambda: 'armed' in (tmp_path / 'asked' / 'adaptive_controller.log')
                            .read_text(), 60), dds.explain(tmp_path / 'asked')
        assert p.poll() is None
    finally:
        dds.stop(p)
