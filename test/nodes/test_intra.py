"""Intra-process delivery (pam_control.nodes.common.intra) and the CDR writer (pam_control.cdr),
without DDS: the queue's semantics on stand-in nodes, and the bytes against rosbags' reader.
What DDS itself delivers, and the composed loop over DDS, are in test_intra_dds.py."""

from __future__ import annotations

import sys
import threading

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Empty, Float64, String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pam_control import cdr
from pam_control.nodes.common import intra

TS = get_typestore(Stores.ROS2_JAZZY)


def loop_messages():
    return [
        JointState(name=['pam_joint', 'é'], position=[0.25], velocity=[-1.5, 2.0], effort=[]),
        Float64(data=-0.75), Empty(), String(data='abc'), Clock(),
        JointTrajectory(joint_names=['x', 'yy'], points=[
            JointTrajectoryPoint(positions=[1.0, 2.0], accelerations=[3.0]),
            JointTrajectoryPoint(velocities=[4.0])]),
        DiagnosticArray(status=[DiagnosticStatus(level=b'\x02', name='n', message='hello',
                                                 values=[KeyValue(key='k', value='vv')])]),
        Imu(orientation_covariance=np.arange(9.0))]


@pytest.mark.parametrize('msg', loop_messages(), ids=lambda m: type(m).__name__)
def test_cdr_is_read_back_by_rosbags_and_rclpy(msg):
    # rosbags is strict about the size (rclpy's serialize_message fails it here); rclpy reads
    # back the same message; the bytes are the same every time (no stray padding)
    data = cdr.serialize(msg)
    assert data == cdr.serialize(msg)
    typename = type(msg).__module__.split('.')[0] + '/msg/' + type(msg).__name__
    back = TS.deserialize_cdr(data, typename)
    assert deserialize_message(data, type(msg)) == msg
    if isinstance(msg, JointState):
        assert list(back.name) == ['pam_joint', 'é'] and list(back.velocity) == [-1.5, 2.0]
    if isinstance(msg, JointTrajectory):
        assert list(back.points[0].accelerations) == [3.0]
        assert list(back.points[1].velocities) == [4.0]
    if isinstance(msg, Imu):
        assert list(back.orientation_covariance) == list(range(9))


# -- stand-ins for rclpy's nodes, publishers and subscriptions --------------------------------
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


class FakeTimer:
    def __init__(self, cb):
        self.cb, self.armed, self.resets = cb, False, 0

    def cancel(self):
        self.armed = False

    def reset(self):
        self.armed, self.resets = True, self.resets + 1


class FakePub:
    def __init__(self, topic, msg_type, qos, outside=0):
        self.topic_name, self.msg_type, self.qos_profile = topic, msg_type, qos
        self.outside, self.to_dds = outside, []

    def publish(self, msg):
        self.to_dds.append(msg)

    def get_subscription_count(self):
        return self.outside


class FakeSub:
    def __init__(self, topic, msg_type, qos, cb, raw=False):
        self.topic_name, self.msg_type, self.qos_profile = topic, msg_type, qos
        self.callback, self.raw = cb, raw
        self._callback_type = Subscription.CallbackType.MessageOnly

    def get_publisher_count(self):
        return 0


class FakeNode:
    def __init__(self, name, keeper=False):
        self.name, self.publishers, self.subscriptions, self.timers = name, [], [], []
        if keeper:
            self.idle_for = lambda: 1.0

    def get_name(self):
        return self.name

    def create_timer(self, period, cb, clock=None):
        self.timers.append(FakeTimer(cb))
        return self.timers[-1]

    def pub(self, *a, **k):
        self.publishers.append(FakePub(*a, **k))
        return self.publishers[-1]

    def sub(self, *a, **k):
        self.subscriptions.append(FakeSub(*a, **k))
        return self.subscriptions[-1]

    def destroy_subscription(self, sub):
        self.subscriptions.remove(sub)
        return True


def spin_wakes(nodes, ip, limit=1000):
    """What the executor would do: run the wake timer while it is armed."""
    wake = nodes[0].timers[0]
    for _ in range(limit):
        if not wake.armed:
            return
        wake.cb()
    raise AssertionError('the wake timer never settles')


def test_a_ping_pong_runs_as_a_loop_in_order_not_as_a_recursion():
    # plant -> controller -> plant ... 20 000 times, far deeper than Python's recursion limit:
    # the queue turns the chain of callbacks into a loop; each message reaches its subscriber
    # once, in order; nothing goes to DDS without an outside subscriber
    plant, ctrl = FakeNode('plant_sim'), FakeNode('adaptive_controller')
    stop = threading.Event()
    js = plant.pub('/joint_states', JointState, RELIABLE)
    cmd = ctrl.pub('/valve_command_stamped', JointState, RELIABLE)
    seen, answered = [], []
    n = 20_000

    def on_js(msg):
        seen.append(msg.position[0])
        cmd.publish(JointState(position=[msg.position[0]]))

    def on_cmd(msg):
        answered.append(msg.position[0])
        if len(answered) < n:
            js.publish(JointState(position=[len(answered)]))
    ctrl.sub('/joint_states', JointState, RELIABLE, on_js)
    plant.sub('/valve_command_stamped', JointState, RELIABLE, on_cmd)
    ip = intra.IntraProcess([plant, ctrl], stop, budget=1e9)
    topics = ip.wire()
    assert topics == {'/joint_states': (['plant_sim'], ['adaptive_controller']),
                      '/valve_command_stamped': (['adaptive_controller'], ['plant_sim'])}
    assert intra.subscription_count(js) == 1 and intra.publisher_count(plant.subscriptions[0]) == 1
    assert n > sys.getrecursionlimit()
    js.publish(JointState(position=[0.0]))
    assert seen == answered == [float(i) for i in range(n)]
    assert js.to_dds == [] and cmd.to_dds == []


