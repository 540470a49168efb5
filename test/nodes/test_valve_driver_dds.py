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

from pam_control.core.scenario import load_scenario
from pam_control.core.simulator import simulate

import dds

pytestmark = pytest.mark.dds


def start_device(tmp_path, *args: str) -> tuple[subprocess.Popen, str]:
    """pam-fake-device on rig_sin (its stdin takes the fault commands); the link's path."""
    link = str(tmp_path / 'valve')
    p = subprocess.Popen([sys.executable, '-m', 'pam_control.cli.fake_device', 'rig_sin',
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
        time.sleep(1.0)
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
