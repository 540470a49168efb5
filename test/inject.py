"""A test helper process: publish corrupted JointStates on joint_states, then exit.

    python test/inject.py N
Sends N rounds of: NaN position, inf velocity, wrong-length arrays, a missing joint, and an
out-of-order (old) stamp; 20 ms apart.
"""

import math
import sys
import time

import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState

from pam_control.nodes.common import LOOP_QOS


def main():
    rclpy.init()
    node = Node('test_injector')
    pub = node.create_publisher(JointState, 'joint_states', LOOP_QOS)
    end = time.monotonic() + 20.0
    # the collector and the controller (publishing before the controller has matched would
    # send the bad messages nowhere)
    while pub.get_subscription_count() < 2 and time.monotonic() < end:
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
    time.sleep(0.5)
    print('injected', flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
