"""The plant's loop, without ROS: what plant_sim does with each command and each tick.

Plain values in, plain values out. The node turns command messages into calls of
:class:`PlantLoop`, runs its ticks (a thread against wall-clock deadlines, or the lockstep steps
driven by the commands) and publishes what it returns; the offline simulator applies and
integrates through the same object, so both run one ZOH and one RK4 loop:

- a stamped command older than ``max_command_age`` or out of order is rejected and counted; an
  accepted one is applied from the next tick, if still young enough;
- the watchdog: no accepted command for ``watchdog_timeout`` applies ``safe_voltage``;
- lockstep: the command stamped with the awaited step advances it; a late one is rejected;
- the integration of the joint (:meth:`PlantLoop.advance`) and the loop statistics.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

from pam_control.core.base import SAME_STEP_NS, Log, PythonLog, s_to_ns
from pam_control.core.plant.integrators import rk4_step2
from pam_control.core.plant.model import PlantConfig, make_plant, sat
from pam_control.core.plant.rig import Encoder, ValveLine
from pam_control.core.config.settings import PlantSimSettings
from pam_control.core.plant.health import PlantWindow, plant_health


def pace(deadline: float, h: float) -> float:
    """Sleep until the next absolute deadline, h after ``deadline`` (monotonic), and return it:
    a late period does not shift the later ones; more than 0.1 s behind, the schedule restarts
    from now (no catching up)."""
    deadline += h
    delay = deadline - time.monotonic()
    if delay > 0.0:
        time.sleep(delay)
    elif delay < -0.1:
        deadline = time.monotonic()
    return deadline


class PlantLoop:
    """The valve (saturation (12), watchdog, command checks) and the joint's integration.

    Args:
        plant_cfg: the plant.
        settings: plant_sim's settings.
        log: where events are logged (info, warn, error).
        clock: monotonic seconds (the watchdog, the statistics).

    In wall mode the commands come on one thread and the ticks on another: the command methods
    and :meth:`tick` take ``lock``.
    """

    def __init__(self, plant_cfg: PlantConfig, settings: PlantSimSettings, *,
                 log: Log | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self.settings = settings
        self.log: Log = log or PythonLog('pam_control.plant')
        self._clock = clock
        self.u = 0.0                       # applied (after saturation / watchdog)
        self.valve: ValveLine | None = None       # the rig's valve line and dry friction
        self.encoder: Encoder
        self._rig: tuple[Any, ...] | None = None
        self.set_plant(plant_cfg)
        self.x1, self.x2 = plant_cfg.x0
        self.t = 0.0
        #: the stamp the command applied as u answered (0: the safe voltage, or a plain one)
        self.u_stamp = 0
        self.lock = threading.Lock()
        self.v: float | None = None        # last valid command
        self._v_stamp = 0                  # ... the stamp it answers
        self.received = 0                  # commands received (lockstep: accepted)
        self._last_cmd = clock()           # when the last accepted command was applied
        self.safe = False                  # the watchdog is engaged
        self._waiting_logged = False
        self.ignored = 0                   # malformed or non-finite commands
        self.lockstep_timeouts = 0
        self.published = 0                 # joint states published (the node counts them)
        self._published_at = 0.0           # when the last one went out (monotonic)
        self._first_published_at = 0.0     # ... and the first, with this process's CPU then
        self._first_cpu = 0.0
        self.first_command_sample: int | None = None
        self._latency: list[float] = []    # joint_states publish -> command receipt [s]
        self._delays: list[float] = []     # loop delay: answered stamp -> applied [s] (wall)
        self._delay_window: list[float] = []
        self._pending: tuple[float, int] | None = None   # (v, stamp): accepted, not applied
        self._last_cmd_stamp: int | None = None
        self.rejected_stale = 0
        self.rejected_order = 0
        self._rejected_window = 0
        self._received_reported = 0
        self.watchdog_trips = 0
        #: each trip: [engaged, released or None] (CLOCK_MONOTONIC, the same in every process of
        #: the machine) and how long after the last accepted command it engaged [s]
        self.watchdog_events: list[list[float | None]] = []
        self.watchdog_after: list[float] = []
        self._trips_window = 0
        self.k = 0                         # lockstep: the step whose command is awaited
        self.step_ns = 0                   # lockstep: its stamp
        self._cmd_k = -1                   # lockstep: the step whose command has come
        #: lockstep: step k is published and waits for its command
        self.awaiting = False
        self._step_sent = self._clock_sent = 0.0       # when step k, its /clock, went out
        self._peers_deadline = clock() + settings.startup_timeout
        self._peers_since: float | None = None
        self._next_report_k = int(round(settings.control_rate))
        lockstep = settings.mode == 'lockstep'
        #: the period the commands answer: control (lockstep) or publish (wall)
        self.period = 1.0 / (settings.control_rate if lockstep else settings.publish_rate)
        self.max_age_ns = int(1e9 * (settings.max_command_age or 5.0 * self.period))

    def set_plant(self, plant_cfg: PlantConfig) -> None:
        """The plant integrated from now on (the simulator's change of parameters)."""
        self.plant_cfg = plant_cfg
        self.plant = make_plant(plant_cfg)
        self._deriv = getattr(self.plant, '_deriv', self.plant.deriv)   # no hop
        self._constrain = (self.plant.constrain if getattr(self.plant, 'has_end_stops', True)
                           else None)
        self.u_M = self.plant.u_M
        rig = (plant_cfg.valve, plant_cfg.sensor, plant_cfg.friction)
        # the muscle's hysteresis: its elements move after each step (the rig's path)
        self._hysteresis = (self.plant.hysteresis_step
                            if getattr(self.plant, 'hyst', None) is not None else None)
        v, fr, c = plant_cfg.valve, plant_cfg.friction, plant_cfg.physical
        old = self.valve
        self.valve = ValveLine(v, self.u, fr, 1.0 / c.J if c is not None else 1.0)
        if rig == self._rig and old is not None:
            self.valve.s = old.s    # a change of the plant alone keeps the rig's state
        else:
            self._rig = rig
            if v.tau and c is not None and \
                    c.ku * plant_cfg.u_M > min(c.k0 * c.u0, c.P_supply - c.k0 * c.u0) + 1e-12:
                self.log.warn(f'plant.valve.tau: ku u_M = {c.ku * plant_cfg.u_M:.4g} MPa takes '
                              'a set pressure outside [0, P_supply]; the lag is modelled before '
                              'the clip there (exact only within the range)')
            self.encoder = Encoder(plant_cfg.sensor)
        #: the rig's path: a valve effect, dry friction or the muscle's hysteresis
        self._rig_on = plant_cfg.valve_line

    def measure(self, t: float) -> tuple[float, float]:
        """(x1, x2) as the rig's driver reports them at time t: the encoder's counts and the
        velocity from them, or the exact state without an encoder."""
        return self.encoder.sample(t, self.x1, self.x2)

    @property
    def u_valve(self) -> float:
        """What the valve applies to the muscles now: u, or with a rig's valve line u through
        its deadband, delay and lag."""
        return self.valve.u_out if self._rig_on else self.u

    # -- the joint ---------------------------------------------------------------------------
    def advance(self, t: float, h: float, n: int) -> bool:
        """Integrate n RK4 steps of h from time t with the applied u held (ZOH), each followed
        by the plant's constraint (end stops). False, and the state held, when it became
        non-finite."""
        deriv, constrain, u = self._deriv, self._constrain, self.u
        if self._rig_on:                # the rig's valve line: its input piecewise constant
            valve = self.valve
            valve.command(t, u)
            integrate, state = valve.integrate, valve.s
            x1, x2 = self.x1, self.x2
            hyst = self._hysteresis
            for j in range(n):
                x1_before = x1
                x1, x2 = integrate(deriv, state, t + j * h, x1, x2, h)
                if constrain is not None:
                    x1, x2 = constrain(x1, x2)
                if hyst is not None and x1 == x1:
                    hyst(x1_before, x1)
        elif n == 1:                    # the common case, without the loop
            x1, x2 = rk4_step2(deriv, t, self.x1, self.x2, u, h)
            if constrain is not None:
                x1, x2 = constrain(x1, x2)
        else:
            x1, x2 = self.x1, self.x2
            for j in range(n):
                x1, x2 = rk4_step2(deriv, t + j * h, x1, x2, u, h)
                if constrain is not None:
                    x1, x2 = constrain(x1, x2)
        if x1 - x1 != 0.0 or x2 - x2 != 0.0:
            return False
        self.x1, self.x2 = x1, x2
        return True

    def hold_and_advance(self, v: float | None, t: float, h: float, n: int,
                         stamp: int = 0) -> bool:
        """:meth:`apply` v, then :meth:`advance` n steps of h from t: one control period of the
        lockstep plant and of the offline simulator."""
        self.apply(v, stamp)
        return self.advance(t, h, n)

    def reported(self) -> tuple[float, int]:
        """What valve_applied(_stamped) reports: the voltage applied and the stamp of the
        command it answers (0: the safe voltage)."""
        return self.u, self.u_stamp

    def effort(self) -> float:
        """The joint torque now [N m]."""
        return self.plant.effort(self.t, self.x1, self.x2, self.u_valve)

    def apply(self, v: float | None, stamp: int = 0) -> float:
        """The valve: u = sat(v) of (12), or the safe voltage for None. Returns u."""
        if v is None:
            self.u, self.u_stamp = self.settings.safe_voltage, 0
        else:
            self.u, self.u_stamp = sat(v, self.u_M), stamp
        return self.u

    def published_sample(self, now: float) -> None:
        """The node published a joint state at ``now`` (monotonic)."""
        if not self.published:
            self._first_published_at = now
            self._first_cpu = time.process_time()
        self._published_at = now
        self.published += 1

    def _accepted(self, now: float) -> None:
        if self.first_command_sample is None:
            self.first_command_sample = self.published
        self._latency.append(now - self._published_at)

    # -- commands ----------------------------------------------------------------------------
    def command_plain(self, v: float) -> None:
        """A bare voltage (no stamp, no age check)."""
        with self.lock:
            self.received += 1
            if math.isfinite(v):
                self.v = v
                now = self._clock()
                self._last_cmd = now
                self._accepted(now)
            else:
                self.ignored += 1       # never applied; the watchdog covers a silent line

    def command_stamped(self, v: float | None, ns: int, now_ns: int) -> None:
        """Wall mode: a command with the stamp of the joint state it answers (None: malformed).
        Too old, out of order or malformed, it is rejected and counted, and it does not feed the
        watchdog."""
        with self.lock:
            if v is None:
                self.ignored += 1
                return
            self.received += 1
            if not math.isfinite(v):
                self.ignored += 1
                return
            if self._last_cmd_stamp is not None and ns <= self._last_cmd_stamp:
                self.rejected_order += 1        # older than one already applied (a replay)
                self._rejected_window += 1
                return
            if now_ns - ns > self.max_age_ns:
                self.rejected_stale += 1
                self._rejected_window += 1
                return
            # applied (and fed to the watchdog) by the next tick, if still young enough
            self._pending = (v, ns)
            self._last_cmd_stamp = ns
            self._accepted(self._clock())

    def tick(self, now: float, now_ns: int, h: float) -> bool:
        """Wall mode, once per physics tick: the command accepted since the last tick is applied
        (unless it has grown older than max_command_age meanwhile: then it is rejected too, so
        no older command is ever applied), the watchdog checked and u set. Returns whether the
        joint rests (held at x0 until the first command, ``hold_until_command``)."""
        s = self.settings
        with self.lock:
            if self._pending is not None:
                v, ns = self._pending
                self._pending = None
                age = now_ns - ns
                if age > self.max_age_ns:
                    self.rejected_stale += 1
                    self._rejected_window += 1
                else:
                    self.v, self._v_stamp = v, ns
                    self._last_cmd = now
                    self._delays.append(age * 1e-9)
                    self._delay_window.append(age * 1e-9)
            # engaged on the last tick before the timeout is exceeded: at <= timeout
            stale = now + h - self._last_cmd > s.watchdog_timeout
            if stale or self.v is None:
                self._engage_safe(stale)
                self.apply(None)
            else:
                self._release_safe()
                self.apply(self.v, self._v_stamp)
            return s.hold_until_command and self.v is None

    def run_wall(self, publish: Callable[[], None], running: Callable[[], bool],
                 now_ns: Callable[[], int]) -> None:
        """Wall mode's thread: ticks at physics_rate against absolute deadlines (a late tick does
        not shift the later ones; more than 0.1 s behind, it does not catch up), ``publish``
        every physics_rate / publish_rate ticks, until ``running()`` is false or the duration
        is over. The joint rests at x0 until the first accepted command."""
        s = self.settings
        h = 1.0 / s.physics_rate
        every = max(1, int(round(s.physics_rate / s.publish_rate)))
        k = 0
        deadline = time.monotonic()
        while running():
            resting = self.tick(time.monotonic(), now_ns(), h)
            if k % every == 0:
                publish()
            if not resting:
                if not self.advance(self.t, h, 1):
                    self.log.error('plant state became non-finite; holding the last state')
                self.t += h
            k += 1
            if s.duration > 0.0 and self.t >= s.duration:
                break
            deadline = pace(deadline, h)

    def lockstep_command(self, v: float | None, ns: int) -> bool:
        """Lockstep: the command of the awaited step (its stamp, to the microsecond) is kept;
        one for an earlier step (it came after its time-out) is rejected. True when the awaited
        step's command is here."""
        if v is None or not math.isfinite(v):
            self.ignored += 1
            return False
        if abs(ns - self.step_ns) <= SAME_STEP_NS and self._cmd_k < self.k:
            self.received += 1
            self.v, self._v_stamp = v, ns
            self._cmd_k = self.k
            self._accepted(self._clock())
            return True
        self.rejected_stale += ns < self.step_ns
        self.rejected_order += ns >= self.step_ns
        self._rejected_window += 1
        return False

    def lockstep_ready(self) -> bool:
        """Lockstep: the command of the awaited step has come (stamped), or one more plain one."""
        if self.settings.command_input == 'stamped':
            return self._cmd_k == self.k
        return self.received > self.k

    def lockstep_peers(self, matched: bool) -> str | None:
        """Lockstep, until the loop starts (called often): ``matched`` says the peers are there
        (a command publisher, the subscribers of joint_states and /clock). 'start' once they
        have been for 0.5 s (a sample published before the matching settles is lost), 'late'
        past ``startup_timeout`` (start anyway), None: wait."""
        now = self._clock()
        if matched and self._peers_since is None:
            self._peers_since = now
        if now > self._peers_deadline:
            return 'late'
        if self._peers_since is not None and now - self._peers_since >= 0.5:
            return 'start'
        return None

    def lockstep_sent(self) -> None:
        """Lockstep: step k (its /clock and joint state) went out; its command is awaited."""
        self._step_sent = self._clock_sent = self._clock()
        self.awaiting = True

    def lockstep_wait(self) -> str | None:
        """Lockstep, while step k waits (called often): 'timeout' past ``lockstep_timeout``
        (the step runs at the safe voltage), 'resend' /clock(t_k) every 0.25 s (a peer matched
        after it went out would never publish the window the controller waits for), None."""
        if not self.awaiting:
            return None
        now = self._clock()
        if now - self._step_sent > self.settings.lockstep_timeout:
            return 'timeout'
        if now - self._clock_sent > 0.25:
            self._clock_sent = now
            return 'resend'
        return None

    def lockstep_next(self) -> tuple[bool, bool]:
        """Lockstep, after a step: (a report is due: a whole sim second has passed, the run is
        over: ``duration`` simulated)."""
        s = self.settings
        due = self.k >= self._next_report_k
        if due:
            self._next_report_k += int(round(s.control_rate))
        return due, s.duration > 0.0 and self.k / s.control_rate > s.duration + 1e-12

    def lockstep_step(self, timed_out: bool) -> None:
        """Apply the command of step k (or the safe voltage), integrate one control period with
        the offline simulator's RK4 and zero-order hold, and go on to step k + 1."""
        s = self.settings
        self.awaiting = False
        if not timed_out and self.v is not None:
            self._release_safe()
            v, stamp = self.v, self._v_stamp
        else:
            self.lockstep_timeouts += timed_out
            self._engage_safe(True)
            v, stamp = None, 0
            if s.command_input == 'plain':
                self.received = max(self.received, self.k + 1)   # a late one is not re-used
        if not self.hold_and_advance(v, self.t, 1.0 / s.control_rate / s.substeps, s.substeps,
                                     stamp):
            self.log.error('plant state became non-finite; holding the last state')
        self.k += 1

    def lockstep_begin(self) -> int:
        """Lockstep: step k goes out. Its time t_k (:meth:`lockstep_time`), its stamp [ns] (the
        /clock's and the joint state's, rounded to the nanosecond as a stamp is), and its
        command awaited from now. Returns the stamp."""
        self.step_ns = s_to_ns(self.lockstep_time())
        self.lockstep_sent()
        return self.step_ns

    def lockstep_end(self, timed_out: bool) -> tuple[bool, bool]:
        """Lockstep: step k run (:meth:`lockstep_step`: its command, or the safe voltage after a
        time-out); then (a report is due, the run is over), as :meth:`lockstep_next`."""
        self.lockstep_step(timed_out)
        return self.lockstep_next()

    def lockstep_time(self) -> float:
        """Lockstep: the time of step k, k * (1 / rate): the very float of the offline
        simulator's t (k / rate can differ in the last bit, which (26) amplifies)."""
        self.t = self.k * (1.0 / self.settings.control_rate)
        return self.t

    # -- the watchdog ------------------------------------------------------------------------
    def _engage_safe(self, because_stale: bool) -> None:
        if self.v is None:      # never had a command: waiting is not a watchdog event
            if not self._waiting_logged:
                self._waiting_logged = True
                s = self.settings
                rest = s.mode == 'wall' and s.hold_until_command
                self.log.info('waiting for the first command; ' + (
                    'the joint rests at x0 until then' if rest else
                    f'applying the safe voltage {s.safe_voltage} V until then'))
            return
        if because_stale and not self.safe:
            self.safe = True
            self.watchdog_trips += 1
            self._trips_window += 1
            now = self._clock()
            self.watchdog_events.append([now, None])
            self.watchdog_after.append(now - self._last_cmd)
            self.log.warn(f'watchdog: no command for {self.settings.watchdog_timeout} s; '
                          f'applying safe voltage {self.settings.safe_voltage} V')

    def _release_safe(self) -> None:
        if self.safe:
            self.safe = False
            if self.watchdog_events:
                self.watchdog_events[-1][1] = self._clock()
            self.log.info('watchdog: commands are back')

    # -- reports -----------------------------------------------------------------------------
    def window(self) -> tuple[PlantWindow, list[float]]:
        """The report window since the last call (for
        :func:`core.plant.health.plant_health`) and its loop delays, sorted; then a new
        window."""
        with self.lock:
            delays = sorted(self._delay_window)
            self._delay_window = []
            rejected, self._rejected_window = self._rejected_window, 0
            received = self.received - self._received_reported
            self._received_reported = self.received
            if self.settings.mode == 'lockstep':    # there received counts accepted ones only
                received += rejected
            trips, self._trips_window = self._trips_window, 0
        return PlantWindow(
            commanded=self.v is not None, watchdog_engaged=self.safe, trips_window=trips,
            trips_total=self.watchdog_trips, received=received, rejected=rejected,
            delay_p50=delays[len(delays) // 2] if delays else 0.0,
            ignored_total=self.ignored, period=self.period), delays

    def report(self, publish_rate: float) -> tuple[int, str, list[tuple[str, str]]]:
        """The diagnostic of the window since the last report (level, message, key-values;
        :func:`core.plant.health.plant_health`), and a new window."""
        window, delays = self.window()
        s = self.settings
        level, message = plant_health(window, s)
        values = (
            ('mode', s.mode), ('watchdog', 'engaged' if self.safe else 'ok'),
            ('publish_rate_hz', f'{publish_rate:.1f}'), ('sim_time_s', f'{self.t:.3f}'),
            ('applied_voltage', f'{self.u:.4f}'), ('ignored_commands', self.ignored),
            ('lockstep_timeouts', self.lockstep_timeouts),
            ('watchdog_trips', self.watchdog_trips),
            ('watchdog_trips_window', window.trips_window),
            ('rejected_commands_window', window.rejected),
            ('rejected_stale', self.rejected_stale),
            ('rejected_out_of_order', self.rejected_order),
            ('loop_delay_p50_ms', f'{1e3 * window.delay_p50:.3f}'),
            ('loop_delay_max_ms', f'{1e3 * (delays[-1] if delays else 0.0):.3f}'),
            ('max_command_age_ms', f'{1e-6 * self.max_age_ns:.3f}'))
        if self._rig_on:                 # a rig's valve: what it applies, and the pressures
            values += (('valve_output_voltage', f'{self.valve.u_out:.4f}'),)
            p = self.pressures()
            if p is not None:
                values += (('muscle_pressures_MPa', f'{p[0]:.4f}, {p[1]:.4f}'),)
        return level, message, [(k, str(v)) for k, v in values]

    def pressures(self) -> tuple[float, float] | None:
        """The physical plant's muscle pressures P1, P2 [MPa] of (3) at what the valve applies
        (None for the linear model)."""
        pressures = getattr(self.plant, 'pressures', None)
        return None if pressures is None else pressures(self.u_valve)

    def stats(self) -> dict[str, Any]:
        """Loop statistics: samples published, commands received (accepted), commands lost
        (samples after the first command that got none), rejected commands, watchdog trips,
        latency percentiles [ms] (command arrival after the latest joint state published) and
        loop delay percentiles [ms] (wall mode: the answered joint state's stamp to the tick
        that applied the command: what the loop really waits), the wall time of the loop and
        the CPU share of this process over it."""
        lat = sorted(self._latency)
        dly = sorted(self._delays)

        def pct(q: float, lat: list[float] = lat) -> float | None:
            return 1e3 * lat[min(len(lat) - 1, int(q * len(lat)))] if lat else None
        first = self.first_command_sample
        wall = self._published_at - self._first_published_at
        expected = 0 if first is None else self.published - first
        return {'joint_states_published': self.published, 'commands_received': self.received,
                'commands_expected': expected,
                'commands_lost': max(0, expected - self.received - 1),  # the last in flight
                'latency_p50_ms': pct(0.5), 'latency_p99_ms': pct(0.99),
                'latency_max_ms': pct(1.0), 'sim_time_s': self.t, 'loop_wall_s': wall,
                'cpu_fraction': (time.process_time() - self._first_cpu) / max(wall, 1e-9),
                'ignored_commands': self.ignored, 'lockstep_timeouts': self.lockstep_timeouts,
                'rejected_stale': self.rejected_stale,
                'rejected_out_of_order': self.rejected_order,
                'watchdog_trips': self.watchdog_trips,
                'watchdog_events_monotonic': self.watchdog_events,
                'watchdog_engaged_after_s': self.watchdog_after,
                'loop_delay_p50_ms': pct(0.5, dly), 'loop_delay_p99_ms': pct(0.99, dly),
                'loop_delay_max_ms': pct(1.0, dly)}
