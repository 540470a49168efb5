"""adaptive_controller: the paper's controller on each JointState, over ROS 2.

The policy (input checks, reference hold, gaps, divergence, latch, margin) is
:class:`pam_control.core.control.control_loop.ControllerLoop`; this module turns messages into
its calls and its results into messages (every topic's type and unit: docs/nodes.md).

Subscribes ``joint_states`` (``pam_joint``), ``valve_applied``/``valve_applied_stamped`` (what
the valve applied, for delta_u = u - v) and ``reference`` (windows of y_r and its derivatives).
Publishes ``valve_command_stamped`` (the voltage in ``effort``, stamped with the joint state it
answers, so a driver can reject an old one), ``valve_command`` (std_msgs/Float64; unless
``node.plain_command`` is false), ``controller_state`` (the signals of
:class:`pam_control.core.control.controller.Signals`, ``state_batch`` steps a message, each point
at header.stamp + time_from_start = its joint state's stamp) and ``/diagnostics`` (1 Hz). Never
a NaN: a stale, out-of-order, non-finite or malformed input is dropped and counted; after a gap
it resumes bumplessly; a diverged loop commands ``safe_voltage``.

A managed (lifecycle) node: ``node.autostart`` (default true) configures and activates it;
deactivate sends ``safe_voltage`` once, then nothing; ``~/reset`` (std_srvs/Trigger) clears a
latched ERROR or says why not. The reference is clamped to ``node.position_limits`` and
``node.velocity_limit``. ros2_control: ``node.joint``, ``node.command_output``
(forward_command_controller), ``node.applied_input: command`` (docs/ros2_control.md).
"""

from __future__ import annotations

import dataclasses
import math
import time
from array import array
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import ClockType
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pam_control.bag_io import trajectory_points
from pam_control.core.base import set_stamp, stamp_ns
from pam_control.core.control.batch import StateBatch
from pam_control.core.control.control_loop import ControllerLoop, StepResult
from pam_control.core.control.controller import SIGNAL_NAMES, ControllerConfig
from pam_control.core.config.settings import ControllerNodeSettings
from pam_control.core.config.scenario import resolve_b0
from pam_control.nodes.common.lifecycle import (destroy_entities, guard_change_state, spin,
                                                start_managed)
from pam_control.nodes.common.messages import (FORWARD_QOS, LOOP_QOS, delivered, diagnostics,
                                               stream_qos)
from pam_control.nodes.common.parameters import ShownB0, declare_node, usage, validated_updates
from pam_control.nodes.common.intra import reuses_message

