"""excitation: the safe excitation experiment of the bring-up (core.bringup.excitation), in place
of the controller.

    ros2 run pam_control excitation --ros-args --params-file config/physical_sin.yaml \\
        -p excitation.form:=chirp -p excitation.amplitude:=0.5 -p excitation.v_limit:=3.0

Answers each ``joint_states`` (sensor_msgs/JointState, ``pam_joint``) with one command, as the
controller does: ``valve_command_stamped`` (sensor_msgs/JointState, the voltage in ``effort``,
stamped with the joint state it answers) and ``valve_command`` (std_msgs/Float64; unless
``node.plain_command`` is false). The experiment's time is the joint states' time since the
first one, so it runs the same in wall mode, in lockstep and on hardware. It ramps up from
``excitation.safe_voltage`` and back down to it, honours ``excitation.v_limit``, and beyond
``excitation.position_limit`` or ``velocity_limit`` commands the safe voltage at once and ends
(ERROR on /diagnostics, the reason logged). After the end it keeps answering with the safe
voltage until it is stopped: a valve driver's watchdog never sees a gap. ``/diagnostics`` (1 Hz)
says running, complete, or stopped and why.

A managed (lifecycle) node, like adaptive_controller: ``node.autostart`` (default true)
configures and activates it at start. Activate starts the experiment from its beginning (the
ramp up from the safe voltage); deactivate sends the safe voltage once and then nothing
(refused on sim time, in lockstep, where the plant waits for every command).

Record it like any run (``pam-run SCENARIO --excite --record``), then ``pam-identify BAG``.
"""

from __future__ import annotations

from array import array
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from pam_control.core.base import set_stamp, stamp_ns
from pam_control.core.bringup.excitation import ExcitationConfig, ExcitationLoop
from pam_control.core.config.registry import follows_lockstep
from pam_control.core.config.settings import ExcitationNodeSettings
from pam_control.nodes.common.lifecycle import (destroy_entities, guard_change_state, spin,
                                                start_managed)
from pam_control.nodes.common.messages import JOINT, diagnostics, stream_qos
from pam_control.nodes.common.parameters import declare_node, usage


class ExcitationNode(LifecycleNode):
    """Thin wrapper: joint state in, the experiment's command out; a managed node."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('excitation', **kwargs)     # kwargs: rclpy Node's
        guard_change_state(self)
        d = declare_node(self, 'excitation')
        self.cfg: ExcitationConfig = d.records['excitation']
        self.settings: ExcitationNodeSettings = d.records['node']
        #: the experiment and the rules on its inputs (core.bringup.excitation)
        self.loop = ExcitationLoop(self.cfg, JOINT)
        self._lockstep = follows_lockstep(self.get_parameter('use_sim_time').value)
        self._cmd = JointState(name=[JOINT])
        self._plain = Float64()
        self._entities: list[Any] = []
        self.pub_stamped: Any = None
        self.pub_plain: Any = None
        c = self.cfg
        self.get_logger().info(
            f'excitation: {c.form}, {c.amplitude} V around {c.safe_voltage} V, '
            f'{c.f_low}-{c.f_high} Hz, {c.duration} s (ramps {c.ramp_time} s); limits |v| <= '
            f'{c.v_limit} V, |x1| <= {c.position_limit} rad, |x2| <= {c.velocity_limit} rad/s')
        start_managed(self, self.settings.autostart)

    # -- lifecycle -----------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        qos = stream_qos(self._lockstep, self.settings.loop_qos)
        self.pub_stamped = self.create_publisher(JointState, 'valve_command_stamped', qos)
        self.pub_plain = (self.create_publisher(Float64, 'valve_command', qos)
                          if self.settings.plain_command else None)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        sub = self.create_subscription(JointState, 'joint_states', self._on_joint_state, qos)
        timer = self.create_timer(1.0, self._diagnostics)
        self._entities = [x for x in (self.pub_stamped, self.pub_plain, self.pub_diag, sub,
                                      timer) if x is not None]
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.loop.activate()
        self._log()
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self._lockstep:
            self.get_logger().warn('deactivate refused: in lockstep the plant waits for every '
                                   'command (it would stall); stop the run instead')
            return TransitionCallbackReturn.FAILURE
        self._safe_once()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        destroy_entities(self, self._entities)
        self._entities = []
        self.pub_stamped = self.pub_plain = None
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.loop.active and self._entities:
            self._safe_once()
        return TransitionCallbackReturn.SUCCESS

    def _safe_once(self) -> None:
        """Disarmed: the safe voltage once (stamped with the newest joint state), then none."""
        v = self.loop.deactivate()
        set_stamp(self._cmd.header.stamp, self.loop.last_ns or 0)
        self._send(v)
        self.get_logger().info(f'deactivated: safe voltage {v} V, then no command')

    def _send(self, v: float) -> None:
        self._cmd.effort = array('d', (v,))
        self.pub_stamped.publish(self._cmd)
        if self.pub_plain is not None:
            self._plain.data = v
            self.pub_plain.publish(self._plain)

    def _log(self) -> None:
        """What the loop asks to log. One call a severity: rclpy ties a call site to the
        severity of its first call ("Logger severity cannot be changed between calls")."""
        logs = self.loop.take_log()
        if not logs:                # the common case, at every joint state
            return
        log = self.get_logger()
        for level, message in logs:
            if level == 'error':
                log.error(message)
            elif level == 'warn':
                log.warn(message)
            else:
                log.info(message)

    def _on_joint_state(self, msg: JointState) -> None:
        v = self.loop.joint_state(stamp_ns(msg.header.stamp), msg.name, msg.position,
                                  msg.velocity)
        if v is not None:
            self._cmd.header.stamp = msg.header.stamp
            self._send(v)
        self._log()

    def _diagnostics(self) -> None:
        level, message, values = self.loop.health()
        self.pub_diag.publish(diagnostics(self, 'experiment', JOINT, level, message, values))


def _help() -> str:
    return usage('excitation', __doc__ or '')


def main(args: list[str] | None = None) -> int:
    """Entry point: ``ros2 run pam_control excitation``."""
    return spin(ExcitationNode, args, _help)


if __name__ == '__main__':
    raise SystemExit(main())
