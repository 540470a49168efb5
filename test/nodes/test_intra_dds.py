"""The composed loop's intra-process delivery over real DDS: the CDR writer gives what DDS
delivers, and an outside process sees the same graph and gets the same messages from the
composed process as from three separate ones, and what it publishes reaches the nodes."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap

import pytest

import dds

pytestmark = pytest.mark.dds

CDR_SCRIPT = textwrap.dedent("""
    import json, sys, time
    import numpy as np
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState
    from std_msgs.msg import Empty, Float64
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    from pam_control import cdr
    rclpy.init()
    a, b = rclpy.create_node('cdr_pub'), rclpy.create_node('cdr_sub')
    msgs = [JointState(name=['pam_joint'], position=[0.1], velocity=[0.2], effort=[0.3]),
            Float64(data=2.0), Empty(), Clock(),
            JointTrajectory(joint_names=['x', 'yy'], points=[
                JointTrajectoryPoint(positions=[1.0, 2.0], effort=[3.0])] * 3),
            DiagnosticArray(status=[DiagnosticStatus(level=b'\\x01', name='n', message='m',
                                                     values=[KeyValue(key='k', value='v')])]),
            Imu(orientation_covariance=np.arange(9.0))]
    got, pubs = {}, []
    for i, m in enumerate(msgs):
        b.create_subscription(type(m), f't{i}', lambda d, i=i: got.__setitem__(i, d), 10,
                              raw=True)
        pubs.append(a.create_publisher(type(m), f't{i}', 10))
    ex = rclpy.executors.SingleThreadedExecutor()
    ex.add_node(a)
    ex.add_node(b)
    end = time.monotonic() + 20
    while any(p.get_subscription_count() == 0 for p in pubs) and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    for p, m in zip(pubs, msgs):
        p.publish(m)
    while len(got) < len(msgs) and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    print(json.dumps({type(m).__name__: [got.get(i, b'').hex(), cdr.serialize(m).hex()]
                      for i, m in enumerate(msgs)}))
""")


def test_cdr_writes_what_dds_delivers():
    r = subprocess.run([sys.executable, '-c', CDR_SCRIPT], env=dds.env(), capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, dds.explain(r)
    out = json.loads(r.stdout.splitlines()[-1])
    for name, (delivered, ours) in out.items():
        assert delivered, f'{name}: nothing delivered'
        assert ours == delivered, name


PROBE = textwrap.dedent("""
    import json, sys, time
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    rclpy.init()
    n = rclpy.create_node('graph_probe')
    be = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
    js, cmd = [], []
    def ns(m):
        return m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
    n.create_subscription(JointState, '/joint_states', lambda m: js.append(ns(m)), be)
    n.create_subscription(JointState, '/valve_command_stamped', lambda m: cmd.append(ns(m)), be)
    order = [0]
    def on_diag(m):
        for st in m.status:
            if st.name.startswith('/plant_sim'):
                kv = {k.key: k.value for k in st.values}
                order[0] = int(kv.get('rejected_out_of_order', 0))
    n.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    stale = n.create_publisher(JointState, '/valve_command_stamped', 10)
    # the events executor: the default one took 330-400 us a sample, and on a loaded machine
    # the probe heard 648 of 3000 joint states (its own slowness, not the loop's)
    from rclpy.experimental import EventsExecutor
    ex = EventsExecutor()
    ex.add_node(n)
    end = time.monotonic() + 60
    want = {'/plant_sim', '/adaptive_controller', '/reference'}
    while time.monotonic() < end and not want <= set(n.get_fully_qualified_node_names()):
        ex.spin_once(timeout_sec=0.05)
    while time.monotonic() < end and len(js) < 200:    # the loop runs
        ex.spin_once(timeout_sec=0.05)
    js.clear(), cmd.clear()
    t = time.monotonic() + 3.0
    while time.monotonic() < t:
        ex.spin_once(timeout_sec=0.05)
    got = (list(js), list(cmd))
    # stamped at 0, older than any applied one: rejected as out of order, which a healthy loop
    # on one host never is (its own late commands are rejected as too old). Sent until the
    # plant's /diagnostics count 5 such rejections: a best-effort reader queue of 5 behind a
    # 1 kHz stream drops some of them (4 of 10 arrived once), so a fixed number proves nothing
    t = time.monotonic() + 60.0
    while time.monotonic() < t and order[0] < 5:
        stale.publish(JointState(name=['pam_joint'], effort=[0.3]))
        ex.spin_once(timeout_sec=0.02)
    graph = {}
    for topic in ('/joint_states', '/valve_applied', '/valve_command_stamped', '/reference',
                  '/controller_state', '/diagnostics', '/rosout', '/parameter_events'):
        def side(infos):
            return sorted([i.node_name, i.topic_type, int(i.qos_profile.reliability),
                           int(i.qos_profile.durability), int(i.qos_profile.history)]
                          for i in infos if i.node_name != 'graph_probe')
        graph[topic] = [side(n.get_publishers_info_by_topic(topic)),
                        side(n.get_subscriptions_info_by_topic(topic))]
    nodes = sorted(x for x in n.get_fully_qualified_node_names() if x != '/graph_probe')
    print(json.dumps({'js': got[0], 'cmd': got[1], 'graph': graph, 'nodes': nodes}))
