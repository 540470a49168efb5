"""A test helper process: publish corrupted JointStates on joint_states, then exit.

    python test/inject.py N
Sends N rounds of: NaN position, inf velocity, wrong-length arrays, a missing joint, and an
out-of-order (old) stamp; 20 ms apart. Each round also sends four bad ``reference`` windows: no
points, a NaN sample, a point with two positions, and points out of time order.
"""

import math
import sys
import time

import rclpy
from rclpy.node import Node
from builtin_interfaces.msg import Duration
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pam_control.nodes.common.messages import LOOP_QOS


def main():
    rclpy.init()
    node = Node('test_injector')
    pub = node.create_publisher(JointState, 'joint_states', LOOP_QOS)
    pub_ref = node.create_publisher(JointTrajectory, 'reference', LOOP_QOS)
    end = time.monotonic() + 20.0
    # the collector and the controller (publishing before the controller has matched would
    # send the bad messages nowhere)
    while (pub.get_subscription_count() < 2 or pub_ref.get_subscription_count() < 1) \
            and time.monotonic() < end:
        time.sleep(0.05)
    time.sleep(0.5)
    for _ in range(int(sys.argv[1])):
        for kind in ('nan', 'inf', 'length', 'name', 'old'):
            m = JointState()
            m.header.stamp = node.get_clock().now().to_msg()
            m.name = ['pam_joint']
            m.position, m.velocity = [0.1], [0.0]
            if kind == 'nan':
                m.position = [math.nan]
            elif kind == 'inf':
                m.velocity = [math.inf]
            elif kind == 'length':
                m.position = [0.1, 0.2]
            elif kind == 'name':
                m.name = ['other_joint']
            else:
                m.header.stamp.sec -= 100
            pub.publish(m)
            time.sleep(0.02)
        for kind in ('empty', 'nan', 'length', 'order'):
            r = JointTrajectory(joint_names=['pam_joint'])
            r.header.stamp = node.get_clock().now().to_msg()
            pts = [JointTrajectoryPoint(positions=[0.0], velocities=[0.0], accelerations=[0.0],
                                        time_from_start=Duration(nanosec=i * 1_000_000))
                   for i in range(3)]
            if kind == 'nan':
                pts[1].positions = [math.nan]
            elif kind == 'length':
                pts[2].positions = [0.0, 1.0]
            elif kind == 'order':
                pts[2].time_from_start = Duration(nanosec=0)
            r.points = [] if kind == 'empty' else pts
            pub_ref.publish(r)
            time.sleep(0.02)
    time.sleep(0.5)
    print('injected', flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
