"""plant_sim: integrates the PAM joint and plays the valve, over ROS 2.

Subscribes ``valve_command_stamped`` (sensor_msgs/JointState, ``pam_joint``, the voltage in
``effort``, the header stamp that of the joint state the command answers; a command older than
``max_command_age`` or out of order is rejected and counted), or with ``node.command_input:
plain`` ``valve_command`` (std_msgs/Float64, V, no age check). Publishes ``joint_states``
(sensor_msgs/JointState, ``pam_joint``: rad, rad/s, N m), ``valve_applied`` (std_msgs/Float64,
the voltage actually applied after the saturation (12), V), ``valve_applied_stamped``
(sensor_msgs/JointState, the same voltage in ``effort``, stamped with the joint state its command
answered: 0 while the safe voltage is applied; wall mode), ``/diagnostics`` (1 Hz) and, in
lockstep mode, ``/clock``.

- wall mode: a thread integrates at ``physics_rate`` against absolute deadlines (rclpy timers
  skip late ticks) and publishes at ``publish_rate``. The simulation starts with the first
  accepted command (``hold_until_command``): until then the joint rests at x0 and sim time
  stands at 0, so plant_sim, the controller and the reference can start in any order, seconds
  apart (the reference's t = 0 is that command too).
- lockstep mode: publishes /clock(t_k), valve_applied (u of the last period), joint_states(t_k);
  the arrival of the command of step k (in its callback: no thread, nothing handed over) applies
  it, integrates one control period and publishes step k + 1; a command that does not come
  within ``lockstep_timeout`` gives the safe voltage for that period. Deterministic; the same RK4
  and the same ZOH as the offline simulator.
- watchdog: no accepted command for ``watchdog_timeout`` (or a lockstep wait that times out)
  applies ``safe_voltage`` (0 V: P1 = P2 = P0) and reports it; joint_states keep coming. A
  rejected command does not feed the watchdog.
- the loop delay: from the stamp of the joint state a command answers to the physics tick that
  applies it (wall mode), in loop_stats.json and on /diagnostics.
- QoS (wall mode, ``node.loop_qos``): best effort, keep last 5 by default; lockstep: reliable.
"""

from __future__ import annotations

import json
import math
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from pam_control.core.integrators import rk4_step2
from pam_control.core.model import PlantConfig, make_plant, sat
from pam_control.core.runtime import PlantSimSettings, PlantWindow, plant_health
from pam_control.core.scenario import load_scenario
from pam_control.bag_io import stamp_ns
from pam_control.nodes.common import (DEFAULT_SCENARIO, JOINT, LOOP_QOS, accept_ros_typing,
                                      declare_record, known_parameter_names, load_node_scenario,
                                      rebuild, s_to_stamp, spin, stream_qos, usage,
                                      validated_updates, warn_unknown_parameters)
from pam_control.nodes.intra import publisher_count, subscription_count