def test_the_executor_gets_its_turn_and_the_stop_event_ends_delivery_but_to_keepers():
    plant, ctrl, rec = FakeNode('plant_sim'), FakeNode('ctrl'), FakeNode('recorder', keeper=True)
    stop = threading.Event()
    js = plant.pub('/joint_states', JointState, RELIABLE, outside=1)
    got_ctrl, got_rec = [], []
    ctrl.sub('/joint_states', JointState, RELIABLE, got_ctrl.append)
    rec.sub('/joint_states', JointState, RELIABLE, got_rec.append, raw=True)
    ip = intra.IntraProcess([plant, ctrl, rec], stop, budget=0.0)   # yields after every message
    ip.wire()
    m = JointState(position=[1.0])
    js.publish(m)
    assert js.to_dds == [m]                             # an outside subscriber: DDS gets it
    assert got_ctrl == [m] and got_rec == []            # one delivery, then the executor's turn
    assert plant.timers[0].armed
    spin_wakes([plant], ip)
    assert got_rec == [cdr.serialize(m)]                # the recorder gets the bytes
    stop.set()
    js.publish(JointState(position=[2.0]))
    spin_wakes([plant], ip)
    assert len(got_ctrl) == 1 and len(got_rec) == 2     # after stop: the recorder only


def test_keep_last_depth_drops_the_oldest_and_counts_them():
    plant, ctrl = FakeNode('plant_sim'), FakeNode('ctrl')
    stop = threading.Event()
    qos = QoSProfile(depth=5, history=HistoryPolicy.KEEP_LAST,
                     reliability=ReliabilityPolicy.BEST_EFFORT)
    js = plant.pub('/joint_states', JointState, qos)
    got = []
    ctrl.sub('/joint_states', JointState, qos, lambda m: got.append(m.position[0]))
    ip = intra.IntraProcess([plant, ctrl], stop)
    ip.wire()
    # published from another thread (the wall-mode plant's physics thread): queued, the
    # executor woken, nothing delivered on the publishing thread
    t = threading.Thread(target=lambda: [js.publish(JointState(position=[float(i)]))
                                         for i in range(12)])
    t.start()
    t.join()
    assert got == [] and plant.timers[0].armed
    spin_wakes([plant], ip)
    assert got == [7.0, 8.0, 9.0, 10.0, 11.0]
    assert ip.dropped() == {'/joint_states': 7}


def test_only_what_dds_would_match_is_wired_and_a_reused_message_is_copied():
    a, b = FakeNode('a'), FakeNode('b')
    stop = threading.Event()
    best = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    p_best = a.pub('/x', Float64, best)
    p_type = a.pub('/y', Float64, RELIABLE)
    p_reused = intra.reuses_message(a.pub('/z', JointState, RELIABLE))
    got = {'x': [], 'y': [], 'z': []}
    b.sub('/x', Float64, RELIABLE, got['x'].append)        # reliable asked, best effort offered
    b.sub('/y', String, RELIABLE, got['y'].append)         # another type
    b.sub('/x', Float64, latched, got['x'].append)         # transient local asked
    b.sub('/z', JointState, RELIABLE, got['z'].append)
    ip = intra.IntraProcess([a, b], stop)
    assert set(ip.wire()) == {'/z'}
    assert p_best.publish.__self__ is p_best and p_type.publish.__self__ is p_type  # untouched
    m = JointState(position=[1.0])
    p_reused.publish(m)
    assert got['z'] == [m] and got['z'][0] is not m


def test_a_subscription_destroyed_while_the_loop_runs_gets_nothing_more():
    # the reference drops its subscription to the commands once it has the loop's first one
    ctrl, ref = FakeNode('adaptive_controller'), FakeNode('reference')
    cmd = ctrl.pub('/valve_command_stamped', JointState, RELIABLE)
    got = []
    sub = ref.sub('/valve_command_stamped', JointState, RELIABLE, got.append)
    ip = intra.IntraProcess([ctrl, ref], threading.Event(), budget=1e9)
    ip.wire()
    cmd.publish(JointState(position=[1.0]))
    assert ref.destroy_subscription(sub)
    cmd.publish(JointState(position=[2.0]))
    assert [m.position[0] for m in got] == [1.0]
    assert ip.dropped() == {}                  # and the report at the end still works