class AdaptiveController(LifecycleNode):
    """Adapter: parameters, messages in, :class:`ControllerLoop`, messages out; a managed
    (lifecycle) node. The parameters are declared and validated at construction (so they can be
    set before configure); configure creates the topics and timers, activate arms, deactivate
    disarms (the safe voltage once, then nothing), cleanup removes the topics."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('adaptive_controller', **kwargs)     # kwargs: rclpy Node's
        guard_change_state(self)
        self._b0 = ShownB0(self, lambda: self.cfg.b0_source, lambda: self.cfg.b0)
        d = declare_node(self, 'adaptive_controller', then=self._b0.selects_value)
        self._sc = sc = d.scenario
        self._names, self._set_names = d.names['controller'], d.names['node']
        cfg: ControllerConfig = d.records['controller']
        self.cfg = dataclasses.replace(cfg, b0=resolve_b0(sc, cfg))
        self._b0.show()                 # controller.b0: the b0 in use
        self.settings: ControllerNodeSettings = d.records['node']
        self.settings.check_command_bound(self.cfg.v_limit, self.cfg.saturation.u_M)
        self._lockstep = self.settings.sync == 'lockstep'        # read-only: fixed
        self.loop = ControllerLoop(self.cfg, self.settings, lockstep=self._lockstep,
                                   log=self.get_logger())
        self.loop.active = False                   # armed by the lifecycle's activate
        if self.settings.warm_start:
            self.loop.warm_start()
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        #: lockstep on sim time: the node's sim clock is set from each joint state's stamp
        #: (the plant publishes /clock(t_k) with that very time just before), so the node
        #: needs no /clock subscription of its own: one delivery less at every step
        self.drives_own_clock = self._lockstep and self._sim_time
        if self.drives_own_clock:
            # rclpy keeps a node's TimeSource in _time_source: detached, it drops its /clock
            # subscription and leaves the clock on sim time
            self._time_source.detach_node()
            self._set_sim_time = self.get_clock().set_ros_time_override
        validated_updates(self, self._names, 'controller', ControllerConfig, self._reconfigure)
        validated_updates(self, self._set_names, 'node', ControllerNodeSettings,
                          self._set_settings)
        self.add_post_set_parameters_callback(self._b0.show)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._entities: list[Any] = []
        self.get_logger().info(f'adaptive_controller: b0 = {self.cfg.b0:.6g}, v_form '
                               f'{self.cfg.v_form}, D term {self.cfg.robust.d_term}, sync '
                               f'{self.settings.sync}')
        start_managed(self, self.settings.autostart)

    # -- lifecycle -----------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """The topics and timers (the parameters were validated when they were set)."""
        self._create_interfaces()
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.loop.activate()
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self._lockstep:
            self.get_logger().warn('deactivate refused: in lockstep the plant waits for every '
                                   'command (it would stall); stop the loop instead')
            return TransitionCallbackReturn.FAILURE
        self._publish((self.loop.deactivate(),))
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._destroy_interfaces()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.loop.active and self._entities:
            self._publish((self.loop.deactivate(),))
        return TransitionCallbackReturn.SUCCESS

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        """~/reset: clear a latched ERROR and resume, or refuse with the reason."""
        response.success, response.message = self.loop.reset()
        return response

    def _destroy_interfaces(self) -> None:
        destroy_entities(self, self._entities)
        self._entities = []
        self.pub_cmd = self.pub_cmd_stamped = self.pub_forward = None

    def _create_interfaces(self) -> None:
        e = self._entities
        qos = stream_qos(self._lockstep, self.settings.loop_qos)
        st = self.settings
        ours = st.command_output != 'forward_command_controller'
        self.pub_cmd = (self.create_publisher(Float64, 'valve_command', qos)
                        if st.plain_command and ours else None)
        self.pub_cmd_stamped = (self.create_publisher(JointState, 'valve_command_stamped', qos)
                                if ours else None)
        # ros2_control's forward_command_controller subscribes with SystemDefaultsQoS (the
        # RMW's default reliability): reliable, so that a reader of either kind matches
        self.pub_forward = (self.create_publisher(Float64MultiArray, st.forward_command_topic,
                                                  FORWARD_QOS)
                            if st.command_output != 'pam_control' else None)
        self._joint_names = [self.settings.joint]
        # filled in place (below): a subscriber of this process gets a copy (intra-process)
        self.pub_state = reuses_message(
            self.create_publisher(JointTrajectory, 'controller_state', LOOP_QOS))
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._sub_js = self.create_subscription(JointState, 'joint_states', self._on_joint_state,
                                                qos)
        self._sub_applied = self._sub_applied_stamped = None
        if st.applied_input == 'valve_applied':
            self._sub_applied = self.create_subscription(Float64, 'valve_applied',
                                                         self._on_applied, qos)
        elif not math.isfinite(self.cfg.saturation.u_M):
            self.get_logger().warn('node.applied_input is command but controller.saturation.u_M '
                                   'is not known (inf): delta_u of (14) is 0, the saturation is '
                                   'not compensated')
        if not self._lockstep and st.applied_input == 'valve_applied':
            # wall mode: each applied value paired with the command it answers, by its stamp
            # (the plain one belongs to whichever command the valve had: mostly an earlier one)
            self._sub_applied_stamped = self.create_subscription(
                JointState, 'valve_applied_stamped', self._on_applied_stamped, qos)
        self._sub_ref = self.create_subscription(JointTrajectory, 'reference',
                                                 self._on_reference, qos)
        # controller_state: one message whose points are filled in place (publish serializes
        # at once, so reuse is safe, and building message objects is most of a step's cost;
        # marked above, so a message subscriber in a composed process gets a copy)
        self._state_msg = JointTrajectory(joint_names=list(SIGNAL_NAMES), points=[
            JointTrajectoryPoint() for _ in range(self.settings.state_batch)])
        self._batch = StateBatch(self.settings.state_batch)
        if not self.drives_own_clock:
            # lockstep on sim time reports at every whole second of sim time, from the step
            # (deterministic; rclpy's events executor misfires a sim-time timer whose clock is
            # set from callbacks: in a composed run it fired every few ms)
            e.append(self.create_timer(1.0, self._diagnostics))
        if not self._lockstep:
            e.append(self.create_timer(0.01, self.loop.watch_gap))
        e += [x for x in (self.pub_cmd, self.pub_cmd_stamped, self.pub_forward, self.pub_state,
                          self.pub_diag,
                          self._sub_js, self._sub_applied, self._sub_applied_stamped,
                          self._sub_ref) if x is not None]

    # -- parameters --------------------------------------------------------------------------
    def _reconfigure(self, cfg: ControllerConfig) -> None:
        """A validated runtime change: new gains, same state (r1, r2, estimates)."""
        self.settings.check_command_bound(cfg.v_limit, cfg.saturation.u_M)   # before a change
        self.cfg = dataclasses.replace(cfg, b0=resolve_b0(self._sc, cfg))
        self.loop.reconfigure(self.cfg)

    def _set_settings(self, s: ControllerNodeSettings) -> None:
        self.settings = s
        self.loop.set_settings(s)

    # -- messages in -------------------------------------------------------------------------
    def _on_applied_stamped(self, msg: JointState) -> None:
        if not self.loop.applied_input.paired and self._sub_applied is not None:
            self.destroy_subscription(self._sub_applied)    # the plain one is not needed now
            self._entities.remove(self._sub_applied)
            self._sub_applied = None
        self.loop.applied_stamped(stamp_ns(msg.header.stamp), msg.effort)

    def _on_applied(self, msg: Float64) -> None:
        self._publish(self.loop.applied(msg.data))

    def _on_reference(self, msg: JointTrajectory) -> None:
        self._publish(self.loop.reference(
            (t, p.positions, p.velocities, p.accelerations) for t, p in trajectory_points(msg)))

    def _on_joint_state(self, msg: JointState) -> None:
        # ROS time is the system clock unless use_sim_time: then time.time_ns() is the same
        # reading without building an rclpy Time (a few us on the hot path)
        now = 0 if self._lockstep else (
            self.get_clock().now().nanoseconds if self._sim_time else time.time_ns())
        self._publish(self.loop.joint_state(stamp_ns(msg.header.stamp), msg.name,
                                            msg.position, msg.velocity, now))

    # -- messages out ------------------------------------------------------------------------
    def _publish(self, results: tuple[StepResult, ...]) -> None:
        """Each step's command, stamped with the joint state it answers (and plain, if asked),
        then its signals into the controller_state batch."""
        for r in results:
            if self.drives_own_clock:
                self._set_sim_time(Time(nanoseconds=r.stamp_ns, clock_type=ClockType.ROS_TIME))
                if r.report_due:
                    self._diagnostics()
            # new messages: in a composed process the plant gets them as they are
            if self.pub_cmd_stamped is not None:
                m = JointState()
                set_stamp(m.header.stamp, r.stamp_ns)
                m.name = self._joint_names
                m.effort = array('d', (r.command,))
                self.pub_cmd_stamped.publish(m)
            if self.pub_cmd is not None:
                self.pub_cmd.publish(Float64(data=r.command))
            if self.pub_forward is not None:
                self.pub_forward.publish(Float64MultiArray(data=array('d', (r.command,))))
            # after the command: the state is off the loop's critical path
            if r.signals is None or self._batch.add(r.stamp_ns, r.signals):
                self.flush_state()

    def flush_state(self) -> None:
        """Publish the steps batched so far as one controller_state message."""
        t0_ns, rows = self._batch.take()
        n = len(rows)
        if not n:
            return
        m = self._state_msg
        set_stamp(m.header.stamp, t0_ns)
        for p, (d, sig) in zip(m.points, rows):
            p.positions = array('d', sig)      # the setter checks a list item by item
            set_stamp(p.time_from_start, d)
        if n == len(m.points):
            self.pub_state.publish(m)
        else:       # a partial batch (shutdown, divergence): only the steps filled
            self.pub_state.publish(JointTrajectory(header=m.header, joint_names=m.joint_names,
                                                   points=m.points[:n]))

    def close(self) -> None:
        """On shutdown: the last, partial batch of controller_state is published too."""
        if self.loop.steps:              # a controller that never stepped keeps the file as is
            self.loop.save_state()
        if not self._entities:           # not configured: no topic to publish on
            return
        try:
            self.flush_state()
            delivered(self, self.pub_state, self.pub_diag)
        except Exception as exc:  # noqa: BLE001 - a context already shut down: nothing to do
            self.get_logger().warn(f'last controller_state batch not published: {exc}')

    def _diagnostics(self) -> None:
        level, message, values = self.loop.report()
        self.pub_diag.publish(diagnostics(self, 'loop', self.settings.joint, level, message,
                                          values))


def _help() -> str:
    return usage('adaptive_controller', __doc__ or '')


def main(args: list[str] | None = None) -> int:
    """Entry point: ``ros2 run pam_control adaptive_controller``."""
    return spin(AdaptiveController, args, _help)


if __name__ == '__main__':
    raise SystemExit(main())
