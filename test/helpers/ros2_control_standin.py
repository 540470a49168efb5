"""A test helper process: what ros2_control's ``joint_state_broadcaster`` and a
``forward_command_controller`` show the adaptive controller, in front of plant_sim.

ros2_control is not installable here. This stands in for the two controllers on the topics a
ROS 2 lab's controller_manager gives them, with the same types, QoS and joint ordering:

- joint_state_broadcaster: ``/joint_states`` (sensor_msgs/JointState), every joint of the
  ``<ros2_control>`` tag in its order (``--joints``), position, velocity and effort each,
  published with rclcpp::SystemDefaultsQoS (here: rclpy's qos_profile_system_default); the
  other joints hold 0;
- forward_command_controller ``valve_controller`` with ``joints: [pam_joint]``:
  ``/valve_controller/commands`` (std_msgs/Float64MultiArray), subscribed with
  SystemDefaultsQoS; a message whose size is not the number of its joints is an error (the
  real one returns ERROR from update), a non-finite value is dropped (as the real one does).

The hardware behind them is plant_sim, its topics remapped under ``plant/`` (joint states in,
the command out as a plain Float64: ``node.command_input: plain``). Counts go to stdout as one
JSON line at the end.

    python test/helpers/ros2_control_standin.py [--joints a,pam_joint,b] [--lockstep]
        [--wait-subscribers N]

With ``--wait-subscribers N`` it subscribes to the plant only once N subscribers read its
``/joint_states`` and the controller's commands have a publisher: the plant, waiting for its one
subscriber (``node.wait_for_subscribers: 1``), starts once the whole chain is matched.
"""

import argparse
import json
import math

import rclpy
from rclpy.qos import qos_profile_system_default
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

from pam_control.nodes.common.lifecycle import install_stop_handlers
from pam_control.nodes.common.messages import JOINT, stream_qos


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--joints', default=f'shoulder,{JOINT},wrist')
    ap.add_argument('--controller', default='valve_controller')
    ap.add_argument('--lockstep', action='store_true')
    ap.add_argument('--wait-subscribers', type=int, default=0)
    args = ap.parse_args()
    joints = args.joints.split(',')
    stop = install_stop_handlers()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('ros2_control_standin')
    plant_qos = stream_qos(args.lockstep, 'control')
    counts = {'joint_states': 0, 'commands': 0, 'bad_size': 0, 'non_finite': 0}
    pub_js = node.create_publisher(JointState, '/joint_states', qos_profile_system_default)
    pub_cmd = node.create_publisher(Float64, 'plant/valve_command', plant_qos)
    i_pam = joints.index(JOINT)
    n = len(joints)

    def on_plant(m: JointState) -> None:
        k = list(m.name).index(JOINT)
        out = JointState(header=m.header, name=joints)
        pos, vel = [0.0] * n, [0.0] * n
        pos[i_pam], vel[i_pam] = m.position[k], m.velocity[k]
        out.position, out.velocity, out.effort = pos, vel, [0.0] * n
        pub_js.publish(out)
        counts['joint_states'] += 1

    def on_command(m: Float64MultiArray) -> None:
        if len(m.data) != 1:
            counts['bad_size'] += 1
            node.get_logger().error(f'command size ({len(m.data)}) does not match number of '
                                    'interfaces (1)')
            return
        if not all(math.isfinite(v) for v in m.data):
            counts['non_finite'] += 1
            return
        counts['commands'] += 1
        pub_cmd.publish(Float64(data=float(m.data[0])))

    commands = f'/{args.controller}/commands'
    node.create_subscription(Float64MultiArray, commands, on_command, qos_profile_system_default)
    from rclpy.experimental import EventsExecutor
    ex = EventsExecutor()
    ex.add_node(node)
    print('standin ready', flush=True)
    plant = None
    try:
        while not stop.is_set() and rclpy.ok():
            if plant is None and pub_js.get_subscription_count() >= args.wait_subscribers \
                    and node.count_publishers(commands) > 0:
                plant = node.create_subscription(JointState, 'plant/joint_states', on_plant,
                                                 plant_qos)
            ex.spin_once(timeout_sec=0.05)
    finally:
        print(json.dumps(counts), flush=True)
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        stop.restore()


if __name__ == '__main__':
    main()