class PlantSim(Node):
    """The plant and valve as a node."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('plant_sim', **kwargs)     # kwargs: rclpy Node's
        sc = load_node_scenario(self)
        self._plant_names = declare_record(self, sc.plant, 'plant')
        self.plant_cfg: PlantConfig = rebuild(PlantConfig, self._plant_names, 'plant', {
            n: self.get_parameter(n).value for n in self._plant_names})
        self._set_names = declare_record(self, PlantSimSettings(), 'node')
        self.settings: PlantSimSettings = rebuild(PlantSimSettings, self._set_names, 'node', {
            n: self.get_parameter(n).value for n in self._set_names})
        accept_ros_typing(self)
        warn_unknown_parameters(self, known_parameter_names(sc))
        validated_updates(self, self._set_names, 'node', PlantSimSettings, self._set_settings)
        self.plant = make_plant(self.plant_cfg)
        self.x1, self.x2 = self.plant_cfg.x0
        self.t = 0.0
        self.u = 0.0                       # applied (after saturation / watchdog)
        #: the stamp the command applied as u answered (0: the safe voltage, or a plain one)
        self.u_stamp = 0
        self._v_stamp = 0                  # ... of the command in _v
        self._lock = threading.Lock()       # wall mode: the physics thread reads _v
        self._v: float | None = None       # last valid command
        self._n_cmd = 0
        self._last_cmd_wall = time.monotonic()
        self._safe = False
        self._waiting_logged = False
        self._bad_cmd = 0
        self._lockstep_timeouts = 0
        self._published = 0
        self._published_mono = 0.0        # when the last joint_states went out
        self._first_mono = 0.0            # ... and the first
        self._first_cpu = 0.0
        self._first_cmd_sample: int | None = None
        self._latency: list[float] = []    # joint_states publish -> command receipt [s]
        self._delays: list[float] = []     # loop delay: answered stamp -> applied [s] (wall)
        self._delay_window: list[float] = []
        self._pending: tuple[float, int] | None = None   # (v, stamp): accepted, not yet applied
        self._last_cmd_stamp: int | None = None
        self._stale_cmd = 0
        self._order_cmd = 0
        self._rejected_window = 0
        self._n_cmd_reported = 0           # commands received up to the last report
        self._watchdog_trips = 0
        #: each trip: [engaged, released or None] (CLOCK_MONOTONIC, the same in every process of
        #: the machine) and how long after the last accepted command it engaged [s]
        self._watchdog_events: list[list[float | None]] = []
        self._watchdog_after: list[float] = []
        self._trips_window = 0
        self._step_ns = 0                  # lockstep: stamp of the step awaited
        self._cmd_k = -1                   # lockstep: the step whose command has come
        self._running = True
        #: how the messages between this node and the others of its process travel: 'dds'
        #: (separate processes, or loop --dds-delivery) or 'intra-process' (set by loop)
        self.delivery = 'dds'
        s = self.settings
        lockstep = s.mode == 'lockstep'
        self._period = 1.0 / (s.control_rate if lockstep else s.publish_rate)
        self._max_age_ns = int(1e9 * (s.max_command_age or 5.0 * self._period))
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        qos = stream_qos(lockstep, s.loop_qos)

        self.pub_js = self.create_publisher(JointState, 'joint_states', qos)
        self.pub_applied = self.create_publisher(Float64, 'valve_applied', qos)
        # wall mode only: in lockstep each valve_applied answers the step before, by sequence
        self.pub_applied_stamped = (None if s.mode == 'lockstep' else self.create_publisher(
            JointState, 'valve_applied_stamped', qos))
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.pub_clock = (self.create_publisher(Clock, '/clock', LOOP_QOS)
                          if self.settings.mode == 'lockstep' else None)
        if s.command_input == 'stamped':
            self._sub_cmd = self.create_subscription(
                JointState, 'valve_command_stamped', self._on_command_stamped, qos)
        else:
            self._sub_cmd = self.create_subscription(Float64, 'valve_command',
                                                     self._on_command, qos)
        self._diag_prev = (time.monotonic(), 0)
        if not lockstep:
            self.create_timer(1.0, self._diagnostics)
        # lockstep: /diagnostics at every whole second of sim time, from the step, as the
        # controller does (a sim-time timer starves on the events executor of a composed loop:
        # once in 15 s seen)
        self._next_diag_k = int(round(s.control_rate)) if lockstep else 0
        self._names = [JOINT]
        self._thread: threading.Thread | None = None
        self._k = 0                       # lockstep: the step whose command is awaited
        self._awaiting = False
        self._step_sent = 0.0             # lockstep: when step k was published (monotonic)
        if self.settings.mode == 'lockstep':
            # no thread: the arrival of the command of step k integrates the period and
            # publishes step k + 1, in the subscription's callback (one process or several,
            # nothing is handed over between threads); a timer starts the loop once the peers
            # are matched and applies the safe voltage when a command is late
            self._peers_deadline = time.monotonic() + self.settings.startup_timeout
            self._peers_since: float | None = None
            self._start_timer = self.create_timer(0.02, self._lockstep_start)
            self.create_timer(min(0.05, self.settings.lockstep_timeout / 4),
                              self._lockstep_watchdog)
        else:
            self._thread = threading.Thread(target=self._loop, name='plant_loop', daemon=True)
            self._thread.start()
        self.get_logger().info(
            f'plant_sim: {self.plant_cfg.model} plant, u_M = {self.plant_cfg.u_M} V, mode '
            f'{self.settings.mode}, scenario {sc.name}')

    def _set_settings(self, s: PlantSimSettings) -> None:
        self.settings = s

    # -- inputs ------------------------------------------------------------------------------
    def _on_command(self, msg: Float64) -> None:
        v = msg.data
        with self._lock:
            self._n_cmd += 1
            if math.isfinite(v):
                self._v = v
                now = time.monotonic()
                self._last_cmd_wall = now
                if self._first_cmd_sample is None:
                    self._first_cmd_sample = self._published
                self._latency.append(now - self._published_mono)
            else:
                self._bad_cmd += 1       # never applied; the watchdog covers a silent line
        if self._awaiting and self._n_cmd > self._k:
            self._lockstep_advance(timed_out=False)

    def _on_command_stamped(self, msg: JointState) -> None:
        """A command with the stamp of the joint state it answers: too old, out of order or
        malformed, it is rejected and counted, and it does not feed the watchdog."""
        try:
            v = msg.effort[msg.name.index(JOINT)]
        except (ValueError, IndexError):
            with self._lock:
                self._bad_cmd += 1
            return
        ns = stamp_ns(msg.header.stamp)
        if self.settings.mode == 'lockstep':
            self._lockstep_command(v, ns)
            return
        now_ns = self.get_clock().now().nanoseconds if self._sim_time else time.time_ns()
        with self._lock:
            self._n_cmd += 1
            if not math.isfinite(v):
                self._bad_cmd += 1
                return
            if self._last_cmd_stamp is not None and ns <= self._last_cmd_stamp:
                self._order_cmd += 1          # older than one already applied (a replay)
                self._rejected_window += 1
                return
            if now_ns - ns > self._max_age_ns:
                self._stale_cmd += 1
                self._rejected_window += 1
                return
            # applied (and fed to the watchdog) by the next physics tick, if still young enough
            self._pending = (v, ns)
            self._last_cmd_stamp = ns
            if self._first_cmd_sample is None:
                self._first_cmd_sample = self._published
            self._latency.append(time.monotonic() - self._published_mono)

    def _apply_pending(self, now: float) -> None:
        """Wall mode, physics thread, under the lock: the command accepted since the last tick
        is applied from this tick on, unless its joint state has grown older than
        max_command_age meanwhile (a late tick): then it is rejected too. So no command older
        than max_command_age is ever applied, and only applied ones feed the watchdog."""
        v, ns = self._pending
        self._pending = None
        now_ns = self.get_clock().now().nanoseconds if self._sim_time else time.time_ns()
        age = now_ns - ns
        if age > self._max_age_ns:
            self._stale_cmd += 1
            self._rejected_window += 1
            return
        self._v, self._v_stamp = v, ns
        self._last_cmd_wall = now
        self._delays.append(age * 1e-9)
        self._delay_window.append(age * 1e-9)

    def _lockstep_command(self, v: float, ns: int) -> None:
        """Lockstep: the command of the awaited step (same stamp, to the microsecond) advances
        the loop; one for an earlier step (it came after its time-out) is rejected."""
        if not math.isfinite(v):
            self._bad_cmd += 1
            return
        if abs(ns - self._step_ns) <= 1000 and self._cmd_k < self._k:
            self._n_cmd += 1
            self._v, self._v_stamp = v, ns
            self._cmd_k = self._k
            if self._first_cmd_sample is None:
                self._first_cmd_sample = self._published
            self._latency.append(time.monotonic() - self._published_mono)
            if self._awaiting:
                self._lockstep_advance(timed_out=False)
        else:
            self._stale_cmd += ns < self._step_ns
            self._order_cmd += ns >= self._step_ns
            self._rejected_window += 1

    # -- outputs -----------------------------------------------------------------------------
    def _publish(self, stamp_s: float | None) -> None:
        """valve_applied (u of the last period), then joint_states. New messages each time: in a
        composed process they are handed to the other nodes as they are (intra-process), so a
        published message is never changed afterwards."""
        js = JointState()
        if stamp_s is None:
            js.header.stamp = self.get_clock().now().to_msg()
        else:
            s_to_stamp(stamp_s, js.header.stamp)
        x1, x2, u = self.x1, self.x2, self.u
        js.name = self._names
        js.position = [x1]
        js.velocity = [x2]
        js.effort = [self.plant.effort(self.t, x1, x2, u)]
        self._publish_applied(u, self.u_stamp)
        self._published_mono = time.monotonic()
        if self._published == 0:
            self._first_mono = self._published_mono
            self._first_cpu = time.process_time()
        self.pub_js.publish(js)
        self._published += 1

    def _publish_applied(self, u: float, stamp: int) -> None:
        """valve_applied, and valve_applied_stamped: the same u with the stamp of the joint
        state its command answered (0 for the safe voltage), so a controller pairs each applied
        value with its own command, whatever the loop's delay."""
        self.pub_applied.publish(Float64(data=u))
        if self.pub_applied_stamped is None:
            return
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        m.name = self._names
        m.effort = [u]
        self.pub_applied_stamped.publish(m)

    def _integrate(self, h: float, n: int) -> None:
        deriv = getattr(self.plant, '_deriv', self.plant.deriv)
        x1, x2, u, t = self.x1, self.x2, self.u, self.t
        for j in range(n):
            x1, x2 = rk4_step2(deriv, t + j * h, x1, x2, u, h)
            x1, x2 = self.plant.constrain(x1, x2)
        if not (math.isfinite(x1) and math.isfinite(x2)):
            self.get_logger().error('plant state became non-finite; holding the last state')
            return
        self.x1, self.x2 = x1, x2

    # -- loops -------------------------------------------------------------------------------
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
        h = 1.0 / s.physics_rate
        every = max(1, int(round(s.physics_rate / s.publish_rate)))
        k = 0
        deadline = time.monotonic()
        hold = s.hold_until_command
        while self._running:
            now = time.monotonic()
            with self._lock:
                if self._pending is not None:      # a new stamped command: still young enough?
                    self._apply_pending(now)
                # engaged on the last tick before the timeout is exceeded: at <= timeout
                stale = now + h - self._last_cmd_wall > self.settings.watchdog_timeout
                if stale or self._v is None:
                    self._engage_safe(stale)
                    self.u, self.u_stamp = self.settings.safe_voltage, 0
                else:
                    self._release_safe()
                    self.u, self.u_stamp = sat(self._v, self.plant.u_M), self._v_stamp
                resting = hold and self._v is None
            if k % every == 0:
                self._publish(None)
            if not resting:         # the joint rests at x0 until the first accepted command
                self._integrate(h, 1)
                self.t += h
            k += 1
            if s.duration > 0.0 and self.t >= s.duration:
                break
            deadline += h
            delay = deadline - time.monotonic()
            if delay > 0.0:
                time.sleep(delay)
            elif delay < -0.1:           # more than 100 ms behind: do not try to catch up
                deadline = time.monotonic()

    # -- lockstep, driven by events ---------------------------------------------------------
    def _lockstep_start(self) -> None:
        """Timer until the loop starts: a sample published before discovery has matched is
        lost, and the loop would start in the watchdog's safe state. Wait (bounded) for a
        command publisher and for subscribers of joint_states and /clock, then 0.5 s more for
        the matching to settle on the other side and between the other nodes."""
        s = self.settings
        now = time.monotonic()
        ready = (publisher_count(self._sub_cmd) > 0
                 and subscription_count(self.pub_js) >= s.wait_for_subscribers
                 and subscription_count(self.pub_clock) > 0)
        if ready and self._peers_since is None:
            self._peers_since = now
        late = now > self._peers_deadline
        if late:
            self.get_logger().warn(f'lockstep: peers not matched after {s.startup_timeout} s; '
                                   'starting anyway')
        if late or (self._peers_since is not None and now - self._peers_since >= 0.5):
            self._start_timer.cancel()
            self._lockstep_publish()

    def _lockstep_publish(self) -> None:
        """Publish /clock, valve_applied and joint_states of step k, then await its command."""
        # k * (1 / rate), the very float of the offline simulator's t (k / rate can differ in
        # the last bit, and the psi_sgn term of (26) amplifies a last-bit difference)
        self.t = self._k * (1.0 / self.settings.control_rate)
        clock = Clock()
        s_to_stamp(self.t, clock.clock)
        self._step_ns = stamp_ns(clock.clock)   # = the joint state's stamp
        self.pub_clock.publish(clock)
        self._step_sent = time.monotonic()
        self._awaiting = True
        self._publish(self.t)
        stamped = self.settings.command_input == 'stamped'
        if (self._cmd_k == self._k) if stamped else (self._n_cmd > self._k):
            self._lockstep_advance(timed_out=False)   # already here (it can be, in-process)

    def _lockstep_advance(self, timed_out: bool) -> None:
        """Apply the command of step k (or the safe voltage), integrate one control period with
        the offline simulator's RK4 and zero-order hold, and go on to step k + 1."""
        s = self.settings
        self._awaiting = False
        if not timed_out and self._v is not None:
            self._release_safe()
            self.u, self.u_stamp = sat(self._v, self.plant.u_M), self._v_stamp
        else:
            self._lockstep_timeouts += timed_out
            self._engage_safe(True)
            self.u, self.u_stamp = s.safe_voltage, 0
            if s.command_input == 'plain':
                self._n_cmd = max(self._n_cmd, self._k + 1)   # a late command is not re-used
        self._integrate(1.0 / s.control_rate / s.substeps, s.substeps)
        self._k += 1
        if self._k >= self._next_diag_k:
            self._next_diag_k += int(round(s.control_rate))
            self._diagnostics()
        if not self._running:
            return
        if s.duration > 0.0 and self._k / s.control_rate > s.duration + 1e-12:
            self._publish_applied(self.u, self.u_stamp)   # the last period's, for recorders
            self._finish()
            return
        self._lockstep_publish()

    def _lockstep_watchdog(self) -> None:
        """A command that does not come within lockstep_timeout: the safe voltage, next step."""
        if self._awaiting and self._running and \
                time.monotonic() - self._step_sent > self.settings.lockstep_timeout:
            self._lockstep_advance(timed_out=True)

    def _finish(self) -> None:
        """The duration is over: end the process (pam-run waits for it) through the stop
        event of the spin loop, so the other nodes of a composed process close cleanly."""
        self.get_logger().info(f'plant_sim: simulated {self.t:.3f} s; shutting down')
        self._running = False
        stop = getattr(self, 'stop_event', None)
        if stop is not None:
            stop.set()
        else:
            self.context.try_shutdown()

    def _engage_safe(self, because_stale: bool) -> None:
        if self._v is None:      # never had a command: waiting is not a watchdog event
            if not self._waiting_logged:
                self._waiting_logged = True
                s = self.settings
                rest = (s.mode == 'wall' and s.hold_until_command)
                self.get_logger().info('waiting for the first command; ' + (
                    'the joint rests at x0 until then' if rest else
                    f'applying the safe voltage {s.safe_voltage} V until then'))
            return
        if because_stale and not self._safe:
            self._safe = True
            self._watchdog_trips += 1
            self._trips_window += 1
            now = time.monotonic()
            self._watchdog_events.append([now, None])
            self._watchdog_after.append(now - self._last_cmd_wall)
            self.get_logger().warn(f'watchdog: no command for '
                                   f'{self.settings.watchdog_timeout} s; applying safe voltage '
                                   f'{self.settings.safe_voltage} V')

    def _release_safe(self) -> None:
        if self._safe:
            self._safe = False
            if self._watchdog_events:
                self._watchdog_events[-1][1] = time.monotonic()
            self.get_logger().info('watchdog: commands are back')

    # -- diagnostics -------------------------------------------------------------------------
    def _diagnostics(self) -> None:
        now = time.monotonic()
        t0, n0 = self._diag_prev
        rate = (self._published - n0) / max(now - t0, 1e-9)
        self._diag_prev = (now, self._published)
        with self._lock:
            delays = sorted(self._delay_window)
            self._delay_window = []
            rejected, self._rejected_window = self._rejected_window, 0
            received, self._n_cmd_reported = self._n_cmd - self._n_cmd_reported, self._n_cmd
            if self.settings.mode == 'lockstep':    # there _n_cmd counts accepted ones only
                received += rejected
            trips, self._trips_window = self._trips_window, 0
        s = self.settings
        d_max = delays[-1] if delays else 0.0
        d_p50 = delays[len(delays) // 2] if delays else 0.0
        st = DiagnosticStatus(name='plant_sim: valve and joint', hardware_id='pam_joint_sim')
        level, st.message = plant_health(PlantWindow(
            commanded=self._v is not None, watchdog_engaged=self._safe, trips_window=trips,
            trips_total=self._watchdog_trips, received=received, rejected=rejected,
            delay_p50=d_p50, ignored_total=self._bad_cmd), s, self._period)
        st.level = bytes([level])
        st.values = [KeyValue(key=k, value=str(v)) for k, v in (
            ('mode', s.mode), ('watchdog', 'engaged' if self._safe else 'ok'),
            ('publish_rate_hz', f'{rate:.1f}'), ('sim_time_s', f'{self.t:.3f}'),
            ('applied_voltage', f'{self.u:.4f}'), ('ignored_commands', self._bad_cmd),
            ('lockstep_timeouts', self._lockstep_timeouts),
            ('watchdog_trips', self._watchdog_trips), ('watchdog_trips_window', trips),
            ('rejected_commands_window', rejected),
            ('rejected_stale', self._stale_cmd), ('rejected_out_of_order', self._order_cmd),
            ('loop_delay_p50_ms', f'{1e3 * d_p50:.3f}'),
            ('loop_delay_max_ms', f'{1e3 * d_max:.3f}'),
            ('max_command_age_ms', f'{1e-6 * self._max_age_ns:.3f}'))]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(arr)

    def stats(self) -> dict[str, float | int | None]:
        """Loop statistics: samples published, commands received (accepted), commands lost
        (samples after the first command that got none), rejected commands, watchdog trips,
        latency percentiles [ms] (command arrival after the latest joint state published) and
        loop delay percentiles [ms] (wall mode: the answered joint state's stamp to the tick that
        applied the command: what the loop really waits)."""
        lat = sorted(self._latency)
        dly = sorted(self._delays)

        def pct(q: float, lat: list[float] = lat) -> float | None:
            return 1e3 * lat[min(len(lat) - 1, int(q * len(lat)))] if lat else None
        first = self._first_cmd_sample
        expected = 0 if first is None else self._published - first
        return {'joint_states_published': self._published, 'commands_received': self._n_cmd,
                'commands_expected': expected,
                'commands_lost': max(0, expected - self._n_cmd - 1),  # the last may be in flight
                'latency_p50_ms': pct(0.5), 'latency_p99_ms': pct(0.99),
                'latency_max_ms': pct(1.0), 'sim_time_s': self.t,
                'loop_wall_s': self._published_mono - self._first_mono,
                'delivery': self.delivery,
                'cpu_fraction': ((time.process_time() - self._first_cpu)
                                 / max(self._published_mono - self._first_mono, 1e-9)),
                'ignored_commands': self._bad_cmd, 'lockstep_timeouts': self._lockstep_timeouts,
                'rejected_stale': self._stale_cmd, 'rejected_out_of_order': self._order_cmd,
                'watchdog_trips': self._watchdog_trips,
                'watchdog_events_monotonic': self._watchdog_events,
                'watchdog_engaged_after_s': self._watchdog_after,
                'loop_delay_p50_ms': pct(0.5, dly), 'loop_delay_p99_ms': pct(0.99, dly),
                'loop_delay_max_ms': pct(1.0, dly)}

    def close(self) -> None:
        """Stop the loop thread before the node is destroyed; write the stats file."""
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self.settings.stats_file:
            with open(self.settings.stats_file, 'w') as fh:
                json.dump(self.stats(), fh, indent=2)


def _help() -> str:
    sc = load_scenario(DEFAULT_SCENARIO)
    return usage('plant_sim', __doc__ or '', [(sc.plant, 'plant'), (PlantSimSettings(), 'node')])


def main(args: list[str] | None = None) -> int:
    """Entry point: ``ros2 run pam_control plant_sim``."""
    return spin(PlantSim, args, _help)


if __name__ == '__main__':
    raise SystemExit(main())
