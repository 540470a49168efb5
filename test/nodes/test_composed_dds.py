"""The composed executable ``loop`` (the three nodes in one process) over DDS: it stops on SIGINT,
ends when a callback raises, reports per sim second in lockstep, and the recoverable region's
margin and actions on /diagnostics."""

from __future__ import annotations

import json
import math
import signal

import numpy as np
import pytest


import dds
from loops import loop_process, pam_run, series

pytestmark = pytest.mark.dds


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


def test_composed_lockstep_plant_reports_diagnostics_every_sim_second(tmp_path):
    # seen: with mode:=lockstep composed:=true, plant_sim's status came once in 15 s (its
    # sim-time timer starved on the events executor); now both nodes report per sim second
    col = dds.Collector(tmp_path, topics=['diagnostics', 'joint_states'])
    proc, log = loop_process(tmp_path, '-p', 'node.mode:=lockstep', '-p', 'node.duration:=16.0',
                             '-p', 'node.wait_for_subscribers:=2')
    try:
        assert proc.wait(timeout=180) == 0, dds.explain(log)
    finally:
        dds.stop(proc)
    data = col.stop()
    by_node = {n: sorted(d[1] for d in data['diagnostics'] if d[2].startswith(f'/{n}'))
               for n in ('plant_sim', 'adaptive_controller', 'reference')}
    # 16 whole sim seconds: one report each, the reference's too (seen: 2 reports in 80 s of
    # sim time, its wall timer starved). What the collector heard of them, a second of sim time
    # apart: it may hear the first ones only once its /diagnostics subscription has matched,
    # after the loop started (seen under three suite workers: the last 3 of 8 s), so 16 s and
    # at least 6 heard (a starved timer gives 1 or 2)
    for n, stamps in by_node.items():
        assert len(stamps) >= 6, (n, stamps, dds.explain(log))
        gaps = np.diff(stamps)
        assert np.all(np.abs(gaps - 1.0) < 0.05), (n, stamps)
    # every status on the one clock of the run, sim time (seen: plant_sim in wall time,
    # 1797727499.8, beside the controller's 31.0)
    stamps = [d[1] for d in data['diagnostics']]
    assert all(0.0 < s <= 17.0 for s in stamps), sorted(stamps)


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
    # joint_states: the collector is one of the two subscribers the plant waits for (without it
    # the loop waited its 30 s startup_timeout, and started with the collector perhaps late)
    col = dds.Collector(tmp_path, topics=['valve_command', 'diagnostics', 'controller_state',
                                          'joint_states'])
    try:
        r = pam_run(tmp_path, 'case1_exp', '--duration', '4', '--composed',
                    '--set', 'node.wait_for_subscribers=2', '--set', 'node.lockstep_timeout=10.0',
                    *extra)
        assert r.returncode == 0, dds.explain(r, tmp_path / 'run')
    finally:
        data = col.stop()
    assert 'peers not matched' not in (tmp_path / 'run' / 'loop.log').read_text()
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
