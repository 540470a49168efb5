"""Bring-up from data over DDS, in lockstep: excite -> bag -> pam-identify -> the closed loop
configured from the identified file, on both muscles; the excitation's limits; the end-stop
latch of the controller node.

Lockstep runs are deterministic, so the targets hold on a loaded machine; the timeouts are wide.
The excitations run composed (`pam-run --excite --composed`: one process, a third of the CPU
time of separate ones, 8 s against 27 for the physical muscle's), and so do the closed loops
from the identified file: lockstep, the two are the same floats (test_lockstep_dds compares
both with the offline run; here the composed excitation's bag is checked against the separate
one's, step for step). On the muscles the step from the identified file runs offline (pam-sim:
the same loop objects; the file's loading over DDS is the sine's); on the rig both run over DDS.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest
import yaml

from pam_control.bag_io import read_bag
from pam_control.core.base import stamp_ns
from pam_control.core.plant.model import derived_coefficients
from pam_control.core.config.scenario import load_scenario

import dds

pytestmark = pytest.mark.dds


def pam_run(out, *args, timeout=400):
    return subprocess.run([sys.executable, '-m', 'pam_control.cli.run', *args, '--out',
                           str(out)], env=dds.env(), capture_output=True, text=True,
                          timeout=timeout)


def identify(bag, out, report, *more):
    # --no-spread: the spread's refits are pam-identify's own business, tested offline
    # (test_spread.py); here the bag and the loop over DDS are
    return subprocess.run([sys.executable, '-m', 'pam_control.cli.identify', str(bag), '--out',
                           str(out), '--report', str(report), '--no-spread', *more],
                          capture_output=True, text=True, timeout=600)


@pytest.mark.parametrize('muscle', ['physical', 'dmsp10'])
def test_bring_up_from_data_over_dds_on_both_muscles(tmp_path, muscle):
    sin, step = f'{muscle}_sin', f'{muscle}_step'
    r = pam_run(tmp_path / 'excite', sin, '--excite', '--record', '--set',
                'excitation.duration=20.0', '--set', 'node.lockstep_timeout=10.0',
                '--composed')
    assert r.returncode == 0, dds.explain(r, tmp_path / 'excite')
    assert 'experiment complete' in (tmp_path / 'excite' / 'loop.log').read_text()
    ident = tmp_path / 'identified.yaml'
    r = identify(tmp_path / 'excite' / 'bag', ident, tmp_path / 'fit')
    assert r.returncode == 0, r.stdout + r.stderr
    fit = json.loads((tmp_path / 'fit' / 'fit.json').read_text())
    true = derived_coefficients(load_scenario(sin).plant.physical)
    assert abs(fit['fit']['b0'] / true.b0 - 1.0) < 0.15, (fit['fit']['b0'], true.b0)
    params = yaml.safe_load(ident.read_text())['/**/adaptive_controller']['ros__parameters']
    out = tmp_path / sin
    r = pam_run(out, sin, '--params-file', str(ident), '--report', '--composed', '--set',
                'node.lockstep_timeout=10.0')
    assert r.returncode == 0, dds.explain(r, out)
    log = (out / 'loop.log').read_text()
    # the controller runs on the identified b0, not the plant's
    b0 = float(re.search(r'b0 = ([0-9.eE+-]+),', log).group(1))
    assert b0 == pytest.approx(params['controller.b0'], rel=1e-5)
    assert abs(b0 / true.b0 - 1.0) > 1e-4
    m = json.loads((out / 'report' / 'metrics.json').read_text())
    assert m['bounded'] and m['rms_error'] <= 0.02, m
    r = subprocess.run([sys.executable, '-m', 'pam_control.cli.sim', step, '--params-file',
                        str(ident), '--no-plots', '--out', str(tmp_path / step)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    m = json.loads((tmp_path / step / 'metrics.json').read_text())
    # no latch: the controller node's latch_timeout (1 s) of pinned time, the offline rule
    assert m['bounded'] and m['saturation_fraction'] < 0.2, m
    assert m['longest_pinned_s'] < 1.0, m


def test_the_excitation_node_stops_at_its_position_limit(tmp_path):
    col = dds.Collector(tmp_path, topics=['joint_states', 'valve_command', 'diagnostics'])
    try:
        r = pam_run(tmp_path / 'run', 'physical_sin', '--excite', '--duration', '6', '--set',
                    'excitation.position_limit=0.05', '--set', 'excitation.safe_voltage=0.25',
                    '--set', 'excitation.duration=5.0', '--set', 'node.wait_for_subscribers=2',
                    '--set', 'node.lockstep_timeout=10.0')
        assert r.returncode == 0, dds.explain(r, tmp_path / 'run')
    finally:
        data = col.stop()
    log = (tmp_path / 'run' / 'excitation.log').read_text()
    assert 'experiment stopped' in log and 'position_limit' in log, log
    diag = [d for d in data['diagnostics'] if d[2].startswith('/excitation')]
    assert any(d[3] == 2 and 'position_limit' in d[4] for d in diag), diag
    # the collector is best effort, outside the loop: on a loaded machine it may miss some
    cmds = [c[2] for c in data['valve_command']]
    assert len(cmds) > 500 and all(c == 0.25 for c in cmds[-300:])
    assert max(abs(c - 0.25) for c in cmds) <= 1.0 + 1e-9     # never beyond its amplitude


@pytest.mark.parametrize('action', ['report', 'safe_voltage'])
def test_the_controller_reports_an_end_stop_latch(tmp_path, action):
    # a reference beyond the end stop (+-1.25 rad): the joint pins there with the valve
    # saturated; after node.latch_timeout the controller says so, and acts per latch_action.
    # The joint limits (+-1.125 rad by default) would clamp the reference before it got there:
    # they are set beyond the stop, as a rig with wrong limits would have them
    col = dds.Collector(tmp_path, topics=['joint_states', 'valve_command', 'diagnostics'])
    try:
        r = pam_run(tmp_path / 'run', 'physical_step', '--duration', '6', '--composed', '--set',
                    'reference.final=1.4', '--set', 'node.position_limits=[-2.0, 2.0]',
                    '--set', 'node.latch_timeout=1.0', '--set',
                    f'node.latch_action={action}', '--set', 'node.wait_for_subscribers=2',
                    '--set', 'node.lockstep_timeout=10.0')
        assert r.returncode == 0, dds.explain(r, tmp_path / 'run')
    finally:
        data = col.stop()
    log = (tmp_path / 'run' / 'loop.log').read_text()
    assert 'end-stop latch: the joint has been still' in log, log[-3000:]
    ctrl = [d for d in data['diagnostics'] if d[2].startswith('/adaptive_controller')]
    assert any(d[3] == 2 and 'end-stop latch' in d[4] for d in ctrl), ctrl
    assert max(int(d[5]['latch_events']) for d in ctrl) >= 1
    cmds = [c[2] for c in data['valve_command']]
    if action == 'safe_voltage':
        assert 'diverged: end-stop latch' in log
        assert len(cmds) > 500 and all(c == 0.0 for c in cmds[-300:])
    else:
        assert 'still controlling' in log
        # saturated toward the stop, as before
        assert len(cmds) > 500 and all(c > 4.9 for c in cmds[-300:])


def test_bring_up_from_data_over_dds_on_the_rig(tmp_path):
    # the real-rig issue's chain over DDS, in lockstep: rig_sin's excitation (valve lag and
    # delay, deadband, hysteresis, dry friction, a 4096-count encoder) -> bag -> pam-identify
    # --valve --friction --hysteresis -> rig_sin and rig_step from the identified file
    r = pam_run(tmp_path / 'excite', 'rig_sin', '--excite', '--record', '--composed', '--set',
                'node.lockstep_timeout=10.0', timeout=900)
    assert r.returncode == 0, dds.explain(r, tmp_path / 'excite')
    ident = tmp_path / 'identified.yaml'
    r = identify(tmp_path / 'excite' / 'bag', ident, tmp_path / 'fit', '--valve', '--friction',
                 '--hysteresis')
    assert r.returncode == 0, r.stdout + r.stderr
    fit = json.loads((tmp_path / 'fit' / 'fit.json').read_text())['fit']
    # the targets: tau within 25 %, the delay within 25 % (more than a period here); measured
    # 39.2 ms and 7.9 ms, the same as offline (lockstep)
    assert abs(fit['tau'] / 0.04 - 1.0) < 0.25 and abs(fit['valve_delay'] - 0.0075) < 0.0019, fit
    params = yaml.safe_load(ident.read_text())['/**/adaptive_controller']['ros__parameters']
    assert params['controller.compensation.coulomb'] > 0.0
    for name, rms_max in (('rig_sin', 0.022), ('rig_step', 0.01)):
        out = tmp_path / name
        r = pam_run(out, name, '--params-file', str(ident), '--report', '--composed', '--set',
                    'node.lockstep_timeout=10.0', timeout=900)
        assert r.returncode == 0, dds.explain(r, out)
        m = json.loads((out / 'report' / 'metrics.json').read_text())
        # measured 0.0050 and 0.0015 rad (targets 0.02 and 0.01), no limit cycle, no latch
        assert m['bounded'] and m['rms_error'] <= rms_max, m
        assert m['saturation_fraction'] < 0.05 and m['limit_cycle'] is False, m
        assert 'end-stop latch' not in (out / 'loop.log').read_text()


def test_the_composed_excitation_records_what_separate_processes_record(tmp_path):
    # the same experiment in lockstep, as separate processes and composed: the same bag, step
    # for step (what lets the bring-up tests above record composed)
    got = {}
    for name, extra in (('separate', []), ('composed', ['--composed'])):
        r = pam_run(tmp_path / name, 'physical_sin', '--excite', '--record', '--duration', '4',
                    '--set', 'excitation.duration=3.0', '--set', 'node.lockstep_timeout=10.0',
                    *extra)
        assert r.returncode == 0, dds.explain(r, tmp_path / name)
        info, msgs = read_bag(tmp_path / name / 'bag', ['joint_states', 'valve_command'])
        assert info.recovered is None
        js = [(stamp_ns(m.msg.header.stamp), m.msg.position[0], m.msg.velocity[0])
              for m in msgs if m.topic.lstrip('/') == 'joint_states']
        cmd = [m.msg.data for m in msgs if m.topic.lstrip('/') == 'valve_command']
        got[name] = (js, cmd)
    (js_s, cmd_s), (js_c, cmd_c) = got['separate'], got['composed']
    assert len(js_s) == len(js_c) == 4001 and len(cmd_s) == len(cmd_c) >= 3000
    assert js_s == js_c and cmd_s == cmd_c          # the same floats
    assert max(abs(c) for c in cmd_c) > 0.5         # it excited the joint
