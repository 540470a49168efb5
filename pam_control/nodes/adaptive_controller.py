"""adaptive_controller: the paper's controller (core.controller) on each JointState.

Subscribes ``joint_states`` (sensor_msgs/JointState, ``pam_joint``), ``valve_applied``
(std_msgs/Float64, V: what the valve really applied, for delta_u = u - v) and ``reference``
(trajectory_msgs/JointTrajectory: a window of samples of y_r, y_r_dot, y_r_ddot, each at
header.stamp + time_from_start). Publishes ``valve_command_stamped`` (sensor_msgs/JointState,
``pam_joint``, the voltage in ``effort``, header.stamp = the stamp of the joint state it answers,
so a driver can reject an old one), ``valve_command`` (std_msgs/Float64, V; unless
``node.plain_command`` is false),
``controller_state`` (trajectory_msgs/JointTrajectory whose ``joint_names`` list the signals of
:class:`pam_control.core.controller.Signals` and whose points hold their values at every control
step, ``state_batch`` steps per message, each point at header.stamp + time_from_start = the
joint state's stamp: self-describing, recordable, and one publish per batch instead of one per
step) and ``/diagnostics`` (1 Hz).

After an input gap (stamps more than ``node.gap_periods`` control periods apart) it resumes
without integrating (14) and (28) across the gap and takes delta_u = 0 for as many steps: r1, r2
and the estimates go on from where they were. The start of a gap is logged when it starts.

Never publishes a NaN: a JointState that is stale, out of order, non-finite or has wrong-length
arrays is dropped (WARN, throttled log); a diverged loop (state or r1, r2, v beyond their
bounds, or a numerical error) latches ERROR and commands ``safe_voltage``. With a known valve
bound (``controller.saturation.u_M``) it reports the margin to the recoverable region of (48)
every second: WARN under ``node.margin_warn``, ERROR once the state has left it, and then the
``node.unrecoverable_action``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from array import array
from bisect import bisect_left, bisect_right
from collections import deque
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pam_control.bag_io import stamp_ns, trajectory_points
from pam_control.core.controller import (SIGNAL_NAMES, AdaptiveBacksteppingController,
                                         ControllerConfig, project)
from pam_control.core.errors import NumericalError
from pam_control.core.latch import LatchDetector
from pam_control.core.runtime import ControllerNodeSettings
from pam_control.core.scenario import load_scenario, resolve_b0
from pam_control.nodes.common import (DEFAULT_SCENARIO, JOINT, LOOP_QOS, accept_ros_typing,
                                      declare_record, known_parameter_names, load_node_scenario,
                                      parameter_overrides, rebuild, spin, stream_qos, usage,
                                      validated_updates, warn_unknown_parameters)
from pam_control.nodes.intra import reuses_message

_B0, _B0_SOURCE = 'controller.b0', 'controller.b0_source'


def _b0_overrides(node: Node) -> None:
    """Overrides in the YAML shorthand of scenario files: ``controller.b0: plant`` is a
    b0_source; a number for controller.b0 with no b0_source selects "value"."""
    ov = parameter_overrides(node)
    b0 = ov.get(_B0)
    if b0 is None:
        return
    word = b0.type_ == Parameter.Type.STRING
    if word:
        try:
            float(b0.value)
            word = False
        except ValueError:
            pass
    if word:
        del ov[_B0]
        ov.setdefault(_B0_SOURCE, Parameter(_B0_SOURCE, value=b0.value))
    elif _B0_SOURCE not in ov:
        ov[_B0_SOURCE] = Parameter(_B0_SOURCE, value='value')


class AdaptiveController(Node):
    """Thin wrapper: read the message, call the core, fill the message."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('adaptive_controller', **kwargs)     # kwargs: rclpy Node's
        sc = load_node_scenario(self)
        self._sc = sc
        _b0_overrides(self)
        # controller.b0 shows the b0 in use, whatever its source
        self._names = declare_record(self, dataclasses.replace(sc.controller, b0=resolve_b0(sc)),
                                     'controller')
        values = {n: self.get_parameter(n).value for n in self._names}
        cfg: ControllerConfig = rebuild(ControllerConfig, self._names, 'controller', values)
        self.cfg = dataclasses.replace(cfg, b0=resolve_b0(sc, cfg))
        if self.cfg.b0 != cfg.b0:
            self.set_parameters([Parameter(_B0, value=self.cfg.b0)])
        self._set_names = declare_record(self, ControllerNodeSettings(), 'node')
        self.settings: ControllerNodeSettings = rebuild(
            ControllerNodeSettings, self._set_names, 'node',
            {n: self.get_parameter(n).value for n in self._set_names})
        self.ctrl = AdaptiveBacksteppingController(self.cfg, self.cfg.b0)
        if self.settings.warm_start:
            self._warm_start()
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        self._lockstep = self.settings.sync == 'lockstep'        # read-only: fixed
        #: lockstep on sim time: the node's sim clock is set from each joint state's stamp
        #: (the plant publishes /clock(t_k) with that very time just before), so the node
        #: needs no /clock subscription of its own: one delivery less at every step
        self.drives_own_clock = self._lockstep and self._sim_time
        if self.drives_own_clock:
            # rclpy keeps a node's TimeSource in _time_source: detached, it drops its /clock
            # subscription and leaves the clock on sim time
            self._time_source.detach_node()
            self._set_sim_time = self.get_clock().set_ros_time_override
        self._syncing_b0 = False
        accept_ros_typing(self, then=self._b0_selects_value)
        warn_unknown_parameters(self, known_parameter_names(sc))
        validated_updates(self, self._names, 'controller', ControllerConfig, self._reconfigure)
        validated_updates(self, self._set_names, 'node', ControllerNodeSettings,
                          self._set_settings)
        self.add_post_set_parameters_callback(self._show_b0)

        # reference windows, newest last: (sample times [ns], samples (y_r, y_r_dot, y_r_ddot))
        self._windows: deque[tuple[list[int], list[tuple[float, float, float]]]] = deque(
            maxlen=8)
        self._u: float | None = None
        #: wall mode: the commands sent, by the stamp they answer, for pairing the applied ones
        self._sent: dict[int, float] = {}
        self._sent_order: deque[int] = deque()
        #: the levels the valve was last seen to clip at (from paired values), [V]
        self._clip = (-math.inf, math.inf)
        self._pair: tuple[float, float] | None = None   # (command, applied): the newest pair
        self._paired = False                  # applied values come stamped: pairs are used
        self._n_plain = 0                     # plain valve_applied values received
        self._n_applied = 0
        self._n_steps = 0
        self._pending: deque[JointState] = deque()
        self._last_stamp: int | None = None
        self._diverged: str | None = None
        self._rejected = 0
        self._rejected_window = 0
        self._clamped = 0
        self._sat_window: deque[bool] = deque(maxlen=1000)
        self._last_warn = 0.0
        self._last_sig: Any = None
        self._margin_min = 1.0          # over the diagnostics window
        self._outside = 0               # steps outside the region, in the window
        self._outside_total = 0
        self._filtered = 0              # steps the remedy changed the command, in the window
        self._off_grid_warned = False
        s = self.settings
        self._latch = LatchDetector(s.latch_timeout, s.latch_velocity, s.latch_error)

        # gaps in the input (bumpless recovery) and the clocks of the two machines
        self._period: float | None = None     # the control period, from the stamps
        self._hold = 0                        # steps left with delta_u = 0 after a gap
        self._hold_until = 0.0                # ... and until this time (monotonic)
        self._last_rx = time.monotonic()      # when the last step ran (a joint state was used)
        self._last_js = self._last_rx         # when the last joint state arrived
        self._in_gap = False
        self._gaps = 0
        self._gaps_window = 0
        self._offset_max = 0.0                # largest |clock - stamp| in the window [s]

        qos = stream_qos(self._lockstep, self.settings.loop_qos)
        self.pub_cmd = (self.create_publisher(Float64, 'valve_command', qos)
                        if self.settings.plain_command else None)
        self.pub_cmd_stamped = self.create_publisher(JointState, 'valve_command_stamped', qos)
        self._joint_names = [JOINT]
        # filled in place (below): a subscriber of this process gets a copy (intra-process)
        self.pub_state = reuses_message(
            self.create_publisher(JointTrajectory, 'controller_state', LOOP_QOS))
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(JointState, 'joint_states', self._on_joint_state, qos)
        self._sub_applied = self.create_subscription(Float64, 'valve_applied', self._on_applied,
                                                     qos)
        if not self._lockstep:
            # wall mode: each applied value paired with the command it answers, by its stamp
            # (the plain one belongs to whichever command the valve had: mostly an earlier one)
            self.create_subscription(JointState, 'valve_applied_stamped',
                                     self._on_applied_stamped, qos)
        self.create_subscription(JointTrajectory, 'reference', self._on_reference, qos)
        # controller_state: one message whose points are filled in place (publish serializes
        # at once, so reuse is safe, and building message objects is most of a step's cost;
        # marked above, so a message subscriber in a composed process gets a copy)
        self._state_msg = JointTrajectory(joint_names=list(SIGNAL_NAMES), points=[
            JointTrajectoryPoint() for _ in range(self.settings.state_batch)])
        self._n_batch = 0
        self._batch_ns = 0
        self._diag_prev = (time.monotonic(), 0)
        if self.drives_own_clock:
            # lockstep on sim time: /diagnostics at every whole second of sim time, from the
            # step (deterministic; rclpy's events executor misfires a sim-time timer whose clock
            # is set from callbacks: in a composed run it fired every few ms)
            self._next_diag_ns: int | None = 1_000_000_000
        else:
            self._next_diag_ns = None
            self.create_timer(1.0, self._diagnostics)
        if not self._lockstep:
            self.create_timer(0.01, self._watch_gap)
        self.get_logger().info(f'adaptive_controller: b0 = {self.ctrl.b0:.6g}, v_form '
                               f'{self.cfg.v_form}, D term {self.cfg.robust.d_term}, sync '
                               f'{self.settings.sync}')

    # -- warm restart ------------------------------------------------------------------------
    def _warm_start(self) -> None:
        """The estimates of the last run, from node.state_file; a cold start, said in the log,
        when there is none or it is not valid."""
        path = self.settings.state_file
        if not path:
            self.get_logger().warn('node.warm_start needs node.state_file; starting cold')
            return
        try:
            with open(path) as fh:
                saved = json.load(fh)
            est = [float(saved[k]) for k in ('d1_hat', 'd2_hat', 'D_hat')]
            if not all(math.isfinite(x) for x in est) or est[2] < 0.0:
                raise ValueError(f'not finite, or D_hat < 0: {est}')
        except FileNotFoundError:
            self.get_logger().info(f'warm start: no {path} yet; starting from '
                                   'controller.initial')
            return
        except (OSError, ValueError, KeyError, TypeError) as exc:
            self.get_logger().error(f'warm start: {path} is not a valid state file ({exc}); '
                                    'starting from controller.initial')
            return
        c = self.ctrl
        c.d1_hat, c.d2_hat, c.D_hat = project(self.cfg, *est)
        self.get_logger().info(f'warm start from {path}: d1_hat = {c.d1_hat:.6g}, d2_hat = '
                               f'{c.d2_hat:.6g}, D_hat = {c.D_hat:.6g} (saved at '
                               f'{saved.get("saved_at", "?")})')

    def save_state(self) -> None:
        """Write the estimates to node.state_file (if set), atomically."""
        path = self.settings.state_file
        if not path:
            return
        c = self.ctrl
        data = {'d1_hat': c.d1_hat, 'd2_hat': c.d2_hat, 'D_hat': c.D_hat,
                'steps': self._n_steps, 'saved_at': time.strftime('%Y-%m-%dT%H:%M:%S%z')}
        tmp = f'{path}.tmp'
        try:
            with open(tmp, 'w') as fh:
                json.dump(data, fh)
            os.replace(tmp, path)
        except OSError as exc:
            self.get_logger().warn(f'state not saved to {path}: {exc}')

    def _b0_selects_value(self, params: list[Parameter]) -> list[Parameter]:
        """Setting controller.b0 alone selects it: b0_source becomes "value"."""
        names = {p.name for p in params}
        if (_B0 in names and _B0_SOURCE not in names and not self._syncing_b0
                and self.cfg.b0_source != 'value'):
            return [*params, Parameter(_B0_SOURCE, value='value')]
        return params

    def _show_b0(self, params: list[Parameter]) -> None:
        """After b0_source changed to plant or eq9: controller.b0 shows the b0 now in use."""
        if any(p.name == _B0_SOURCE for p in params) and self.cfg.b0_source != 'value' \
                and self.get_parameter(_B0).value != self.cfg.b0:
            self._syncing_b0 = True
            try:
                self.set_parameters([Parameter(_B0, value=self.cfg.b0)])
            finally:
                self._syncing_b0 = False

    def _reconfigure(self, cfg: ControllerConfig) -> None:
        """A validated runtime change: new gains, same state (r1, r2, estimates)."""
        cfg = dataclasses.replace(cfg, b0=resolve_b0(self._sc, cfg))
        old = self.ctrl
        new = AdaptiveBacksteppingController(cfg, cfg.b0)
        new.r1, new.r2 = old.r1, old.r2
        new.d1_hat, new.d2_hat, new.D_hat = old.d1_hat, old.d2_hat, old.D_hat
        new._prev = old._prev
        new._v_sent = old._v_sent
        if cfg.saturation.u_M == old.cfg.saturation.u_M:
            new.u_M_known = old.u_M_known         # what the valve has shown so far
        self.cfg, self.ctrl = cfg, new

    def _set_settings(self, s: ControllerNodeSettings) -> None:
        self.settings = s
        la = self._latch
        la.timeout, la.velocity, la.error = s.latch_timeout, s.latch_velocity, s.latch_error

    # -- inputs ------------------------------------------------------------------------------
    def _on_applied_stamped(self, msg: JointState) -> None:
        """The valve's applied voltage and the stamp of the command it answers: paired with
        that command, it says whether the valve saturated and at which level."""
        if not self._paired:
            self._paired = True
            self.destroy_subscription(self._sub_applied)    # the plain one is not needed now
            self._u = None
        ns = stamp_ns(msg.header.stamp)
        v = self._sent.get(ns)
        if v is None or len(msg.effort) != 1:
            return            # the safe voltage, or not a command of ours (or forgotten)
        u = msg.effort[0]
        if not math.isfinite(u):
            self._reject('non-finite valve_applied_stamped')
            return
        tol = 1e-9 * max(1.0, abs(u))
        lo, hi = self._clip
        if u < v - tol:
            hi = u                        # the valve applied less: it clips from above at u
        elif u > v + tol:
            lo = u
        else:                             # applied as asked: no clip within |v|
            hi, lo = max(hi, v), min(lo, v)
        self._clip = (lo, hi)
        self._pair = (v, u)
        self._sat_window.append(abs(u - v) > tol)

    def _applied_estimate(self) -> float | None:
        """Wall mode, paired: what the valve applies of the last command, at the levels it was
        last seen to clip at (None before any command)."""
        if self._last_sig is None:
            return None
        lo, hi = self._clip
        return min(max(self._last_sig.v_cmd, lo), hi)

    def _on_applied(self, msg: Float64) -> None:
        self._n_plain += 1
        if self._n_plain == 2000 and not self._lockstep:
            self.get_logger().warn(
                'valve_applied comes without valve_applied_stamped: delta_u of (14) pairs each '
                'applied value with the last command, which the valve may not have applied yet '
                '(a driver should publish the stamped one: docs/nodes.md, valve-driver '
                'contract)')
        if math.isfinite(msg.data):
            self._u = msg.data
        else:
            self._reject('non-finite valve_applied')
        self._n_applied += 1
        self._drain()

    def _on_reference(self, msg: JointTrajectory) -> None:
        if not msg.points:
            self._reject('reference without points')
            return
        times: list[int] = []
        values: list[tuple[float, float, float]] = []
        for t, p in trajectory_points(msg):
            if not (len(p.positions) == len(p.velocities) == len(p.accelerations) == 1):
                self._reject('reference point needs one position, velocity and acceleration')
                return
            ref = (p.positions[0], p.velocities[0], p.accelerations[0])
            if not all(math.isfinite(v) for v in ref):
                self._reject('non-finite reference')
                return
            if times and t <= times[-1]:
                self._reject('reference points not in increasing time order')
                return
            times.append(t)
            values.append(ref)
        self._windows.append((times, values))
        if self.settings.sync == 'lockstep':
            self._drain()

    def _on_joint_state(self, msg: JointState) -> None:
        self._last_js = time.monotonic()
        if self.settings.sync == 'lockstep':
            self._pending.append(msg)
            self._drain()
        else:
            self._process(msg, self._held_reference(msg),
                          self._applied_estimate() if self._paired else self._u)

    def _held_reference(self, msg: JointState) -> tuple[float, float, float] | None:
        """Wall mode: the newest reference sample at or before the joint state's stamp, carried
        to that stamp by its own derivatives (second-order hold, at most 0.1 s)."""
        if not self._windows:
            return None
        key = stamp_ns(msg.header.stamp)
        # the newest window that has begun by the stamp, else the oldest one held
        times, values = next((w for w in reversed(self._windows) if key >= w[0][0]),
                             self._windows[0])
        i = max(bisect_right(times, key) - 1, 0)
        if abs(key - times[i]) > 100_000_000:
            return None             # no window within 0.1 s of the stamp: none is current
        dt = (key - times[i]) * 1e-9
        y, yd, ydd = values[i]
        return y + dt * (yd + 0.5 * dt * ydd), yd + dt * ydd, ydd

    def _match(self, key: int) -> tuple[float, float, float] | None:
        """Lockstep: the reference sample stamped within 1 us of ``key`` (stamps are rounded to
        the nanosecond on both sides)."""
        for times, values in reversed(self._windows):
            i = bisect_left(times, key - 1000)
            if i < len(times) and times[i] - key <= 1000:
                return values[i]
        return None

    def _drain(self) -> None:
        """Lockstep: step every pending JointState whose reference and applied u are here."""
        while self._pending:
            msg = self._pending[0]
            key = stamp_ns(msg.header.stamp)
            # the plant publishes one valve_applied per step, before joint_states: step k needs
            # the (k+1)-th, which carries the u of the last period
            if self._n_applied <= self._n_steps:
                return
            ref = self._match(key)
            if ref is None:
                if any(w[0][0] <= key <= w[0][-1] for w in self._windows):
                    # covered, but no sample on this step: point_period does not divide the
                    # control period; hold the sample before it (deterministic, not exact)
                    if not self._off_grid_warned:
                        self._off_grid_warned = True
                        self.get_logger().warn(
                            'reference samples do not fall on the control steps: set the '
                            "reference's node.point_period to the control period for exact "
                            'samples; holding the nearest earlier one')
                elif self._windows and self._windows[-1][0][0] > key + 1000:
                    # a newer window starts after this step: its sample was lost (a window sent
                    # before discovery completed); hold the nearest one rather than stall
                    self._reject('no reference sample for this step; held the nearest')
                else:
                    return
                ref = self._held_reference(msg)
            self._pending.popleft()
            self._process(msg, ref, self._u)

    # -- the step ----------------------------------------------------------------------------
    def _process(self, msg: JointState, ref: tuple[float, float, float] | None,
                 u: float | None) -> None:
        x = self._validate(msg)
        if x is None:
            return
        if ref is None:
            self._reject('no current reference (none yet, or none within 0.1 s of the joint '
                         "state's stamp)")
            return
        x1, x2, ns = x
        if self.drives_own_clock:
            self._set_sim_time(Time(nanoseconds=ns, clock_type=ClockType.ROS_TIME))
        s = self.settings
        if self._in_gap:
            self._in_gap = False
            quiet = time.monotonic() - self._last_rx
            self.get_logger().info(f'inputs back after {quiet:.3f} s; resuming with r1, '
                                   'r2 and the estimates of before the gap')
        self._last_rx = time.monotonic()
        if self._last_stamp is None:
            dt = 0.0
        else:
            dt = (ns - self._last_stamp) * 1e-9
            p = self._period
            if p is not None and dt > s.gap_periods * p:
                # bumpless: no Euler step of (14), (28) across the gap, and no delta_u of the
                # safe voltage the plant applied meanwhile
                self.ctrl.resume()
                # delta_u = 0 for gap_periods steps and twice that in time: samples queued
                # during the gap come in a burst, and the plant applies our commands (and
                # valve_applied shows them) only once fresh ones reach it
                self._hold = int(math.ceil(s.gap_periods))
                self._hold_until = time.monotonic() + 2.0 * s.gap_periods * p
                dt = p
            else:
                self._period = dt if p is None else 0.99 * p + 0.01 * dt
                if dt < s.dt_min or dt > s.dt_max:
                    self._clamped += 1
                    dt = min(max(dt, s.dt_min), s.dt_max)
        self._last_stamp = ns
        if self._next_diag_ns is not None and ns >= self._next_diag_ns:
            self._next_diag_ns = (ns // 1_000_000_000 + 1) * 1_000_000_000
            self._diagnostics()
        self._n_steps += 1
        if self._hold or (self._hold_until and time.monotonic() < self._hold_until):
            self._hold = max(self._hold - 1, 0)
            u = None                        # delta_u = 0 until the valve shows our commands
        if self._diverged is None:
            try:
                sig = self.ctrl.step(x1, x2, ref[0], ref[1], ref[2], u, dt)
            except NumericalError as exc:
                self._diverge(f'numerical error: {exc}')
                sig = None
            if sig is not None:
                s = self.settings
                if not (abs(x1) < s.state_bound and abs(x2) < s.state_bound):
                    self._diverge(f'state left its bound {s.state_bound}: x1={x1:.4g}, '
                                  f'x2={x2:.4g}')
                elif not (abs(sig.r1) < s.signal_bound and abs(sig.r2) < s.signal_bound
                          and abs(sig.v) < s.signal_bound):
                    self._diverge(f'r1, r2 or v left its bound {s.signal_bound}')
                m = sig.margin
                if m < self._margin_min:
                    self._margin_min = m
                if m < 0.0:
                    self._left_region(m, x1, x2)
                if self.ctrl.filter_active:
                    self._filtered += 1
        else:
            sig = None
        if sig is None or self._diverged is not None:
            self._command(msg, self.settings.safe_voltage)
            self.flush_state()
            return
        self._command(msg, sig.v_cmd)
        if u is not None and self._last_sig is not None and not self._paired:
            # lockstep, or a driver without stamps: u answers the last step's command
            self._sat_window.append(abs(u - self._last_sig.v_cmd) > 1e-9 * max(1.0, abs(u)))
        la = self._latch
        # a moving joint cannot be pinned: only a still one (or a stretch to end) is checked
        if self._last_sig is not None and (abs(x2) < la.velocity or la.since is not None):
            # a command and what the valve applied of it: the newest pair (wall mode), or u
            # and the last step's command
            cmd, app = (self._pair if self._paired and self._pair is not None
                        else (self._last_sig.v_cmd, u))
            was = la.latched
            if la.update(ns * 1e-9, x2, sig.e, cmd, app, self.cfg.v_limit):
                self._latched(x1, x2, sig.e, cmd, app)
            elif was and not la.latched:
                self.get_logger().info(f'end-stop latch cleared: the joint moves or the valve '
                                       f'is no longer saturated (x1={x1:.4g}, x2={x2:.4g})')
        self._last_sig = sig
        # after the command: the state is off the loop's critical path
        if not self._n_batch:
            self._batch_ns = ns
        d = ns - self._batch_ns
        p = self._state_msg.points[self._n_batch]
        p.positions = array('d', sig)      # the setter checks a list item by item
        p.time_from_start.sec, p.time_from_start.nanosec = divmod(d, 1_000_000_000)
        self._n_batch += 1
        if self._n_batch >= len(self._state_msg.points):
            self.flush_state()

    def _command(self, answered: JointState, v: float) -> None:
        """Publish v, stamped with the joint state it answers (and plain, if asked)."""
        # new messages: in a composed process the plant gets them as they are (intra-process)
        m = JointState()
        m.header.stamp = answered.header.stamp
        m.name = self._joint_names
        m.effort = array('d', (v,))
        self.pub_cmd_stamped.publish(m)
        if not self._lockstep:           # for pairing the applied values (a second's worth)
            ns = stamp_ns(answered.header.stamp)
            self._sent[ns] = v
            self._sent_order.append(ns)
            if len(self._sent_order) > 1000:
                self._sent.pop(self._sent_order.popleft(), None)
        if self.pub_cmd is not None:
            self.pub_cmd.publish(Float64(data=v))

    def _watch_gap(self) -> None:
        """Wall mode, 100 Hz: the start of an input gap is logged when it starts, not after."""
        if self._in_gap or self._period is None:
            return
        quiet = time.monotonic() - self._last_rx
        if quiet > max(self.settings.gap_periods * self._period, 0.02):
            self._in_gap = True
            self._gaps += 1
            self._gaps_window += 1
            self.get_logger().warn(f'input gap: {self._missing()} for {quiet:.3f} s (last '
                                   f'step at stamp {(self._last_stamp or 0) * 1e-9:.3f} s); '
                                   "the plant's watchdog will apply its safe voltage")

    def _missing(self) -> str:
        """What a gap lacks: the joint states, or (they arrive, no step runs) the reference."""
        fresh = time.monotonic() - self._last_js < max(self.settings.gap_periods
                                                       * (self._period or 0.0), 0.02)
        return 'no current reference (joint_states arrive)' if fresh else 'no joint_states'

    def flush_state(self) -> None:
        """Publish the steps batched so far as one controller_state message."""
        n = self._n_batch
        if not n:
            return
        m = self._state_msg
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(self._batch_ns, 1_000_000_000)
        self._n_batch = 0
        if n == len(m.points):
            self.pub_state.publish(m)
        else:       # a partial batch (shutdown, divergence): only the steps filled
            self.pub_state.publish(JointTrajectory(header=m.header, joint_names=m.joint_names,
                                                   points=m.points[:n]))

    def close(self) -> None:
        """On shutdown: the last, partial batch of controller_state is published too."""
        if self._n_steps:                # a controller that never stepped keeps the file as is
            self.save_state()
        try:
            self.flush_state()
        except Exception as exc:  # noqa: BLE001 - a context already shut down: nothing to do
            self.get_logger().warn(f'last controller_state batch not published: {exc}')

    def _validate(self, msg: JointState) -> tuple[float, float, int] | None:
        try:
            i = msg.name.index(JOINT)
        except ValueError:
            self._reject(f'joint_states without {JOINT!r}')
            return None
        n = len(msg.name)
        if len(msg.position) != n or len(msg.velocity) != n:
            self._reject('joint_states arrays of the wrong length')
            return None
        x1, x2 = msg.position[i], msg.velocity[i]
        if not (math.isfinite(x1) and math.isfinite(x2)):
            self._reject('non-finite joint state')
            return None
        ns = stamp_ns(msg.header.stamp)
        if self._last_stamp is not None and ns <= self._last_stamp:
            self._reject('out-of-order or repeated joint_states stamp')
            return None
        if self._lockstep:
            # sim time moves only when the loop moves: a lockstep sample cannot be stale
            return x1, x2, ns
        # ROS time is the system clock unless use_sim_time: then time.time_ns() is the same
        # reading without building an rclpy Time (a few us on the hot path)
        now = (self.get_clock().now().nanoseconds if self._sim_time else time.time_ns())
        age = now - ns
        if abs(age) > self._offset_max * 1e9:
            self._offset_max = abs(age) * 1e-9
        if age > self.settings.stale_timeout * 1e9:
            self._reject(f'stale joint_states ({age * 1e-9:.3f} s old)')
            return None
        return x1, x2, ns

    def _reject(self, why: str) -> None:
        self._rejected += 1
        self._rejected_window += 1
        now = time.monotonic()
        if now - self._last_warn > 1.0:      # throttled: one line a second at most
            self._last_warn = now
            self.get_logger().warn(f'input not used: {why} ({self._rejected} so far)')

    def _left_region(self, m: float, x1: float, x2: float) -> None:
        """A step outside the recoverable region (margin < 0): logged once per diagnostics
        window, counted every step."""
        if not self._outside:
            r = self.ctrl.region
            why = (f'state left the recoverable region of (48) (margin {m:.3g}, |w x| with w = '
                   f'[{r.w1:.4g}, {r.w2:.4g}] against {r.bound:.4g}, x1={x1:.4g}, '
                   f'x2={x2:.4g}): no input within u_M = {self.ctrl.u_M_known:.4g} V brings it '
                   f'back for sure' if r.kind == 'strip' else
                   f'the recoverable region is {r.kind}: the disturbance bound is at least '
                   f'b0 u_M')
            if self.settings.unrecoverable_action == 'safe_voltage':
                self._diverge(why)
            else:
                self.get_logger().error(why)
        self._outside += 1
        self._outside_total += 1

    def _latched(self, x1: float, x2: float, e: float, v_cmd: float, u: float | None) -> None:
        """The end-stop latch engaged: log why, and act per node.latch_action."""
        s = self.settings
        why = (f'end-stop latch: the joint has been still (|x2| < {s.latch_velocity} rad/s) for '
               f'{s.latch_timeout} s at x1={x1:.4g} rad, {abs(e):.3g} rad from the reference, '
               f'while the valve is saturated toward it (command {v_cmd:.4g} V, applied '
               f'{"?" if u is None else f"{u:.4g}"} V): an end stop, an obstacle, or a valve '
               'that cannot give the force')
        if s.latch_action == 'safe_voltage':
            self._diverge(why)
        else:
            self.get_logger().error(f'{why}; node.latch_action is report: still controlling')

    def _diverge(self, why: str) -> None:
        if self._diverged is None:
            self._diverged = why
            self.get_logger().error(f'diverged: {why}; commanding safe voltage '
                                    f'{self.settings.safe_voltage} V from now on')

    # -- diagnostics -------------------------------------------------------------------------
    def _diagnostics(self) -> None:
        if self._n_steps:
            self.save_state()
        now = time.monotonic()
        t0, n0 = self._diag_prev
        rate = (self._n_steps - n0) / max(now - t0, 1e-9)
        self._diag_prev = (now, self._n_steps)
        a = self.cfg.adaptation
        c = self.ctrl
        drift = max(abs(c.d1_hat - a.d10), abs(c.d2_hat - a.d20), abs(c.D_hat - a.D0))
        sat_frac = sum(self._sat_window) / len(self._sat_window) if self._sat_window else 0.0
        st = DiagnosticStatus(name='adaptive_controller: loop', hardware_id='pam_joint')
        m_min = self._margin_min if self._n_steps != n0 else (
            self._last_sig.margin if self._last_sig is not None else 1.0)
        if self._diverged is not None:
            st.level, st.message = DiagnosticStatus.ERROR, f'diverged: {self._diverged}'
        elif self._latch.latched:
            st.level = DiagnosticStatus.ERROR
            st.message = ('end-stop latch: the joint is still while the valve is saturated '
                          'toward the reference')
        elif m_min < 0.0:
            st.level = DiagnosticStatus.ERROR
            st.message = (f'outside the recoverable region (margin {m_min:.3g}): no input '
                          'within u_M brings the state back for sure')
        elif self._in_gap:
            st.level = DiagnosticStatus.WARN
            st.message = (f'input gap: {self._missing()} for '
                          f'{time.monotonic() - self._last_rx:.2f} s')
        elif self._rejected_window:
            st.level = DiagnosticStatus.WARN
            st.message = f'{self._rejected_window} inputs not used in the last second'
        elif self._offset_max > self.settings.clock_offset_warn:
            st.level = DiagnosticStatus.WARN
            st.message = (f'joint_states stamps differ from this clock by up to '
                          f'{1e3 * self._offset_max:.1f} ms: synchronise the clocks (chrony, '
                          'PTP) or look for a delay')
        elif self._gaps_window:
            st.level = DiagnosticStatus.WARN
            st.message = f'{self._gaps_window} input gaps in the last second'
        elif m_min < self.settings.margin_warn:
            st.level = DiagnosticStatus.WARN
            st.message = f'near the edge of the recoverable region (margin {m_min:.3g})'
        elif drift > self.settings.drift_warn:
            st.level, st.message = DiagnosticStatus.WARN, f'estimate drift {drift:.3g}'
        elif self._n_steps == n0:
            st.level, st.message = DiagnosticStatus.WARN, 'no joint_states in the last second'
        else:
            st.level, st.message = DiagnosticStatus.OK, 'tracking'
        rejected_window, gaps_window = self._rejected_window, self._gaps_window
        offset = self._offset_max
        self._rejected_window = self._gaps_window = 0
        self._offset_max = 0.0
        margin_now = self._last_sig.margin if self._last_sig is not None else 1.0
        sat_values = (('recoverable_region', c.region.kind),
                      ('recoverable_margin', f'{margin_now:.4g}'),
                      ('recoverable_margin_min', f'{m_min:.4g}'),
                      ('steps_outside_region', self._outside_total),
                      ('u_M_known', f'{c.u_M_known:.6g}'),
                      ('remedy', self.cfg.saturation.remedy),
                      ('remedy_active_steps', self._filtered))
        if self._last_sig is not None:
            self._margin_min = margin_now
        self._outside = 0
        self._filtered = 0
        st.values = [KeyValue(key=k, value=str(v)) for k, v in sat_values + (
            ('loop_rate_hz', f'{rate:.1f}'), ('steps', self._n_steps),
            ('saturation_fraction', f'{sat_frac:.3f}'), ('rejected_inputs', self._rejected),
            ('rejected_inputs_window', rejected_window), ('input_gaps', self._gaps),
            ('input_gaps_window', gaps_window), ('stamp_offset_max_ms', f'{1e3 * offset:.3f}'),
            ('dt_clamped', self._clamped), ('estimate_drift', f'{drift:.4g}'),
            ('d1_hat', f'{c.d1_hat:.6g}'), ('d2_hat', f'{c.d2_hat:.6g}'),
            ('D_hat', f'{c.D_hat:.6g}'), ('diverged', self._diverged or 'no'),
            ('latched', 'yes' if self._latch.latched else 'no'),
            ('latch_events', self._latch.events))]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(arr)


def _help() -> str:
    sc = load_scenario(DEFAULT_SCENARIO)
    return usage('adaptive_controller', __doc__ or '',
                 [(sc.controller, 'controller'), (ControllerNodeSettings(), 'node')])


def main(args: list[str] | None = None) -> int:
    """Entry point: ``ros2 run pam_control adaptive_controller``."""
    return spin(AdaptiveController, args, _help)


if __name__ == '__main__':
    raise SystemExit(main())
