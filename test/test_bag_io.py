"""Bags without DDS: round trip, an independent reader, and bad bags get clear errors."""

import subprocess
import sys

import pytest

from pam_control.bag_io import BagError, BagWriter, QosSpec, _typestore, read_bag


def _write_bag(path, n=500, storage='mcap', close=True):
    ts = _typestore()
    Float64 = ts.types['std_msgs/msg/Float64']
    JointState = ts.types['sensor_msgs/msg/JointState']
    Header = ts.types['std_msgs/msg/Header']
    Time = ts.types['builtin_interfaces/msg/Time']
    import numpy as np
    w = BagWriter(path, storage, {'scenario': 'case1_sin'})
    w.add_topic('valve_command', 'std_msgs/msg/Float64', QosSpec())
    w.add_topic('joint_states', 'sensor_msgs/msg/JointState', QosSpec(reliable=False))
    for k in range(n):
        t = k * 1_000_000
        w.write('valve_command', t, ts.serialize_cdr(Float64(data=0.001 * k),
                                                    'std_msgs/msg/Float64'))
        js = JointState(header=Header(stamp=Time(sec=0, nanosec=t), frame_id=''),
                        name=['pam_joint'], position=np.array([0.5 * k]),
                        velocity=np.array([1.0]), effort=np.array([0.0]))
        w.write('joint_states', t + 1, ts.serialize_cdr(js, 'sensor_msgs/msg/JointState'))
        if k % 100 == 99:
            w.flush()
    if close:
        w.close()
    return w


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_round_trip(tmp_path, storage):
    _write_bag(tmp_path / 'b', storage=storage)
    info, msgs = read_bag(tmp_path / 'b')
    assert info.counts == {'valve_command': 500, 'joint_states': 500}
    assert info.custom_data == {'scenario': 'case1_sin'}
    assert [m.t_ns for m in msgs] == sorted(m.t_ns for m in msgs)
    cmds = [m.msg.data for m in msgs if m.topic == 'valve_command']
    assert cmds == [0.001 * k for k in range(500)]
    meta = (tmp_path / 'b' / 'metadata.yaml').read_text()
    assert 'version: 9' in meta and 'offered_qos_profiles' in meta and 'best_effort' in meta
    assert ('storage_identifier: mcap' in meta) == (storage == 'mcap')


def test_an_independent_reader_decodes_the_same_bag(tmp_path):
    # mcap + mcap-ros2-support share no code with rosbags
    _write_bag(tmp_path / 'b')
    code = f"""
import sys
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
counts, cmds = {{}}, []
with open({str(next((tmp_path / "b").glob("*.mcap")))!r}, "rb") as f:
    for schema, channel, message, msg in make_reader(
            f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        if channel.topic == "valve_command":
            cmds.append(msg.data)
        else:
            assert list(msg.name) == ["pam_joint"]
print(counts["valve_command"], counts["joint_states"], sum(cmds))
"""
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    n1, n2, total = out.stdout.split()
    assert (int(n1), int(n2)) == (500, 500)
    assert abs(float(total) - sum(0.001 * k for k in range(500))) < 1e-9


def test_a_bag_never_closed_is_recovered_up_to_the_last_flush(tmp_path):
    w = _write_bag(tmp_path / 'b', n=450, close=False)     # flushed at 100, 200, 300, 400
    del w                                                   # as if SIGKILLed: no close()
    info, msgs = read_bag(tmp_path / 'b')
    assert info.recovered and 'metadata.yaml' in info.recovered
    assert 400 <= info.counts['valve_command'] <= 450


