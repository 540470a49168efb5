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

from pam_control.core.base import NS_PER_S, split_ns, stamp_ns
from pam_control.core.control.limits import ReferenceLimiter
from pam_control.core.plant.reference import ReferenceConfig, make_reference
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
        self.ref = make_reference(d.records['reference'])
        validated_updates(self, self._names, 'reference', ReferenceConfig, self._set)
        self.settings: ReferenceNodeSettings = d.records['node']
        #: y_r within the joint's limits (core.control.limits): clamped, said once per excursion
        self.limiter = ReferenceLimiter(self.settings.position_limits,
                                        self.settings.velocity_limit)
        validated_updates(self, snames, 'node', ReferenceNodeSettings, self._set_settings)
        st = self.settings
        self.pub = self.create_publisher(JointTrajectory, 'reference', stream_qos(
            bool(self.get_parameter('use_sim_time').value), st.loop_qos))
        if st.points * st.point_period < 1.0 / st.rate:
            self.get_logger().warn(f'a window of {st.points} x {st.point_period} s does not cover '
                                   f'the {1.0 / st.rate:.4g} s between messages: the controller '
                                   'will extrapolate or wait')
        self._joint_names = [JOINT]
        # limits and clamp counts, once a second: of wall time (a steady timer), or in sim
        # time at each whole second of /clock, stamped with it (a timer on a sim clock set
        # from callbacks misfires on the events executor, and a steady one starved in a busy
        # composed process: 2 reports in 80 s of sim time)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._clamped_reported = 0
        self._next_report_ns = NS_PER_S
        if not self.get_parameter('use_sim_time').value:
            self.create_timer(1.0, self._diagnostics, clock=SteadyClock())
        self._from_start = [Duration(sec=s, nanosec=n)
                            for s, n in (split_ns(int(round(i * st.point_period * 1e9)))
                                         for i in range(st.points))]
        self._period_ns = int(round(1e9 / st.rate))
        self._next_ns: int | None = None
        self._last_clock_ns: int | None = None
        #: the sim-time source of this node's clock (and, in a composed process, of the other
        #: nodes' clocks too): rclpy's own TimeSource of the node (kept here), fed by the one
        #: /clock subscription below instead of a second one of its own
        self.time_source: TimeSource | None = None
        if self.get_parameter('use_sim_time').value:
            self.time_source = self._time_source
            self.time_source.detach_node()        # drops its subscription, keeps its clocks
            self.create_subscription(Clock, '/clock', self._on_clock, LOOP_QOS)
        else:
            # t = 0 at the loop's first command, or now; until that command y_r(0) is played
            self._t0: int | None = None
            self._sub_first = None
            if st.start == 'now':
                self._t0 = self.get_clock().now().nanoseconds
            else:
                self._sub_first = self.create_subscription(
                    JointState, 'valve_command_stamped', self._on_first_command, CONTROL_QOS)
            self.create_timer(1.0 / st.rate, self._on_timer)

    def _set(self, cfg: ReferenceConfig) -> None:
        self.ref = make_reference(cfg)

    def _set_settings(self, st: ReferenceNodeSettings) -> None:
        self.settings = st
        self.limiter.set(st.position_limits, st.velocity_limit)

    def _diagnostics(self, stamp: Any = None) -> None:
        lim = self.limiter
        clamped = lim.clamped - self._clamped_reported
        self._clamped_reported = lim.clamped
        self.pub_diag.publish(diagnostics(
            self, 'limits', JOINT, WARN if clamped else OK,
            (f'y_r beyond the joint limits: {clamped} samples clamped in the last second'
             if clamped else 'y_r within the joint limits'),
            (('position_limits', list(self.settings.position_limits)),
             ('velocity_limit', self.settings.velocity_limit),
             ('reference_clamped_samples', lim.clamped),
             ('reference_clamped_window', clamped),
             ('reference_excursions', lim.excursions)), stamp))

    def _publish(self, t: float, stamp, on_grid: bool = False) -> None:  # noqa: ANN001
        """The window [t, t + (points - 1) * point_period], stamped ``stamp`` (time t).

        ``on_grid`` (sim time): t is a multiple k0 of point_period, and sample i is evaluated
        at (k0 + i) * point_period, the very float the offline simulator uses for step k0 + i
        (t + i * h can differ from it in the last bit, and the psi_sgn term of (26), of slope
        1/delta0^4 at 0, amplifies that into a different run).
        """
        ref, h = self.ref, self.settings.point_period
        k0 = round(t / h) if on_grid else 0
        if on_grid and abs(k0 * h - t) > 1e-9:
            on_grid = False
        # a new message each time: in a composed process the controller gets it as it is
        # (intra-process); the time_from_start values are shared, never changed
        msg = JointTrajectory()
        msg.joint_names = self._joint_names
        points = []
        lim = self.limiter
        limited = lim.active
        for i, tfs in enumerate(self._from_start):
            y, yd, ydd = ref((k0 + i) * h if on_grid else t + i * h)
            if limited:
                # the first sample is the current one: it counts excursions
                y, yd, ydd = lim.apply(y, yd, ydd, count=i == 0)
                if i == 0 and lim.new_excursion:
                    self.get_logger().warn(
                        f'reference clamped: {lim.last_why} at t = {t:.3f} s (excursion '
                        f'{lim.excursions}; node.position_limits, node.velocity_limit)')
            p = JointTrajectoryPoint()
            p.positions, p.velocities, p.accelerations = [y], [yd], [ydd]
            p.time_from_start = tfs
            points.append(p)
        msg.points = points
        msg.header.stamp = stamp
        self.pub.publish(msg)

    def _on_clock(self, msg: Clock) -> None:
        self.time_source.clock_callback(msg)
        ns = stamp_ns(msg.clock)
        if ns >= self._next_report_ns:
            self._next_report_ns = (ns // NS_PER_S + 1) * NS_PER_S
            self._diagnostics(msg.clock)
        if self._next_ns is None or ns >= self._next_ns - 1000:     # 1 us: stamps are rounded
            self._next_ns = ns + self._period_ns
            self._publish(stamp_to_s(msg.clock), msg.clock, on_grid=True)
        elif ns == self._last_clock_ns:
            # the same /clock again: plant_sim waits for step k, so a window went astray (seen:
            # the controller matched this node after its one window of step 0, and the loop
            # stalled until lockstep_timeout); a window from t_k, the same samples on the grid
            self._publish(stamp_to_s(msg.clock), msg.clock, on_grid=True)
        self._last_clock_ns = ns

    def _on_first_command(self, msg: JointState) -> None:
        """The loop's first command: its stamp (the joint state it answers, the moment the
        plant's joint leaves x0) is t = 0. Then the subscription is dropped: it costs nothing
        while the loop runs."""
        if self._t0 is None:
            self._t0 = stamp_ns(msg.header.stamp)
            self.get_logger().info('the loop started: y_r from t = 0 at its first command')
        if self._sub_first is not None:
            self.destroy_subscription(self._sub_first)
            self._sub_first = None

    def _on_timer(self) -> None:
        now = self.get_clock().now()
        t = 0.0 if self._t0 is None else max(0.0, (now.nanoseconds - self._t0) * 1e-9)
        self._publish(t, now.to_msg())


def _help() -> str:
    return usage('reference', __doc__ or '')


def main(args: list[str] | None = None) -> int:
    """Entry point: ``ros2 run pam_control reference``."""
    return spin(Reference, args, _help)


if __name__ == '__main__':
    raise SystemExit(main())
