"""reference: publishes y_r with its first and second derivatives (Assumption 1).

Publishes ``reference`` as trajectory_msgs/JointTrajectory for ``pam_joint``: a window of
``points`` samples, ``point_period`` apart, each with positions [y_r] (rad), velocities
[y_r_dot] (rad/s), accelerations [y_r_ddot] (rad/s^2) and time_from_start = its time minus
header.stamp (the first sample's time). A standard, stamped message made for exactly this: a
trajectory with its derivatives. Sending 12 samples 100 times a second instead of one sample
1000 times cuts the publishing cost (0.1-0.2 ms of CPU per message here) tenfold; the controller
still gets the exact y_r at each control step.

Samples beyond ``node.position_limits`` or ``node.velocity_limit`` (default: the scenario's joint
limits, core.control.limits) are published clamped, with a WARN once per excursion; the counts are
on ``/diagnostics`` (``/reference: limits``, once a second: of wall time, or of sim time).

Wall clock: ``rate`` messages per second, t counted from the loop's first command
(``node.start: first_command``: the stamp of the first valve_command_stamped, the moment
plant_sim's joint leaves x0; windows of y_r(0) until then), or from the node's start
(``node.start: now``). With use_sim_time: a window on the first /clock tick and then every
1 / rate of sim time, each starting at its tick (t = sim time), so a lockstep loop is
deterministic; a window longer than 1 / rate keeps the reference off the lockstep critical path.
"""

from __future__ import annotations

from typing import Any

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock as RclpyClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.time_source import TimeSource
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pam_control.core.base import stamp_ns
from pam_control.core.plant.reference import ReferenceConfig, make_reference
from pam_control.core.plant.windows import ReferenceWindows
from pam_control.core.config.registry import follows_lockstep
from pam_control.core.config.settings import OK, WARN, ReferenceNodeSettings
from pam_control.nodes.common.lifecycle import spin
from pam_control.nodes.common.messages import (CONTROL_QOS, JOINT, LOOP_QOS, diagnostics,
                                               stamp_to_s, stream_qos)
from pam_control.nodes.common.parameters import declare_node, usage, validated_updates


def SteadyClock() -> RclpyClock:  # noqa: N802 - a clock, named as one
    """A steady (monotonic) rclpy clock, for a timer that runs in wall time on sim time."""
    return RclpyClock(clock_type=ClockType.STEADY_TIME)


class Reference(Node):
    """The reference generator as a node."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('reference', **kwargs)     # kwargs: rclpy Node's
        d = declare_node(self, 'reference')
        self._names, snames = d.names['reference'], d.names['node']
        validated_updates(self, self._names, 'reference', ReferenceConfig, self._set)
        st: ReferenceNodeSettings = d.records['node']
        #: the windows, their timing and the limits (core.plant.windows)
        self.windows = ReferenceWindows(make_reference(d.records['reference']), st)
        validated_updates(self, snames, 'node', ReferenceNodeSettings,
                          self.windows.set_settings)
        sim_time = bool(self.get_parameter('use_sim_time').value)
        self.pub = self.create_publisher(JointTrajectory, 'reference',
                                         stream_qos(follows_lockstep(sim_time), st.loop_qos))
        short = self.windows.short_window()
        if short:
            self.get_logger().warn(short)
        self._joint_names = [JOINT]
        # limits and clamp counts, once a second: of wall time (a steady timer), or in sim
        # time at each whole second of /clock, stamped with it (a timer on a sim clock set
        # from callbacks misfires on the events executor, and a steady one starved in a busy
        # composed process: 2 reports in 80 s of sim time)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._from_start = [Duration(sec=s, nanosec=n) for s, n in self.windows.offsets]
        #: the sim-time source of this node's clock (and, in a composed process, of the other
        #: nodes' clocks too): rclpy's own TimeSource of the node (kept here), fed by the one
        #: /clock subscription below instead of a second one of its own
        self.time_source: TimeSource | None = None
        if sim_time:
            self.time_source = self._time_source
            self.time_source.detach_node()        # drops its subscription, keeps its clocks
            self.create_subscription(Clock, '/clock', self._on_clock, LOOP_QOS)
        else:
            self.create_timer(1.0, self._diagnostics, clock=SteadyClock())
            # t = 0 at the loop's first command, or now; until that command y_r(0) is played
            self._sub_first = None
            if st.start == 'now':
                self.windows.t0_ns = self.get_clock().now().nanoseconds
            else:
                self._sub_first = self.create_subscription(
                    JointState, 'valve_command_stamped', self._on_first_command, CONTROL_QOS)
            self.create_timer(1.0 / st.rate, self._on_timer)

    @property
    def settings(self) -> ReferenceNodeSettings:
        return self.windows.settings

    def _set(self, cfg: ReferenceConfig) -> None:
        self.windows.ref = make_reference(cfg)

    def _diagnostics(self, stamp: Any = None) -> None:
        warn, message, values = self.windows.report()
        self.pub_diag.publish(diagnostics(self, 'limits', JOINT, WARN if warn else OK, message,
                                          values, stamp))

    def _publish(self, t: float, stamp, on_grid: bool = False) -> None:  # noqa: ANN001
        """The window at t (:meth:`ReferenceWindows.samples`), stamped ``stamp``."""
        samples, why = self.windows.samples(t, on_grid)
        if why:
            self.get_logger().warn(
                f'reference clamped: {why} at t = {t:.3f} s (excursion '
                f'{self.windows.limiter.excursions}; node.position_limits, '
                'node.velocity_limit)')
        # a new message each time: in a composed process the controller gets it as it is
        # (intra-process); the time_from_start values are shared, never changed
        msg = JointTrajectory()
        msg.joint_names = self._joint_names
        points = []
        for (y, yd, ydd), tfs in zip(samples, self._from_start):
            p = JointTrajectoryPoint()
            p.positions, p.velocities, p.accelerations = [y], [yd], [ydd]
            p.time_from_start = tfs
            points.append(p)
        msg.points = points
        msg.header.stamp = stamp
        self.pub.publish(msg)

    def _on_clock(self, msg: Clock) -> None:
        self.time_source.clock_callback(msg)
        report, window = self.windows.on_clock(stamp_ns(msg.clock))
        if report:
            self._diagnostics(msg.clock)
        if window:
            self._publish(stamp_to_s(msg.clock), msg.clock, on_grid=True)

    def _on_first_command(self, msg: JointState) -> None:
        """The loop's first command: its stamp (the joint state it answers, the moment the
        plant's joint leaves x0) is t = 0. Then the subscription is dropped: it costs nothing
        while the loop runs."""
        if self.windows.t0_ns is None:
            self.windows.t0_ns = stamp_ns(msg.header.stamp)
            self.get_logger().info('the loop started: y_r from t = 0 at its first command')
        if self._sub_first is not None:
            self.destroy_subscription(self._sub_first)
            self._sub_first = None

    def _on_timer(self) -> None:
        now = self.get_clock().now()
        self._publish(self.windows.wall_t(now.nanoseconds), now.to_msg())


def _help() -> str:
    return usage('reference', __doc__ or '')


def main(args: list[str] | None = None) -> int:
    """Entry point: ``ros2 run pam_control reference``."""
    return spin(Reference, args, _help)


if __name__ == '__main__':
    raise SystemExit(main())
