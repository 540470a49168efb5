"""reference: publishes y_r with its first and second derivatives (Assumption 1).

Publishes ``reference`` as trajectory_msgs/JointTrajectory with one point for ``pam_joint``:
positions [y_r] (rad), velocities [y_r_dot] (rad/s), accelerations [y_r_ddot] (rad/s^2), and
header.stamp = the time the sample is for. A standard, stamped message that holds exactly a
trajectory sample with its derivatives, which is what y_r is; no custom .msg needed.

Wall clock: ``rate`` Hz, t counted from the node's start. With use_sim_time: one sample per
/clock tick, for that tick's time (t = sim time), so a lockstep loop is deterministic.
"""

from __future__ import annotations

from builtin_interfaces.msg import Time
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pam_control.core.reference import ReferenceConfig, make_reference
from pam_control.core.runtime import ReferenceNodeSettings
from pam_control.nodes.common import (JOINT, LOOP_QOS, declare_record, load_node_scenario,
                                      rebuild, s_to_stamp, spin, stamp_to_s, validated_updates)


class Reference(Node):
    """The reference generator as a node."""

    def __init__(self) -> None:
        super().__init__('reference')
        sc = load_node_scenario(self)
        self._names = declare_record(self, sc.reference, 'reference')
        cfg = rebuild(ReferenceConfig, self._names, 'reference',
                      {n: self.get_parameter(n).value for n in self._names})
        self.ref = make_reference(cfg)
        validated_updates(self, self._names, 'reference', ReferenceConfig, self._set)
        snames = declare_record(self, ReferenceNodeSettings(), 'node')
        self.settings = rebuild(ReferenceNodeSettings, snames, 'node',
                                {n: self.get_parameter(n).value for n in snames})
        self.pub = self.create_publisher(JointTrajectory, 'reference', LOOP_QOS)
        self._msg = JointTrajectory()
        self._msg.joint_names = [JOINT]
        self._point = JointTrajectoryPoint()
        self._msg.points = [self._point]
        self._ticked = False
        if self.get_parameter('use_sim_time').value:
            self.create_subscription(Clock, '/clock', self._on_clock, LOOP_QOS)
        else:
            self._t0 = self.get_clock().now().nanoseconds
            self.create_timer(1.0 / self.settings.rate, self._on_timer)

    def _set(self, cfg: ReferenceConfig) -> None:
        self.ref = make_reference(cfg)

    def _publish(self, t: float, stamp) -> None:  # noqa: ANN001 - builtin_interfaces/Time
        y, yd, ydd = self.ref(t)
        p = self._point
        p.positions, p.velocities, p.accelerations = [y], [yd], [ydd]
        self._msg.header.stamp = stamp
        self.pub.publish(self._msg)

    def _on_clock(self, msg: Clock) -> None:
        t = stamp_to_s(msg.clock)
        ahead = self.settings.lookahead
        if ahead <= 0.0 or not self._ticked:
            self._publish(t, msg.clock)
            self._ticked = True
        if ahead > 0.0:
            stamp = Time()
            s_to_stamp(t + ahead, stamp)
            self._publish(t + ahead, stamp)

    def _on_timer(self) -> None:
        now = self.get_clock().now()
        self._publish((now.nanoseconds - self._t0) * 1e-9, now.to_msg())


def main(args: list[str] | None = None) -> int:
    """Entry point: ``ros2 run pam_control reference``."""
    return spin(Reference, args)


if __name__ == '__main__':
    raise SystemExit(main())