""")


def observe(tmp, composed):
    """Start the wall-mode loop (composed, or three processes), let the probe watch it from
    outside, stop it; the probe's findings and the plant's statistics."""
    stats = tmp / f'stats_{composed}.json'
    params = {'scenario': 'physical_sin', 'node.stats_file': str(stats)}
    procs, logs = [], []
    try:
        if composed:
            f = tmp / 'loop.params.yaml'
            f.write_text(json.dumps({'/**': {'ros__parameters': params}}))
            log = tmp / 'loop.log'
            logs.append(log)
            procs.append(subprocess.Popen(
                [sys.executable, '-m', 'pam_control.nodes.loop', '--ros-args', '--params-file',
                 str(f)], env=dds.env(), stdout=log.open('wb'), stderr=subprocess.STDOUT,
                start_new_session=True))
        else:
            for name in ('adaptive_controller', 'reference', 'plant_sim'):
                procs.append(dds.start_node(name, {name: params}, tmp))
                logs.append(tmp / f'{name}.log')
        r = subprocess.run([sys.executable, '-c', PROBE], env=dds.env(), capture_output=True,
                           text=True, timeout=150)
        assert r.returncode == 0, dds.explain(r, *logs)
        for p in procs:
            p.send_signal(signal.SIGINT)
        for p in procs:
            assert p.wait(timeout=30) == 0, dds.explain(*logs)
    finally:
        for p in procs:
            dds.stop(p)
    return json.loads(r.stdout.splitlines()[-1]), json.loads(stats.read_text()), logs


def test_an_outside_process_sees_the_composed_loop_as_three_processes(tmp_path):
    seen = {}
    for composed in (False, True):
        probe, stats, logs = observe(tmp_path, composed)
        text = '\n'.join(f.read_text() for f in logs if f.exists())
        # 3 s at 1 kHz, through best effort on a loaded machine: a third at least (1468 of
        # 3000 seen on a busy host); a stream the probe cannot see gives none
        assert len(probe['js']) > 1000, (composed, len(probe['js']), text[-3000:])
        assert len(probe['cmd']) > 1000, (composed, len(probe['cmd']))
        # the commands answer joint states the probe saw too (the same stream: a stamp from
        # elsewhere would match none). The probe, a Python executor on a loaded machine, loses
        # some of each best-effort stream (89 % matched once): half is the margin
        js = set(probe['js'])
        assert sum(c in js for c in probe['cmd']) > 0.5 * len(probe['cmd'])
        # what the probe published reached the plant: rejected as out of order
        assert stats['rejected_out_of_order'] >= 5, stats
        assert stats['delivery'] == ('intra-process' if composed else 'dds'), stats
        seen[composed] = probe
        if composed:
            assert 'loop: intra-process delivery on' in text, text
    assert seen[True]['nodes'] == seen[False]['nodes']
    for topic, sides in seen[False]['graph'].items():
        assert seen[True]['graph'][topic] == sides, topic
    assert seen[True]['graph']['/joint_states'][0], 'no publisher of /joint_states seen'
