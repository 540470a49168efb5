"""plant_sim: integrates the PAM joint and plays the valve, over ROS 2.

The valve and the joint (command checks, watchdog, saturation, integration, statistics) are
:class:`pam_control.core.plant.plant_loop.PlantLoop`; this module runs its ticks and turns messages
into its calls and its state into messages.

Subscribes ``valve_command_stamped`` (sensor_msgs/JointState, ``pam_joint``, the voltage in
``effort``, the header stamp that of the joint state the command answers; a command older than
``max_command_age`` or out of order is rejected and counted), or with ``node.command_input:
plain`` ``valve_command`` (std_msgs/Float64, V, no age check). Publishes ``joint_states``
(sensor_msgs/JointState, ``pam_joint``: rad, rad/s, N m), ``valve_applied`` (std_msgs/Float64,
the voltage actually applied after the saturation (12), V), ``valve_applied_stamped``
(sensor_msgs/JointState, the same voltage in ``effort``, stamped with the joint state its command
answered: 0 while the safe voltage is applied; wall mode), ``/diagnostics`` (1 Hz) and, in
lockstep mode, ``/clock``.

Wall mode: a thread integrates at ``physics_rate`` against absolute deadlines and publishes at
``publish_rate``; the joint rests at x0 until the first accepted command. Lockstep: each
command of step k integrates one control period and publishes step k + 1, with /clock. The
watchdog applies ``safe_voltage`` when accepted commands stop. docs/nodes.md has the details.
"""

from __future__ import annotations

import json
import threading
import time
from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from pam_control.core.plant.model import PlantConfig
from pam_control.core.plant.plant_loop import PlantLoop
from pam_control.core.config.settings import PlantSimSettings
from pam_control.core.base import set_stamp, stamp_ns
from pam_control.nodes.common.lifecycle import spin
from pam_control.nodes.common.messages import (JOINT, LOOP_QOS, delivered, diagnostics,
                                               s_to_stamp, stream_qos)
from pam_control.nodes.common.parameters import declare_node, usage, validated_updates
from pam_control.nodes.common.intra import publisher_count, subscription_count


