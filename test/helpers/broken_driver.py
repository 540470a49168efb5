"""A deliberately broken valve driver, for pam-check-driver's tests (not in the package): it
applies every command it gets, however old or out of order, has no watchdog, and publishes no
valve_applied (``--publish-applied``: a plain one, so the checker can see the other faults).
Its joint is still (x1 = 0). SIGINT ends it.

``--max-age S`` and ``--watchdog S`` give it the contract's age and order checks and its
watchdog, so that with both it breaks one rule only: no valve_applied (pam-check-driver's
benchmark, benchmarks/check_driver.py)."""

from __future__ import annotations

import argparse
import signal

import rclpy
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--publish-applied', action='store_true')
    ap.add_argument('--rate', type=float, default=200.0)
    ap.add_argument('--max-age', type=float, default=0.0,
                    help='reject a command older than this, or out of order [s] (0: none)')
    ap.add_argument('--watchdog', type=float, default=0.0,
                    help='the safe voltage 0 after this long without a command [s] (0: none)')
    args = ap.parse_args()
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node('broken_driver')
    qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT,
                     history=HistoryPolicy.KEEP_LAST)
    pub = node.create_publisher(JointState, 'joint_states', qos)
    pub_u = node.create_publisher(Float64, 'valve_applied', qos) if args.publish_applied \
        else None
    u = {'v': 0.0, 'stamp': -1, 'at': 0.0}
    clock = node.get_clock()

    def on_cmd(m: JointState) -> None:
        if not m.effort:
            return
        stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        now = clock.now().nanoseconds
        if args.max_age and (now - stamp > 1e9 * args.max_age or stamp <= u['stamp']):
            return
        # without --max-age: whatever its stamp (no age check, no order check)
        u.update(v=m.effort[0], stamp=stamp, at=now)

    node.create_subscription(JointState, 'valve_command_stamped', on_cmd, qos)

    def tick() -> None:
        if args.watchdog and clock.now().nanoseconds - u['at'] > 1e9 * args.watchdog:
            u['v'] = 0.0
        js = JointState()
        js.header.stamp = node.get_clock().now().to_msg()
        js.name = ['pam_joint']
        js.position, js.velocity = [0.0], [0.0]
        if pub_u is not None:
            pub_u.publish(Float64(data=u['v']))     # and never a safe voltage
        pub.publish(js)

    node.create_timer(1.0 / args.rate, tick)
    stop = {'now': False}
    signal.signal(signal.SIGINT, lambda *_: stop.update(now=True))
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    print('broken driver ready', flush=True)
    while not stop['now']:
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
