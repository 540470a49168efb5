"""Recording, replay and reports over real DDS: real processes, real topics."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from pam_control.bag_io import loop_series, read_bag
from pam_control.core.config.scenario import load_scenario
from pam_control.core.sim.simulator import simulate

import dds

pytestmark = [pytest.mark.dds, pytest.mark.xdist_group('lockstep_bag')]
LOOP = ('joint_states', 'controller_state', 'valve_command', 'valve_applied', 'reference',
        '/clock')


@pytest.fixture(scope='module')
def lockstep_bag(tmp_path_factory):
    """One recorded lockstep run of case1_sin, 12 s (pam-run --record), on a domain of its own."""
    dds.new_domain()
    tmp = tmp_path_factory.mktemp('rec')
    r = subprocess.run([sys.executable, '-m', 'pam_control.cli.run', 'case1_sin',
                        '--duration', '12', '--record', '--set', 'node.lockstep_timeout=10.0',
                        '--out', str(tmp / 'run')],
                       env=dds.env(), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, dds.explain(r, tmp / 'run')
    return tmp / 'run'


def test_round_trip_counts_and_order(lockstep_bag):
    info, msgs = read_bag(lockstep_bag / 'bag')
    stats = json.loads((lockstep_bag / 'loop_stats.json').read_text())
    assert info.recovered is None
    # stored fully qualified, as rosbag2 stores them
    assert set(info.topics) >= {'/' + t.lstrip('/') for t in LOOP}
    assert all(t.startswith('/') for t in info.topics)
    assert info.counts['/joint_states'] == stats['joint_states_published'] == 12001
    assert info.counts['/valve_command'] == stats['commands_received'] == 12001
    assert info.counts['/controller_state'] == 1201          # 10 steps per message
    assert len(loop_series(msgs)['t']) == 12001
    assert info.counts['/valve_applied'] == 12002          # one per step, plus the last period
    for topic in LOOP:
        t = [m.t_ns for m in msgs if m.topic == '/' + topic.lstrip('/')]
        assert t == sorted(t), topic
    stamps = [m.msg.header.stamp.sec * 10**9 + m.msg.header.stamp.nanosec
              for m in msgs if m.topic == '/joint_states']
    assert stamps == [k * 1_000_000 for k in range(12001)]
    meta = (lockstep_bag / 'bag' / 'metadata.yaml').read_text()
    assert 'version: 9' in meta and 'storage_identifier: mcap' in meta
    assert meta.count('offered_qos_profiles') >= len(LOOP) and 'depth: 1000' in meta


def test_independent_reader(lockstep_bag):
    mcap = next((lockstep_bag / 'bag').glob('*.mcap'))
    code = f"""
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
n, x = 0, []
with open({str(mcap)!r}, "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for _, ch, _, msg in reader.iter_decoded_messages(topics=["/joint_states"]):
        n += 1
        x.append(msg.position[0])
print(n, repr(x[-1]))
"""
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    n, last = out.stdout.split()
    _, msgs = read_bag(lockstep_bag / 'bag', ['joint_states'])
    assert int(n) == 12001 and float(last) == msgs[-1].msg.position[0]


def test_lockstep_bag_gives_the_offline_metrics(lockstep_bag, tmp_path):
    r = subprocess.run([sys.executable, '-m', 'pam_control.cli.report',
                        str(lockstep_bag / 'bag'), '--out', str(tmp_path / 'rep')],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, dds.explain(r, tmp_path)
    m = json.loads((tmp_path / 'rep' / 'metrics.json').read_text())
    # the full simulator, what lockstep is compared with
    off = simulate(load_scenario('case1_sin', ['sim.duration=12.0']), engine='pure').metrics
    for key in ('rms_error', 'max_abs_error', 'saturation_fraction', 'total_variation_u',
                'settling_time', 'samples'):
        assert m[key] == pytest.approx(off[key], rel=1e-9, abs=1e-12), key
    assert set(off) - {'engine'} <= set(m)      # which path ran: the simulator's, not a bag's
    assert {'fig_tracking.png', 'fig_u_v.png', 'fig_r1_r2.png'} <= {
        p.name for p in (tmp_path / 'rep').iterdir()}


def test_replay_keeps_the_timing(lockstep_bag, tmp_path):
    # the bag's time is sim time at 1 ms per step; replayed at rate 0.5 the messages must go out
    # 2 ms apart: each within 1 ms (median) and 5 ms (95 %) of its due time, by the replay's own
    # clock (it says so at the end), and no drift as heard: the intervals the collector heard
    # span their schedule to within 0.1 s (3000 of them span 6 s; at the wrong rate they would
    # span 3 s or 12 s). The intervals heard, one by one, measure the collector's scheduling as
    # much as the replay's: their median was 1.76 ms off under a two-worker suite, 0.69 ms once
    col = dds.Collector(tmp_path)
    try:
        r = subprocess.run([sys.executable, '-m', 'pam_control.nodes.replay',
                            str(lockstep_bag / 'bag'), '--topics', 'valve_command',
                            '--rate', '0.5', '--start', '9.0', '--wait-subscribers', '1'],
                           env=dds.env(), capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, dds.explain(r, tmp_path)
    finally:
        data = col.stop()
    _, msgs = read_bag(lockstep_bag / 'bag', ['valve_command'])
    # --start counts from the first message replayed (the recorder's clock stamped the first
    # command a few sim ms into the run)
    want = [m.msg.data for m in msgs if m.t_ns >= msgs[0].t_ns + 9_000_000_000]
    # from 9 s after the first command to the end of the bag: one command a ms, give or take a
    # few. The bag's time is the recorder's receive time on its sim clock, which follows /clock
    # a few steps behind now and then (the first command stamped at 0 to 14 ms seen, and the
    # window 3002 to 2988 commands long with it), and DDS orders nothing across writers
    # (3016 commands in a 2996 ms window under a loaded clean clone, 2026-12-22: the recorder's
    # clock 20 ms behind at one end; 50 keeps the check about the count, thousands off at a
    # wrong rate, and clear of the recorder's lag)
    span_ms = (msgs[-1].t_ns - msgs[0].t_ns) * 1e-6 - 9000.0
    assert abs(len(want) - (span_ms + 1)) <= 50, (len(want), span_ms)
    # playback starts at --start: the replay published exactly the bag's messages from there
    assert f'replayed {len(want)} messages' in r.stderr, r.stderr
    # the values are the bag's, in its order: the collector's subscription is best effort and
    # may miss a sample, never reorder. Its head may be missed: --wait-subscribers sees the
    # replay's side of the match, and the collector's side may come
    # later: 20 samples (40 ms) were missed so on the CI host once, 887 (1.8 s) another time.
    # The timing is measured on what was heard: at least the last 2 s, at most 1 % lost
    got = [c[2] for c in data['valve_command']]
    it = iter(want)
    assert all(any(g == w for w in it) for g in got), "not the bag's values in its order"
    i0 = want.index(got[0])
    assert i0 < len(want) - 1000, f'the first {i0} samples from --start were not heard'
    t = np.array([c[0] for c in data['valve_command']])
    assert len(t) >= 0.99 * (len(want) - i0)
    late = re.search(r'late by p50 ([0-9.]+) ms, p95 ([0-9.]+) ms', r.stderr)
    assert late and float(late.group(1)) < 1.0 and float(late.group(2)) < 5.0, r.stderr
    assert abs((t[-1] - t[0]) - 0.002 * (len(want) - 1 - i0)) < 0.1


def test_replay_drives_the_controller_open_loop(lockstep_bag, tmp_path):
    # a recorded plant (joint_states, valve_applied, reference) re-drives a fresh controller;
    # with the same code and inputs it commands what the recorded one did. No --clock: a
    # lockstep controller on sim time sets its clock from each joint state's stamp and has no
    # /clock subscription, so --wait-subscribers waited its whole 30 s for one (it says so now)
    # The collector hears valve_command only, so that --wait-subscribers 1 waits for the
    # controller on the replayed topics: a collector on them too satisfied the wait alone, and
    # a controller slow to start on a loaded machine missed the first 0.6 s of the bag (CI).
    # It hears reliably (the lockstep controller's writer is reliable): a best-effort reader
    # lost 142 of 12001 under load, and the count below measured the collector, not the loop
    col = dds.Collector(tmp_path, topics=['valve_command'], reliable=True)
    ctrl = dds.start_node('adaptive_controller', {'adaptive_controller': {
        'scenario': 'case1_sin', 'use_sim_time': True, 'node.sync': 'lockstep'}}, tmp_path)
    try:
        # the collector matched to the controller, which the replay's wait for a subscriber
        # on its own topics cannot see
        assert dds.wait_for(lambda: col.count('matched:valve_command') >= 1
                            or ctrl.poll() is not None, 60), dds.explain(tmp_path)
        # the first 3 s of the bag (3000 steps): what the comparison below needs
        r = subprocess.run([sys.executable, '-m', 'pam_control.nodes.replay',
                            str(lockstep_bag / 'bag'), '--topics', 'joint_states',
                            'valve_applied', 'reference', '--rate', '0.5',
                            '--duration', '3', '--wait-subscribers', '1',
                            '--remap', 'valve_command:=recorded_valve_command'],
                           env=dds.env(), capture_output=True, text=True, timeout=200)
        assert r.returncode == 0, dds.explain(r, tmp_path)
        assert 'still fewer' not in r.stderr, r.stderr
    finally:
        data = col.stop()
        dds.stop(ctrl)
    _, played = read_bag(lockstep_bag / 'bag', ['joint_states', 'valve_applied', 'reference'])
    t_end = min(m.t_ns for m in played) + 3_000_000_000
    _, msgs = read_bag(lockstep_bag / 'bag', ['valve_command'])
    rec = [m.msg.data for m in msgs if m.t_ns < t_end]
    new = [c[2] for c in data['valve_command']]
    # a step for each step replayed; a loss is said by the controller, never silent. Under the
    # suite's load the wall-clock replay into the controller lost inputs twice: 142 commands
    # (a best-effort collector, since reliable) and 353 (joint states the controller never
    # stepped on: it logged "input gap: joint_states stamps 0.354 s apart")
    log = (tmp_path / 'adaptive_controller.log').read_text()
    lost = len(rec) - len(new)
    assert lost <= 0.01 * len(rec) or 'input gap' in log or 'input not used' in log, \
        (lost, log[-3000:])
    assert lost <= 0.05 * len(rec), (lost, log[-3000:])
    # the collector's best-effort subscription may miss the first commands, right after it
    # matched the controller: the comparison starts where it first heard one
    k = int(np.argmin(np.abs(np.asarray(rec[:100]) - new[0])))
    assert abs(rec[k] - new[0]) < 1e-9, (new[0], rec[:5])
    assert np.allclose(new[:1000], rec[k:k + 1000], atol=1e-9)


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_the_recorder_flushes_on_signals(tmp_path, sig):
    params = {'/**': {'scenario': 'physical_sin'}, 'plant_sim': {'node.publish_rate': 500.0},
              'recorder': {'output': str(tmp_path / 'bag')}}
    col = dds.Collector(tmp_path, topics=['joint_states'])
    procs = [dds.start_node(n, params, tmp_path) for n in
             ('recorder', 'adaptive_controller', 'reference', 'plant_sim')]
    try:
        # 5 s of the loop at 500 Hz, heard outside the recorder too
        assert dds.wait_for(lambda: col.count('joint_states') >= 2500
                            or any(p.poll() is not None for p in procs), 120), \
            dds.explain(tmp_path)
        col.stop()
        t_kill = time.monotonic()
        procs[0].send_signal(sig)
        rc = procs[0].wait(timeout=30)
        took = time.monotonic() - t_kill         # while the loop still runs at 500 Hz
    finally:
        col.stop()
        dds.stop(*procs)
    info, msgs = read_bag(tmp_path / 'bag')
    n = info.count('joint_states')
    if sig == signal.SIGKILL:
        assert info.recovered is not None                  # said clearly
        # at most the last second lost: >= (recording time - 1 s) at 500 Hz, with margin for
        # discovery at the start
        assert n >= 500 * 2
    else:
        assert rc == 0 and info.recovered is None, dds.explain(tmp_path)
        assert n >= 500 * 3
        # it drains for at most 0.5 s, then closes (1 s is the design figure; the margin is
        # for a loaded 2-core machine, where the close itself may wait for a core)
        assert took < 3.0, took
    assert t_kill > 0


def test_the_recorder_stores_the_names_it_subscribed_to(tmp_path):
    # a namespaced, remapped recorder stores what it really subscribed to, fully qualified
    p = subprocess.Popen([sys.executable, '-m', 'pam_control.nodes.recorder', '--ros-args',
                          '-r', '__ns:=/rig', '-r', 'valve_command:=/driver/command',
                          '-p', f'output:={tmp_path / "bag"}'], env=dds.env(),
                         stdout=(tmp_path / 'recorder.log').open('wb'),
                         stderr=subprocess.STDOUT, start_new_session=True)
    try:
        assert dds.wait_for(lambda: 'recording' in (tmp_path / 'recorder.log').read_text(), 60)
        p.send_signal(signal.SIGINT)
        assert p.wait(timeout=30) == 0, dds.explain(tmp_path)
    finally:
        dds.stop(p)
    info, _ = read_bag(tmp_path / 'bag')
    assert sorted(info.topics) == ['/clock', '/diagnostics', '/driver/command',
                                   '/rig/controller_state', '/rig/joint_states',
                                   '/rig/reference', '/rig/valve_applied',
                                   '/rig/valve_applied_stamped', '/rig/valve_command_stamped']


def _recorder_params(tmp_path, **hold):
    return {'/**': {'scenario': 'physical_sin'}, 'plant_sim': {'node.publish_rate': 200.0},
            'recorder': {'output': str(tmp_path / 'bag'), 'hold': 'joint_states', **hold}}


def test_the_recorder_holds_a_topic_until_the_others_are_matched(tmp_path):
    # the CI host (2026-12-20): pam-run --record's recorder matched the controller 0.9 s after
    # the plant had started the lockstep loop, and the bag lacked the first 882 commands. With
    # hold, joint_states (which the lockstep plant waits for) is subscribed to only once the
    # others are matched: here no joint state enters the bag before the controller exists
    params = _recorder_params(tmp_path, hold_until=['controller_state'], hold_timeout=120.0)
    col = dds.Collector(tmp_path, topics=['joint_states'])
    log = tmp_path / 'recorder.log'
    procs = [dds.start_node(n, params, tmp_path) for n in ('recorder', 'plant_sim')]
    try:
        assert dds.wait_for(lambda: 'recording' in log.read_text(), 60), dds.explain(tmp_path)
        # the plant publishes (400 samples heard: 2 s) and the recorder does not take them
        assert dds.wait_for(lambda: col.count('joint_states') >= 400, 60), dds.explain(tmp_path)
        assert 'subscribed' not in log.read_text(), dds.explain(tmp_path)
        t_controller = time.time_ns()
        procs.append(dds.start_node('adaptive_controller', params, tmp_path))
        assert dds.wait_for(lambda: 'every other topic is matched' in log.read_text(), 60), \
            dds.explain(tmp_path)
        # 5 s more (1000 samples heard) for the 100 asked of the bag: room for the plant's side
        # of the new match to come seconds late, as a match's other side did on the CI host
        n0 = col.count('joint_states')
        assert dds.wait_for(lambda: col.count('joint_states') >= n0 + 1000, 60)
        procs[0].send_signal(signal.SIGINT)
        assert procs[0].wait(timeout=30) == 0, dds.explain(tmp_path)
    finally:
        col.stop()
        dds.stop(*procs)
    # (the controller, without a reference, publishes no state: its publisher is what counts)
    info, msgs = read_bag(tmp_path / 'bag', ['joint_states'])
    js = [m.t_ns for m in msgs]
    assert len(js) >= 100, info.counts
    assert js[0] > t_controller, (js[0] - t_controller) * 1e-9


def test_the_recorder_subscribes_at_hold_timeout_and_says_what_is_unmatched(tmp_path):
    # no reference runs: at hold_timeout joint_states is subscribed to all the same (losing
    # nothing more), with a warning that names the topic not matched
    params = _recorder_params(tmp_path, hold_until=['reference'], hold_timeout=2.0)
    log = tmp_path / 'recorder.log'
    col = dds.Collector(tmp_path, topics=['joint_states'])
    procs = [dds.start_node(n, params, tmp_path) for n in ('recorder', 'plant_sim')]
    try:
        assert dds.wait_for(lambda: 'hold_timeout' in log.read_text(), 60), dds.explain(tmp_path)
        text = log.read_text()
        assert 'WARN' in text and '/reference (0 of 1)' in text, text
        # then 5 s of the plant publishing (1000 samples heard), not a fixed sleep
        n0 = col.count('joint_states')
        assert dds.wait_for(lambda: col.count('joint_states') >= n0 + 1000, 60)
        procs[0].send_signal(signal.SIGINT)
        assert procs[0].wait(timeout=30) == 0, dds.explain(tmp_path)
    finally:
        col.stop()
        dds.stop(*procs)
    info, _ = read_bag(tmp_path / 'bag', ['joint_states'])
    assert info.count('joint_states') > 0, info.counts


@pytest.mark.parametrize('hold, why', [
    ({'hold': 'jointstates'}, "hold: 'jointstates' is not one of topics"),
    ({'hold_until': ['reference']}, 'hold_until: given without hold'),
    ({'hold': 'joint_states', 'hold_until': ['joint_states']}, 'must be among topics'),
    ({'hold': 'joint_states', 'hold_timeout': 0.0}, 'hold_timeout: must be > 0 s'),
    ({'custom_data': 'not json'}, 'custom_data: must be a JSON object'),
    ({'qos': 'bogus'}, "qos: 'bogus' is not one of auto, reliable, best_effort")])
def test_the_recorder_refuses_a_hold_it_cannot_keep(tmp_path, hold, why):
    params = {'recorder': {'output': str(tmp_path / 'bag'), **hold}}
    p = dds.start_node('recorder', params, tmp_path)
    try:
        rc = p.wait(timeout=60)
    finally:
        dds.stop(p)
    text = (tmp_path / 'recorder.log').read_text()
    assert rc != 0 and why in text and 'Traceback' not in text, text
    assert not (tmp_path / 'bag').exists()


def test_composed_recording_holds_every_step(tmp_path):
    # the recorder inside the composed process: every sample and every step in the bag (the
    # controller's last partial batch too: the loop's nodes close before the recorder drains),
    # equal to the offline run
    r = subprocess.run([sys.executable, '-m', 'pam_control.cli.run', 'case1_sin',
                        '--duration', '6', '--composed', '--record',
                        '--set', 'node.lockstep_timeout=10.0', '--out', str(tmp_path / 'run')],
                       env=dds.env(), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, dds.explain(r, tmp_path / 'run')
    info, msgs = read_bag(tmp_path / 'run' / 'bag')
    assert info.counts['/joint_states'] == info.counts['/valve_command'] == 6001
    series = loop_series(msgs)
    assert len(series['t']) == 6001
    off = simulate(load_scenario('case1_sin', ['sim.duration=6.0']), engine='pure')
    np.testing.assert_allclose(series['x1'], off['x1'], rtol=0, atol=1e-9)
    np.testing.assert_allclose(series['v'], off['v'], rtol=0, atol=1e-9)


def test_the_recorder_stores_the_qos_its_matched_publishers_offer(tmp_path):
    # seen: a recorder started before the loop looked publishers up before discovery and
    # stored /controller_state and /diagnostics as best effort, so replay (and ros2 bag play)
    # offered best effort and a default reliable subscriber got "incompatible QoS"
    from rosbags.highlevel import AnyReader
    params = {'/**': {'scenario': 'physical_sin'}, 'plant_sim': {'node.publish_rate': 200.0},
              'recorder': {'output': str(tmp_path / 'bag')}}
    col = dds.Collector(tmp_path, topics=['controller_state', 'diagnostics'])
    procs = [dds.start_node('recorder', params, tmp_path)]
    try:
        assert dds.wait_for(lambda: 'recording' in (tmp_path / 'recorder.log').read_text(), 60)
        procs += [dds.start_node(n, params, tmp_path)
                  for n in ('adaptive_controller', 'reference', 'plant_sim')]
        # the loop publishes both reliable topics (2 s of controller_state at 200 Hz, two
        # reports of the controller), heard outside the recorder too
        assert dds.wait_for(lambda: col.count('controller_state') >= 400
                            and col.count('diagnostics:/adaptive_controller') >= 2, 120), \
            dds.explain(tmp_path)
        col.stop()
        procs[0].send_signal(signal.SIGINT)
        assert procs[0].wait(timeout=30) == 0, dds.explain(tmp_path)
    finally:
        col.stop()
        dds.stop(*procs)
    with AnyReader([tmp_path / 'bag']) as reader:
        offered = {c.topic: c.ext.offered_qos_profiles[0].reliability.name
                   for c in reader.connections}
    assert offered['/controller_state'] == 'RELIABLE', offered
    assert offered['/diagnostics'] == 'RELIABLE', offered
    assert offered['/joint_states'] == 'BEST_EFFORT', offered    # control QoS in wall mode
