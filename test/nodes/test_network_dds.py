"""The loop's contract for a plant and a controller that a network separates: commands that
carry their age, a watchdog fed only by commands it accepts, bumpless recovery after an input
gap, and diagnostics that count what happened. Over real DDS, real processes.

A gap is made by stopping a process (SIGSTOP, SIGCONT): what a cut link looks like to the other
side, without network namespaces (test_netns_dds.py puts the two on two network hosts).
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import dds

pytestmark = pytest.mark.dds


def test_old_commands_are_rejected_and_do_not_feed_the_watchdog(tmp_path):
    # plant_sim alone; a sender publishes 3 V commands stamped 1 s in the past for 5 s, then
    # 1 s of fresh ones: the old ones are never applied (the valve stays at the safe 0 V), each
    # is counted, and the fresh ones are applied
    params = {'/**': {'scenario': 'physical_sin'},
              'plant_sim': {'node.publish_rate': 200.0,
                            'node.stats_file': str(tmp_path / 'stats.json')}}
    col = dds.Collector(tmp_path, topics=['valve_applied', 'diagnostics'])
    plant = dds.start_node('plant_sim', params, tmp_path)
    try:
        r = subprocess.run([sys.executable, str(dds.HERE / 'old_commands.py'), '5', '1.0', '3.0'],
                           env=dds.env(), capture_output=True, text=True, timeout=120)
        assert 'sent' in r.stdout, r.stdout + r.stderr
        n_old = int(r.stdout.split()[1])
        # the 0.5 s of watchdog after the last fresh one, and 1 s more: 1.5 s at 200 Hz
        n_end = col.count('valve_applied')
        assert dds.wait_for(lambda: col.count('valve_applied') >= n_end + 300, 60), \
            dds.explain(tmp_path)
    finally:
        data = col.stop()
        dds.stop(plant)
    stats = json.loads((tmp_path / 'stats.json').read_text())
    assert stats['rejected_stale'] >= 0.9 * n_old, (stats, n_old)
    applied = [a[2] for a in data['valve_applied']]
    assert applied and set(applied) <= {0.0, 3.0}
    # applied for the 1 s of fresh ones and the 0.5 s of watchdog after them (1.5 s at 200 Hz),
    # never for the 5 s of old ones (1000 samples more)
    n_on = applied.count(3.0)
    assert 100 < n_on < 400, n_on
    plant_diag = [d for d in data['diagnostics'] if d[2].startswith('/plant_sim')]
    # every report of the old phase counts its rejections (before the first accepted command
    # the level stays OK, "waiting"; the WARN of the report that straddles the first fresh one
    # depends on where the 1 Hz report falls: under 10 % rejected when it falls late, seen
    # once in three suite runs). 5 s of them: 3 s gave the collector a single such report
    # (2026-12-17, twice in a day on a loaded host)
    assert sum(int(d[5]['rejected_commands_window']) > 0 for d in plant_diag) >= 2, plant_diag
    assert max(int(d[5]['rejected_stale']) for d in plant_diag) >= 0.5 * n_old


def _series(collected, name):
    recs = collected['controller_state']
    i = recs[0][2].index(name)
    return np.array([r[1] for r in recs]), np.array([r[3][i] for r in recs])


@pytest.mark.parametrize('stopped', ['adaptive_controller', 'plant_sim'])
def test_bumpless_recovery_after_a_3_s_gap(tmp_path, stopped):
    # the wall loop on physical_sin at 200 Hz; at 6 s one side is stopped for 3 s. Controller
    # stopped: the plant's watchdog applies the safe voltage meanwhile, the joint moves on.
    # Plant stopped: the controller sees no joint_states, and says so while it lasts. Either
    # way the controller resumes without integrating across the gap: |r2| and |v| after it stay
    # within 2x their envelope before it, the loop commands again within 1 s, nothing is NaN.
    params = {'/**': {'scenario': 'physical_sin'},
              'plant_sim': {'node.publish_rate': 200.0,
                            'node.stats_file': str(tmp_path / 'stats.json')}}
    col = dds.Collector(tmp_path, topics=['controller_state', 'diagnostics', 'valve_applied',
                                          'joint_states'])
    names = ('adaptive_controller', 'reference', 'plant_sim')
    # a stopped controller may not hear /reference again over Fast DDS's shared memory
    # (docs/networking.md, the known problem, open): 2 of 7 rounds under load; once in 4
    # clean-clone suites on 2026-12-22 (no /reference for 120 s) and once in 4 on 2026-12-25
    # (for 1.8 s after SIGCONT, the 1 s bound below). The nodes run
    # on UDPv4, the workaround the page gives (9 of 9 rounds), so that this test is about the
    # controller's recovery; the problem itself is not fixed by it
    udp = {'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'} if stopped == 'adaptive_controller' else {}
    procs = dict(zip(names, (dds.start_node(n, params, tmp_path, extra_env=udp)
                             for n in names)))
    try:
        # 6 s of the loop at 200 Hz before the gap
        assert dds.wait_for(lambda: col.count('controller_state') >= 1200
                            or any(p.poll() is not None for p in procs.values()), 120), \
            dds.explain(tmp_path)
        procs[stopped].send_signal(signal.SIGSTOP)
        time.sleep(3.0)                     # what the test is about: a gap of 3 s
        procs[stopped].send_signal(signal.SIGCONT)
        t_back = time.monotonic()
        # 4 s of the loop after it, and two of each node's reports
        n_back = col.count('controller_state')
        d_back = (col.count('diagnostics:/adaptive_controller'),
                  col.count('diagnostics:/plant_sim'))
        assert dds.wait_for(lambda: col.count('controller_state') >= n_back + 800
                            and col.count('diagnostics:/adaptive_controller') >= d_back[0] + 2
                            and col.count('diagnostics:/plant_sim') >= d_back[1] + 2
                            or any(p.poll() is not None for p in procs.values()), 120), \
            dds.explain(tmp_path)
        alive = all(p.poll() is None for p in procs.values())
    finally:
        data = col.stop()
        dds.stop(*procs.values())
    assert alive, dds.explain(tmp_path)
    t, r2 = _series(data, 'r2')
    _, v = _series(data, 'v_cmd')
    assert np.all(np.isfinite(r2)) and np.all(np.isfinite(v))
    rx = np.array([r[0] for r in data['controller_state']])
    gaps = np.diff(t)
    k = int(np.argmax(gaps))
    assert gaps[k] > 2.0, gaps[k]                           # the gap is in the record
    before = slice(max(0, k - 600), k + 1)                 # 3 s before it, at 200 Hz
    after = slice(k + 1, k + 1 + 400)                      # 2 s after it
    # physical_sin never saturates, so its baseline r2 is ~0: the floor of 0.05 rad/s keeps the
    # test about the kick it guards against (|r2| of 2-10 without bumpless recovery)
    assert np.max(np.abs(r2[after])) <= 2.0 * max(np.max(np.abs(r2[before])), 0.05), (
        np.max(np.abs(r2[after])), np.max(np.abs(r2[before])))
    assert np.max(np.abs(v[after])) <= 2.0 * np.max(np.abs(v[before])), (
        np.max(np.abs(v[after])), np.max(np.abs(v[before])))
    # commanding again within 1 s of the gap's end (controller_state is batched: 10 steps).
    # The gap ends for the controller when its inputs are back: once in a clean-clone suite
    # (2026-12-25, on UDPv4) the plant published nothing for 2.0 s from the controller's
    # SIGCONT on (the collector heard no joint_states either, and the plant's watchdog said
    # "commands are back" only then): an open problem of the plant's side (docs/networking.md),
    # bounded here at 5 s, not the controller's recovery, which is timed from there
    js = np.array([r[0] for r in data['joint_states']])
    inputs_back = js[js > t_back][0]
    assert inputs_back - t_back < 5.0, inputs_back - t_back
    assert rx[k + 1] - max(t_back, inputs_back) < 1.0 + 0.1, (rx[k + 1] - t_back,
                                                              inputs_back - t_back)
    log = (tmp_path / 'adaptive_controller.log').read_text()
    assert 'input gap' in log and 'resuming with r1, r2' in log
    ctrl = [d for d in data['diagnostics'] if d[2].startswith('/adaptive_controller')]
    assert max(int(d[5]['input_gaps']) for d in ctrl) >= 1
    plant = [d for d in data['diagnostics'] if d[2].startswith('/plant_sim')]
    if stopped == 'adaptive_controller':
        assert max(int(d[5]['watchdog_trips']) for d in plant) >= 1
        assert any(d[3] == 1 and 'watchdog' in d[4] for d in plant)
    stats = json.loads((tmp_path / 'stats.json').read_text())
    assert stats['loop_delay_p50_ms'] is not None and stats['loop_delay_p50_ms'] < 50.0
    assert math.isfinite(stats['loop_delay_max_ms'])


@pytest.mark.parametrize('content', ['{"d1_hat": -150.5, "d2_hat": -3.25, "D_hat": 0.5}',
                                     '{"d1_hat": NaN}', 'not json'])
def test_warm_start_from_saved_estimates(tmp_path, content):
    state = tmp_path / 'estimates.json'
    state.write_text(content)
    params = {'/**': {'scenario': 'physical_sin'},
              'adaptive_controller': {'node.state_file': str(state), 'node.warm_start': True}}
    col = dds.Collector(tmp_path, topics=['diagnostics'])
    ctrl = dds.start_node('adaptive_controller', params, tmp_path)
    try:
        assert dds.wait_for(lambda: 'adaptive_controller: b0' in
                            (tmp_path / 'adaptive_controller.log').read_text(), 60)
        # two reports received, not a time: on a loaded CI host 3 s after the start gave the
        # collector none (discovery had not matched yet)
        dds.wait_for(lambda: col.count('diagnostics:/adaptive_controller') >= 2, 60)
        alive = ctrl.poll() is None
    finally:
        data = col.stop()
        dds.stop(ctrl)
    assert alive, dds.explain(tmp_path)
    log = (tmp_path / 'adaptive_controller.log').read_text()
    diag = [d for d in data['diagnostics'] if d[2].startswith('/adaptive_controller')]
    assert diag, dds.explain(tmp_path)
    if content.startswith('{"d1_hat": -150.5'):
        assert 'warm start from' in log
        assert float(diag[-1][5]['d1_hat']) == -150.5 and float(diag[-1][5]['D_hat']) == 0.5
    else:
        assert 'not a valid state file' in log and 'Traceback' not in log
        assert float(diag[-1][5]['d1_hat']) != -150.5      # controller.initial
    assert state.read_text() == content        # never stepped: the file is left as it was
