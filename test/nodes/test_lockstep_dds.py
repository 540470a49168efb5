"""Lockstep over DDS: the loop of separate processes, composed, and composed through DDS,
equals the offline simulator to 1e-9; it starts when a late reference matches."""

from __future__ import annotations

import json
import subprocess
import time

import numpy as np
import pytest

from pam_control.bag_io import loop_series, read_bag
from pam_control.core.config.scenario import load_scenario
from pam_control.core.sim.simulator import simulate

import dds
from loops import pam_run

pytestmark = pytest.mark.dds


#: rig_sin runs with the observer on (controller.observer, the model pam-identify fits there)
OBSERVER = ['controller.observer.kind=kalman', 'controller.observer.d1=-265.0',
            'controller.observer.d2=-6.4', 'controller.observer.valve_tau=0.039',
            'controller.observer.valve_delay=0.008', 'controller.observer.accel_noise=100.0']


@pytest.mark.parametrize('scenario, composed', [
    ('case1_sin', []), ('case1_sin', ['--composed']), ('physical_sin', ['--composed']),
    ('physical_sin', ['--composed', '--dds-delivery']), ('rig_sin', ['--composed'])],
    ids=['separate', 'composed', 'physical_composed', 'physical_composed_dds',
         'rig_composed_observer'])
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
    # PlantLoop, which plant_sim and the simulator share: the same floats again; and the
    # controller's observer (ControllerLoop's, in both) estimates x2 from them the same way.
    rig = scenario.startswith('rig')
    sets = OBSERVER if rig else []
    r = pam_run(tmp_path, scenario, '--duration', '12', '--record',
                '--set', 'node.lockstep_timeout=10.0', *composed,
                *[a for kv in sets for a in ('--set', kv)])
    assert r.returncode == 0, dds.explain(r, tmp_path / 'run')
    stats = json.loads((tmp_path / 'run' / 'loop_stats.json').read_text())
    assert stats['delivery'] == ('intra-process' if composed[-1:] == ['--composed'] else 'dds')
    assert stats['joint_states_published'] == 12001 and stats['commands_received'] == 12001
    assert stats['lockstep_timeouts'] == 0 and stats['ignored_commands'] == 0
    info, msgs = read_bag(tmp_path / 'run' / 'bag')
    assert info.recovered is None
    assert info.counts['/joint_states'] == 12001, info.counts
    rec = loop_series(msgs)
    off = simulate(load_scenario(scenario, ['sim.duration=12.0', *sets]), engine='pure')
    t = rec['t']
    assert len(t) == 12001
    k = np.rint(t * 1000).astype(int)
    np.testing.assert_array_equal(k, np.arange(12001))
    np.testing.assert_allclose(t, off['t'], rtol=0, atol=1e-9)
    if rig:     # the encoder's x1, as the controller measured it offline (e = y1 - y_r)
        np.testing.assert_allclose(rec['x1'], off['e'] + off['y_r'], rtol=0, atol=1e-9)
    else:
        np.testing.assert_allclose(rec['x1'], off['x1'], rtol=0, atol=1e-9)
        np.testing.assert_allclose(rec['x2'], off['x2'], rtol=0, atol=1e-9)
    for name in ('v', 'v_cmd', 'e'):
        np.testing.assert_allclose(rec[name], off[name], rtol=0, atol=1e-9, err_msg=name)
    tail = k >= 10000
    assert float(np.sqrt(np.mean(rec['e'][tail] ** 2))) < (0.06 if rig else 0.03)  # test_simulator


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