class PlantSim(Node):
    """Adapter: parameters, command messages into :class:`PlantLoop`, its state out."""

    NODE_NAME = 'plant_sim'
    SETTINGS: type[PlantSimSettings] = PlantSimSettings
    #: its /diagnostics status: the task, after the node's name
    DIAGNOSTIC = 'valve and joint'

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(self.NODE_NAME, **kwargs)     # kwargs: rclpy Node's
        d = declare_node(self, self.NODE_NAME)
        self.plant_cfg: PlantConfig = d.records['plant']
        self._set_names = d.names['node']
        self.settings: PlantSimSettings = d.records['node']
        validated_updates(self, self._set_names, 'node', self.SETTINGS, self._set_settings)
        self.loop = self._make_loop()
        self._running = True
        #: how the messages between this node and the others of its process travel: 'dds'
        #: (separate processes, or loop --dds-delivery) or 'intra-process' (set by loop)
        self.delivery = 'dds'
        s = self.settings
        lockstep = s.mode == 'lockstep'
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        qos = stream_qos(lockstep, s.loop_qos)

        self.pub_js = self.create_publisher(JointState, 'joint_states', qos)
        self.pub_applied = self.create_publisher(Float64, 'valve_applied', qos)
        # wall mode only: in lockstep each valve_applied answers the step before, by sequence
        self.pub_applied_stamped = (None if lockstep else self.create_publisher(
            JointState, 'valve_applied_stamped', qos))
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.pub_clock = self.create_publisher(Clock, '/clock', LOOP_QOS) if lockstep else None
        if s.command_input == 'stamped':
            self._sub_cmd = self.create_subscription(
                JointState, 'valve_command_stamped', self._on_command_stamped, qos)
        else:
            self._sub_cmd = self.create_subscription(Float64, 'valve_command',
                                                     self._on_command, qos)
        self._diag_prev = (time.monotonic(), 0)
        if not lockstep:        # lockstep: per whole sim second, from the step (a sim-time
            self.create_timer(1.0, self._diagnostics)   # timer starves on an events executor)
        self._names = [JOINT]
        self._thread: threading.Thread | None = None
        if lockstep:
            # no thread: the command of step k, in its callback, integrates the period and
            # publishes step k + 1; timers start the loop and time out a late command
            self._start_timer = self.create_timer(0.02, self._lockstep_start)
            self.create_timer(min(0.05, s.lockstep_timeout / 4), self._lockstep_watchdog)
        else:
            self._thread = threading.Thread(target=self._loop, name='plant_loop', daemon=True)
            self._thread.start()
        self.get_logger().info(
            f'{self.NODE_NAME}: {self.plant_cfg.model} plant, u_M = {self.plant_cfg.u_M} V, '
            f'mode {s.mode}, scenario {d.scenario.name}')

    def _make_loop(self) -> PlantLoop:
        return PlantLoop(self.plant_cfg, self.settings, log=self.get_logger())

    def _set_settings(self, s: PlantSimSettings) -> None:
        self.settings = s
        self.loop.settings = s

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds if self._sim_time else time.time_ns()

    # -- inputs ------------------------------------------------------------------------------
    def _on_command(self, msg: Float64) -> None:
        self.loop.command_plain(msg.data)
        if self.loop.awaiting and self.loop.lockstep_ready():
            self._lockstep_advance(timed_out=False)

    def _on_command_stamped(self, msg: JointState) -> None:
        try:
            v = msg.effort[msg.name.index(JOINT)]
        except (ValueError, IndexError):
            v = None
        ns = stamp_ns(msg.header.stamp)
        if self.settings.mode == 'lockstep':
            if self.loop.lockstep_command(v, ns) and self.loop.awaiting:
                self._lockstep_advance(timed_out=False)
            return
        self.loop.command_stamped(v, ns, self._now_ns())

    # -- outputs -----------------------------------------------------------------------------
    def _publish(self, stamp_s: float | None) -> None:
        """valve_applied (u of the last period), then joint_states: new messages each time (a
        composed process hands them on as they are)."""
        lp = self.loop
        js = JointState()
        if stamp_s is None:
            js.header.stamp = self.get_clock().now().to_msg()
        else:
            s_to_stamp(stamp_s, js.header.stamp)
        js.name = self._names
        x1, x2 = lp.measure(lp.t)          # what a driver reports (the encoder's counts)
        js.position = [x1]
        js.velocity = [x2]
        effort = lp.effort()
        js.effort = [effort] if effort == effort else []    # NaN: not measured (a board)
        self._publish_applied(*lp.reported())
        lp.published_sample(time.monotonic())
        self.pub_js.publish(js)

    def _publish_applied(self, u: float, stamp: int) -> None:
        """valve_applied, and valve_applied_stamped: u with the stamp its command answered (0
        for the safe voltage), for a controller to pair with its own command."""
        self.pub_applied.publish(Float64(data=u))
        if self.pub_applied_stamped is None:
            return
        m = JointState()
        set_stamp(m.header.stamp, stamp)
        m.name = self._names
        m.effort = [u]
        self.pub_applied_stamped.publish(m)

    # -- wall mode ---------------------------------------------------------------------------
    def _loop(self) -> None:
        """Wall mode's thread."""
        try:
            self._run_wall()
        except Exception:            # publishing races a shutdown: quiet if that is what it was
            if self.context.ok() and self._running:
                raise
            return
        if self._running:       # the duration is over: end the process (pam-run waits for it)
            self._finish()

    def _run_wall(self) -> None:
        s = self.settings
        if s.wall_wait_subscribers:
            end = time.monotonic() + s.startup_timeout
            while self._running and time.monotonic() < end and \
                    subscription_count(self.pub_js) < s.wall_wait_subscribers:
                time.sleep(0.02)
            time.sleep(0.5)          # let the matching settle on the subscribers' side too
        self.loop.run_wall(lambda: self._publish(None), lambda: self._running, self._now_ns)

    # -- lockstep, driven by events ---------------------------------------------------------
    def _lockstep_start(self) -> None:
        """Until the loop starts (PlantLoop.lockstep_peers says when)."""
        s = self.settings
        go = self.loop.lockstep_peers(publisher_count(self._sub_cmd) > 0
                                      and subscription_count(self.pub_js)
                                      >= s.wait_for_subscribers
                                      and subscription_count(self.pub_clock) > 0)
        if go == 'late':
            self.get_logger().warn(f'lockstep: peers not matched after {s.startup_timeout} s; '
                                   'starting anyway')
        if go is not None:
            self._start_timer.cancel()
            self._lockstep_publish()

    def _lockstep_publish(self) -> None:
        """Publish /clock, valve_applied and joint_states of step k, then await its command."""
        lp = self.loop
        clock = Clock()
        set_stamp(clock.clock, lp.lockstep_begin())     # = the joint state's stamp
        self.pub_clock.publish(clock)
        self._clock_msg = clock
        self._publish(lp.t)
        if lp.lockstep_ready():
            self._lockstep_advance(timed_out=False)   # already here (it can be, in-process)

    def _lockstep_advance(self, timed_out: bool) -> None:
        """Step k (the loop object), its report at every whole sim second, then step k + 1."""
        lp = self.loop
        report, over = lp.lockstep_end(timed_out)
        if report:
            self._diagnostics()
        if not self._running:
            return
        if over:
            self._publish_applied(*lp.reported())     # the last period's, for recorders
            self._finish()
            return
        self._lockstep_publish()

    def _lockstep_watchdog(self) -> None:
        """A late command (PlantLoop.lockstep_wait): the step at the safe voltage, or /clock
        again (a recorder's /clock subscription can start the loop before the reference)."""
        due = self.loop.lockstep_wait() if self._running else None
        if due == 'timeout':
            self._lockstep_advance(timed_out=True)
        elif due == 'resend':
            self.pub_clock.publish(self._clock_msg)

    def _finish(self) -> None:
        """The duration is over: end the process (pam-run waits for it) through the stop
        event of the spin loop, so the other nodes of a composed process close cleanly."""
        self.get_logger().info(f'{self.NODE_NAME}: {self.loop.t:.3f} s of sim time; shutting '
                               'down')
        self._running = False
        stop = getattr(self, 'stop_event', None)
        if stop is not None:
            stop.set()
        else:
            self.context.try_shutdown()

    # -- diagnostics -------------------------------------------------------------------------
    def _diagnostics(self) -> None:
        now = time.monotonic()
        t0, n0 = self._diag_prev
        rate = (self.loop.published - n0) / max(now - t0, 1e-9)
        self._diag_prev = (now, self.loop.published)
        level, message, values = self.loop.report(rate)
        stamp = None
        if self.settings.mode == 'lockstep':      # the loop's time, the one /clock carries
            stamp = Time()
            s_to_stamp(self.loop.t, stamp)
        self.pub_diag.publish(diagnostics(self, self.DIAGNOSTIC, self.hardware_id(), level,
                                          message, values, stamp))

    def hardware_id(self) -> str:
        """What its /diagnostics status is of: the joint it simulates."""
        return JOINT

    def stats(self) -> dict[str, Any]:
        """:meth:`PlantLoop.stats`, and how the messages travelled."""
        return {**self.loop.stats(), 'delivery': self.delivery}

    def close(self) -> None:
        """Stop the loop thread before the node is destroyed; write the stats file."""
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        try:
            delivered(self, self.pub_js, self.pub_applied, self.pub_applied_stamped,
                      self.pub_diag, self.pub_clock)
        except Exception as exc:  # noqa: BLE001 - a context already shut down: nothing to do
            self.get_logger().warn(f'last messages not confirmed delivered: {exc}')
        if self.settings.stats_file:
            with open(self.settings.stats_file, 'w') as fh:
                json.dump(self.stats(), fh, indent=2)


def _help() -> str:
    return usage('plant_sim', __doc__ or '')


def main(args: list[str] | None = None) -> int:
    """Entry point: ``ros2 run pam_control plant_sim``."""
    return spin(PlantSim, args, _help)


if __name__ == '__main__':
    raise SystemExit(main())