def test_a_truncated_file_is_read_to_the_cut_or_refused_clearly(tmp_path):
    _write_bag(tmp_path / 'b', n=500)
    f = next((tmp_path / 'b').glob('*.mcap'))
    data = f.read_bytes()
    (tmp_path / 'b' / 'metadata.yaml').unlink()
    f.write_bytes(data[: len(data) // 2])
    info, msgs = read_bag(tmp_path / 'b')
    assert info.recovered and 0 < len(msgs) < 1000


def test_bad_bags_get_clear_errors(tmp_path):
    with pytest.raises(BagError, match='no such bag'):
        read_bag(tmp_path / 'missing')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagError, match='empty directory'):
        read_bag(tmp_path / 'empty')
    (tmp_path / 'foreign').mkdir()
    (tmp_path / 'foreign' / 'notes.txt').write_text('hello')
    with pytest.raises(BagError, match='not a rosbag2 bag'):
        read_bag(tmp_path / 'foreign')
    (tmp_path / 'fake').mkdir()
    (tmp_path / 'fake' / 'x.mcap').write_bytes(b'this is not mcap at all' * 10)
    with pytest.raises(BagError, match='not readable as MCAP'):
        read_bag(tmp_path / 'fake')
    (tmp_path / 'badmeta').mkdir()
    (tmp_path / 'badmeta' / 'metadata.yaml').write_text('rosbag2_bagfile_information: 3\n')
    with pytest.raises(BagError, match='cannot read the bag'):
        read_bag(tmp_path / 'badmeta')
    with pytest.raises(BagError, match='never overwritten'):
        BagWriter(tmp_path / 'empty')


def test_replay_plays_a_window_and_refuses_bad_options_clearly(tmp_path, capsys):
    from pam_control.nodes import replay
    _write_bag(tmp_path / 'bag', n=500)            # 0.5 s: a message each 1 ms (and 1 ns)
    msgs, _ = replay.read_raw(tmp_path / 'bag', ['valve_command'])
    assert len(replay.window(msgs, 0.0, None)) == 500
    w = replay.window(msgs, 0.1, 0.2)               # [100 ms, 300 ms)
    assert [m[2] for m in w] == [k * 1_000_000 for k in range(100, 300)]
    for bad in (['--rate', '0'], ['--start', '-1'], ['--start', 'nan'], ['--duration', '0'],
                ['--duration', 'inf']):
        with pytest.raises(SystemExit) as e:
            replay.main([str(tmp_path / 'bag'), *bad])
        assert e.value.code == 2 and 'must be' in capsys.readouterr().err, bad
    assert replay.main([str(tmp_path / 'bag'), '--start', '1.0']) == 2
    assert 'no messages from --start 1.0 s' in capsys.readouterr().err


def test_pam_report_on_a_bad_bag_exits_2_with_a_message(tmp_path):
    (tmp_path / 'empty').mkdir()
    r = subprocess.run([sys.executable, '-m', 'pam_control.cli.report', str(tmp_path / 'empty'),
                        '--out', str(tmp_path / 'o')], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and 'empty directory' in r.stderr and 'Traceback' not in r.stderr
    _write_bag(tmp_path / 'nostate')
    r = subprocess.run([sys.executable, '-m', 'pam_control.cli.report',
                        str(tmp_path / 'nostate'), '--out', str(tmp_path / 'o')],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and 'controller_state' in r.stderr


def test_pam_report_begins_where_every_topic_has_data(tmp_path):
    # seen once: a recorder started into a running loop got controller_state from 0 s but
    # joint_states and the reference from 2.21 s (best-effort writers matched late), and the
    # report had NaN x1 and y_r for the 2155 rows before; it now covers the span where every
    # topic has data, and says so. Here joint_states from 1 s, the reference from 1.2 s
    import numpy as np
    from pam_control.core.control.controller import SIGNAL_NAMES
    ts = _typestore()
    JT = ts.types['trajectory_msgs/msg/JointTrajectory']
    JTP = ts.types['trajectory_msgs/msg/JointTrajectoryPoint']
    JointState = ts.types['sensor_msgs/msg/JointState']
    Header = ts.types['std_msgs/msg/Header']
    Time = ts.types['builtin_interfaces/msg/Time']
    Duration = ts.types['builtin_interfaces/msg/Duration']
    w = BagWriter(tmp_path / 'late', 'mcap', {'scenario': 'case1_sin'})
    w.add_topic('controller_state', 'trajectory_msgs/msg/JointTrajectory', QosSpec())
    w.add_topic('joint_states', 'sensor_msgs/msg/JointState', QosSpec(reliable=False))
    w.add_topic('reference', 'trajectory_msgs/msg/JointTrajectory', QosSpec(reliable=False))
    e = SIGNAL_NAMES.index('e')
    for b in range(300):                                  # 3 s of 1 ms steps, 10 a message
        t0 = b * 10_000_000
        pts = []
        for i in range(10):
            vals = np.zeros(len(SIGNAL_NAMES))
            vals[e] = 0.01
            pts.append(JTP(positions=vals, velocities=np.array([]), accelerations=np.array([]),
                           effort=np.array([]), time_from_start=Duration(sec=0,
                                                                          nanosec=i * 1_000_000)))
        msg = JT(header=Header(stamp=Time(sec=0, nanosec=t0), frame_id=''),
                 joint_names=list(SIGNAL_NAMES), points=pts)
        w.write('controller_state', t0,
                ts.serialize_cdr(msg, 'trajectory_msgs/msg/JointTrajectory'))
        if t0 >= 1_200_000_000:                           # the reference matched at 1.2 s
            ref = JT(header=Header(stamp=Time(sec=t0 // 1_000_000_000,
                                              nanosec=t0 % 1_000_000_000), frame_id=''),
                     joint_names=['pam_joint'], points=[
                         JTP(positions=np.array([0.19]), velocities=np.array([0.0]),
                             accelerations=np.array([0.0]), effort=np.array([]),
                             time_from_start=Duration(sec=0, nanosec=i * 1_000_000))
                         for i in range(12)])
            w.write('reference', t0 + 2,
                    ts.serialize_cdr(ref, 'trajectory_msgs/msg/JointTrajectory'))
        for i in range(10):
            k = b * 10 + i
            if k < 1000:                                  # joint_states matched at 1 s
                continue
            t = k * 1_000_000
            js = JointState(header=Header(stamp=Time(sec=t // 1_000_000_000,
                                                     nanosec=t % 1_000_000_000), frame_id=''),
                            name=['pam_joint'], position=np.array([0.2]),
                            velocity=np.array([0.0]), effort=np.array([0.0]))
            w.write('joint_states', t + 1, ts.serialize_cdr(js, 'sensor_msgs/msg/JointState'))
    w.close()
    r = subprocess.run([sys.executable, '-m', 'pam_control.cli.report', str(tmp_path / 'late'),
                        '--no-plots', '--out', str(tmp_path / 'rep')], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert 'recorded from 1.200 s to 2.999 s' in r.stderr and '1200 steps left out' in r.stderr
    text = (tmp_path / 'rep' / 'timeseries.csv').read_text()
    assert 'nan' not in text.lower() and len(text.splitlines()) == 1801


def test_stored_counts_are_the_metadata_of_a_closed_bag(tmp_path):
    from pam_control.bag_io import stored_counts
    _write_bag(tmp_path / 'b', n=50)
    assert stored_counts(tmp_path / 'b') == {'valve_command': 50, 'joint_states': 50}
    _write_bag(tmp_path / 'open', n=50, close=False)
    with pytest.raises(BagError, match='not a closed rosbag2 bag'):
        stored_counts(tmp_path / 'open')


def test_pam_run_names_what_its_bag_lacks_of_the_run(tmp_path):
    # the plant's loop_stats.json against the bag: the warning a late recorder gets
    import json
    from pam_control.cli.run import bag_shortfall
    _write_bag(tmp_path / 'b', n=50)
    stats = tmp_path / 'loop_stats.json'
    stats.write_text(json.dumps({'joint_states_published': 50, 'commands_received': 50}))
    assert bag_shortfall(tmp_path / 'b', stats) == ''
    stats.write_text(json.dumps({'joint_states_published': 52, 'commands_received': 60}))
    assert bag_shortfall(tmp_path / 'b', stats) == '2 of 52 joint states and 10 of 60 commands'
    assert bag_shortfall(tmp_path / 'missing', stats) == ''        # said elsewhere
