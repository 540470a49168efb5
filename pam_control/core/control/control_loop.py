"""The controller's loop, without ROS: what adaptive_controller does with each input.

Plain values in, plain values out. The node turns messages into calls of
:class:`ControllerLoop` and its results into messages; the offline simulator calls
:meth:`ControllerLoop.step_sample` at every sample, so both run one policy:

- input validation (the joint by name, array lengths, finite values, stamp order, age);
- reference windows: the sample stamped with the step (lockstep) or the newest one before it
  carried to the step by its derivatives (second-order hold, at most 0.1 s; wall mode);
- gaps (stamps more than ``gap_periods`` control periods apart): no integration of (14), (28)
  across them, and delta_u = 0 for as many steps after (bumpless);
- dt from the stamps, clamped to [dt_min, dt_max];
- the reference clamped to the joint's limits (core.control.limits), once per excursion said;
- the law (core.control.controller), then divergence (:func:`left_bounds`), the end-stop latch
  (core.control.latch), the margin to the recoverable region and their actions;
- arming and disarming (:meth:`ControllerLoop.activate`, :meth:`ControllerLoop.deactivate`:
  the lifecycle of the node), and :meth:`ControllerLoop.reset` of a latched ERROR, both
  resuming bumplessly (no integration across the pause, delta_u = 0 for ``gap_periods`` steps);
- the window of counts that :func:`controller_health` turns into a diagnostic.
"""

from __future__ import annotations

import json
import math
import os
import time
from bisect import bisect_left, bisect_right
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from typing import Any, NamedTuple

from pam_control.core.base import NS_PER_S, SAME_STEP_NS, Log, PythonLog
from pam_control.core.control.applied import AppliedInput
from pam_control.core.control.health import ControllerWindow, controller_health
from pam_control.core.control.controller import (SIGNAL_NAMES, AdaptiveBacksteppingController,
                                                 ControllerConfig, Signals, margin_of)
from pam_control.core.errors import NumericalError
from pam_control.core.control.gaps import GapWatch
from pam_control.core.control.latch import LatchDetector
from pam_control.core.control.limits import ReferenceLimiter
from pam_control.core.control.observer import VelocityObserver
from pam_control.core.config.settings import ControllerNodeSettings

#: the joint the loop controls by default (``node.joint``)
JOINT = 'pam_joint'
#: a reference sample older than this at the step is not current [ns]
HOLD_NS = 100_000_000


class StepResult(NamedTuple):
    """One control step: the command to send and what produced it."""

    command: float            # the voltage to send: v_cmd, or the safe voltage
    signals: Signals | None   # None when the safe voltage is sent (diverged, latched)
    stamp_ns: int             # the stamp of the joint state the command answers
    report_due: bool          # lockstep: a whole second of sim time passed: report now


Reference = tuple[float, float, float]    # y_r, y_r_dot, y_r_ddot
_NONE: tuple[StepResult, ...] = ()
_new_result = tuple.__new__     # a StepResult without the Python-level NamedTuple __new__
#: positions in Signals read on every step (a tuple index is cheaper than a field name)
_V_CMD, _MARGIN = SIGNAL_NAMES.index('v_cmd'), SIGNAL_NAMES.index('margin')
_E = SIGNAL_NAMES.index('e')
#: the steps of tracking error kept for a report (100 s at 1 kHz: a bound where nothing
#: reports)
_E_KEPT = 100_000


def left_bounds(x1: float, x2: float, sig: Signals, state_bound: float,
                signal_bound: float) -> str | None:
    """Why a step has diverged (None: it has not): |x1| or |x2| beyond ``state_bound``, or v,
    r1, r2 or an estimate beyond ``signal_bound``. One rule for the node and the simulator."""
    S = signal_bound
    v, _, _, _, _, _, _, r1, r2, _, _, d1_hat, d2_hat, D_hat, _, _ = sig
    if abs(x1) < state_bound and abs(x2) < state_bound and abs(v) < S and abs(r1) < S \
            and abs(r2) < S and abs(d1_hat) + abs(d2_hat) + D_hat < S:
        return None          # one cheap test per step; the detailed one only when it fails
    if not (abs(x1) < state_bound and abs(x2) < state_bound):
        return f'state left its bound {state_bound:g}: x1={x1:.4g}, x2={x2:.4g}'
    for name in ('v', 'r1', 'r2', 'd1_hat', 'd2_hat', 'D_hat'):
        val = getattr(sig, name)
        if not abs(val) < S:
            return f'{name} left its bound {S:g}: {val:.4g}'
    return f'the estimates together left the bound {S:g}'


def held_reference(windows: Sequence[tuple[list[int], list[Reference]]],
                   key: int) -> Reference | None:
    """The newest reference sample at or before ``key`` [ns], carried to it by its own
    derivatives (second-order hold); None when no window has a sample within 0.1 s."""
    if not windows:
        return None
    # the newest window that has begun by the stamp, else the oldest one held
    times, values = next((w for w in reversed(windows) if key >= w[0][0]), windows[0])
    i = max(bisect_right(times, key) - 1, 0)
    if abs(key - times[i]) > HOLD_NS:
        return None
    dt = (key - times[i]) * 1e-9
    y, yd, ydd = values[i]
    return y + dt * (yd + 0.5 * dt * ydd), yd + dt * ydd, ydd


def matched_reference(windows: Sequence[tuple[list[int], list[Reference]]],
                      key: int) -> Reference | None:
    """Lockstep: the reference sample stamped within 1 us of ``key``."""
    for times, values in reversed(windows):
        i = bisect_left(times, key - SAME_STEP_NS)
        if i < len(times) and times[i] - key <= SAME_STEP_NS:
            return values[i]
    return None


class ReportWindow:
    """What the loop counts between two reports (its diagnostics): cleared at each report,
    but the saturation record, which is the last 1000 commands'."""

    __slots__ = ('rejected', 'clamped', 'offset_max', 'margin_min', 'saturated', 'e', 'e_add',
                 'outside', 'filtered', 'since', 'next_ns')

    def __init__(self, now: float, lockstep: bool) -> None:
        self.rejected = 0                     # inputs not used
        self.clamped = 0                      # steps with the reference clamped to the limits
        self.offset_max = 0.0                 # largest |clock - stamp| [s]
        self.margin_min = 1.0                 # the smallest recoverable margin
        #: whether the valve saturated each of the last 1000 commands
        self.saturated: deque[bool] = deque(maxlen=1000)
        #: the tracking error e = x1 - y_r of each step (its RMS and max are taken at the
        #: report: one append a step is the cheapest record; the last _E_KEPT steps, where
        #: nothing reports, as offline)
        self.e: deque[float] = deque(maxlen=_E_KEPT)
        self.e_add = self.e.append
        self.outside = 0                      # steps outside the recoverable region
        self.filtered = 0                     # steps the remedy changed the command
        self.since = (now, 0)                 # (clock, steps) at the last report
        #: lockstep: the next whole second of the stamps at which a report is due
        self.next_ns = NS_PER_S if lockstep else None

    def clear(self, now: float, steps: int, margin_now: float | None) -> None:
        """A new window (the margin's minimum from the margin now, when there is one)."""
        self.rejected = self.clamped = self.outside = self.filtered = 0
        self.offset_max = 0.0
        if margin_now is not None:
            self.margin_min = margin_now
        self.e.clear()
        self.since = (now, steps)


def _observer_of(cfg: ControllerConfig) -> VelocityObserver | None:
    """The loop's observer (controller.observer), None while it is off."""
    return None if cfg.observer.kind == 'none' else VelocityObserver(cfg.observer, cfg.b0)


class ControllerLoop:
    """The controller's policy around the law, one object per controller.

    Args:
        cfg: the controller's configuration, b0 resolved.
        settings: the node's settings (checks, bounds, actions).
        lockstep: wait for the reference and the applied input of each step (deterministic)
            instead of using the latest ones.
        log: where events are logged (info, warn, error).
        clock: monotonic seconds (gaps, throttling, rates).
        controller: a controller object with the step of
            :class:`~pam_control.core.control.controller.AdaptiveBacksteppingController` (a
            baseline); default: the paper's, from ``cfg``.
    """

    def __init__(self, cfg: ControllerConfig, settings: ControllerNodeSettings, *,
                 lockstep: bool = False, log: Log | None = None,
                 clock: Callable[[], float] = time.monotonic, controller: Any = None) -> None:
        self.cfg = cfg
        self.settings = settings
        self.lockstep = lockstep
        self.log: Log = log or PythonLog()
        self._clock = clock
        self.ctrl = controller if controller is not None else \
            AdaptiveBacksteppingController(cfg, cfg.b0)
        s = settings
        self.latch = LatchDetector(s.latch_timeout, s.latch_velocity, s.latch_error)
        # reference windows, newest last: (sample times [ns], samples (y_r, y_r_dot, y_r_ddot))
        self.windows: deque[tuple[list[int], list[Reference]]] = deque(maxlen=8)
        #: what the valve applied of our commands: the u of each step
        self.applied_input = AppliedInput()
        self.steps = 0
        self._pending: deque[tuple[int, Sequence[str], Sequence[float],
                                   Sequence[float]]] = deque()
        self.last_stamp: int | None = None
        self.diverged: str | None = None
        self.rejected = 0                     # inputs not used, since the start
        self.clamped = 0                      # steps with dt clamped, since the start
        self._last_warn = -math.inf
        self.last_signals: Signals | None = None
        self.outside_total = 0                # steps outside the region, since the start
        self._off_grid_warned = False
        #: the remedy may change the command (the controller says when: filter_active)
        self._remedy = controller is None and cfg.saturation.remedy != 'none'
        #: the period, the input gaps and the hold of u after them
        self.gap = GapWatch(s, lockstep, self.log, clock)
        #: what the next report says
        self.window = ReportWindow(clock(), lockstep)
        #: the reference within the joint's limits
        self.limiter = ReferenceLimiter(s.position_limits, s.velocity_limit)
        self._joint = s.joint
        #: commanding (armed); False: inputs are checked and observed, no step runs
        self.active = True
        #: the newest valid joint state (stamp [ns], x1, x2) while not stepping (inactive,
        #: diverged): what a reset judges
        self.observed: tuple[int, float, float] | None = None
        self.resets = 0
        #: no valve_applied (ros2_control): u is the last command clipped at the known u_M
        self.from_command = s.applied_input == 'command'
        self._u_M = cfg.saturation.u_M
        #: the law's x2 from the position and u (controller.observer), or None: the joint state's
        self.observer = _observer_of(cfg)

    # -- configuration -----------------------------------------------------------------------
    def reconfigure(self, cfg: ControllerConfig) -> None:
        """New parameters (b0 resolved), same state: r1, r2, the estimates, the last sample."""
        self.ctrl = self.ctrl.reconfigured(cfg, cfg.b0)
        if cfg.observer != self.cfg.observer or cfg.b0 != self.cfg.b0:
            self.observer = _observer_of(cfg)
        self.cfg = cfg
        self._u_M = cfg.saturation.u_M
        self._remedy = cfg.saturation.remedy != 'none'

    def set_settings(self, s: ControllerNodeSettings) -> None:
        self.settings = s
        self.gap.settings = s
        la = self.latch
        la.timeout, la.velocity, la.error = s.latch_timeout, s.latch_velocity, s.latch_error
        self.limiter.set(s.position_limits, s.velocity_limit)

    # -- arming, disarming, reset ------------------------------------------------------------
    def activate(self) -> None:
        """Arm: commanding from the next joint state on, bumplessly: no Euler step of (14),
        (28) across the inactive time and delta_u = 0 for ``gap_periods`` steps (the valve
        still shows the safe voltage); r1, r2 and the estimates are those of before."""
        if self.active:
            return
        self.active = True
        if self.steps:
            # the first arming has nothing to resume from: the first step integrates nothing
            # and has no command of ours to take delta_u against (a lockstep run equals the
            # offline one from its first step)
            self._resume()
        self.log.info('armed: commanding from the next joint state on')

    def deactivate(self) -> StepResult:
        """Disarm: the safe voltage to send now (stamped with the newest joint state), and no
        command after it; the estimates are kept. In lockstep the plant waits for every
        command: the node refuses to deactivate there."""
        self.active = False
        self._pending.clear()
        self.window.saturated.clear()   # what the valve did of our commands: none now
        ns = self.last_stamp or 0
        self.log.info(f'disarmed: safe voltage {self.settings.safe_voltage} V, then no command '
                      'until armed again; estimates kept')
        return self._safe(ns, False)

    def _resume(self) -> None:
        self._after_gap()           # a pause is a gap of our own: nothing integrated across
        self.gap.resume()
        if self.lockstep:
            # the applied values that came while not stepping answer no step of ours
            self.applied_input.restart(self.steps)

    def unsafe(self) -> str | None:
        """Why resuming now would not be safe, or None: judged on the newest joint state,
        which must be recent (wall mode: within stale_timeout)."""
        s = self.settings
        obs = self.observed
        if obs is None:
            return 'no valid joint state since the latch: the state is not known'
        if not self.lockstep and self._clock() - self.gap.last_js > s.stale_timeout:
            return f'no joint state for more than {s.stale_timeout} s: the state is not known'
        _, x1, x2 = obs
        if abs(x1) >= s.state_bound or abs(x2) >= s.state_bound:
            return (f'the state (x1={x1:.4g}, x2={x2:.4g}) is beyond node.state_bound '
                    f'{s.state_bound}')
        lo, hi = s.position_limits
        if not lo <= x1 <= hi:
            return f'x1 = {x1:.4g} rad is beyond node.position_limits [{lo:.4g}, {hi:.4g}]'
        if abs(x2) > s.velocity_limit:
            return f'|x2| = {abs(x2):.4g} rad/s is beyond node.velocity_limit {s.velocity_limit}'
        c = self.ctrl
        est = (c.d1_hat, c.d2_hat, c.D_hat)
        if all(math.isfinite(v) for v in est) and hasattr(c, 'u_M_known'):
            m = margin_of(self.cfg, self.cfg.b0, x1, x2, *est, u_M=c.u_M_known)
            if m < 0.0:
                return (f'the state (x1={x1:.4g}, x2={x2:.4g}) is outside the recoverable '
                        f'region of (48) (margin {m:.3g}): no input within u_M brings it back '
                        'for sure')
        return None

    def reset(self) -> tuple[bool, str]:
        """Clear a latched ERROR (diverged, left the recoverable region with the safe_voltage
        action, end-stop latch) and resume bumplessly, or refuse with the reason while the
        state is unsafe (:meth:`unsafe`). r1 and r2 start again from 0 (they may be what
        diverged, or wound up against the stop); the estimates are kept when finite and within
        node.signal_bound, else they start again from controller.initial. Returns (done, what
        happened)."""
        la = self.latch
        if self.diverged is None:
            if not la.latched:
                return True, 'nothing latched: nothing to reset'
            # latch_action report: the loop kept controlling; the report alone is cleared
            la.latched, la.since = False, None
            self.resets += 1
            msg = 'reset: cleared the end-stop latch report (the loop was still controlling)'
            self.log.info(msg)
            return True, msg
        why = self.unsafe()
        if why is not None:
            msg = f'reset refused: {why}'
            self.log.warn(msg)
            return False, msg
        what = self.diverged
        c = self.ctrl
        est = (c.d1_hat, c.d2_hat, c.D_hat)
        kept = all(math.isfinite(v) for v in est) and \
            abs(est[0]) + abs(est[1]) + est[2] < self.settings.signal_bound
        if kept:
            c.r1 = c.r2 = 0.0
        else:
            c.reset()
        self.diverged = None
        la.latched, la.since = False, None
        self.window.outside = 0
        self.resets += 1
        self._resume()
        msg = (f'reset: cleared "{what}"; resuming with r1 = r2 = 0 and '
               f'{"the estimates kept" if kept else "controller.initial estimates"}')
        self.log.info(msg)
        return True, msg

    def _observe(self, ns: int, names: Sequence[str], positions: Sequence[float],
                 velocities: Sequence[float]) -> None:
        """Not stepping: a joint state is checked and remembered (no step, no command)."""
        try:
            i = names.index(self._joint)
        except ValueError:
            self.reject(f'joint_states without {self._joint!r}')
            return
        if len(positions) != len(names) or len(velocities) != len(names):
            self.reject('joint_states arrays of the wrong length')
            return
        x1, x2 = positions[i], velocities[i]
        if not (math.isfinite(x1) and math.isfinite(x2)):
            self.reject('non-finite joint state')
            return
        if self.last_stamp is not None and ns <= self.last_stamp:
            self.reject('out-of-order or repeated joint_states stamp')
            return
        self.last_stamp = ns
        self.observed = (ns, x1, x2)

    def warm_start(self) -> None:
        """The estimates of the last run, from settings.state_file; a cold start, said in the
        log, when there is none or it is not valid."""
        path = self.settings.state_file
        if not path:
            self.log.warn('node.warm_start needs node.state_file; starting cold')
            return
        try:
            with open(path) as fh:
                saved = json.load(fh)
            est = [float(saved[k]) for k in ('d1_hat', 'd2_hat', 'D_hat')]
            if not all(math.isfinite(x) for x in est) or est[2] < 0.0:
                raise ValueError(f'not finite, or D_hat < 0: {est}')
        except FileNotFoundError:
            self.log.info(f'warm start: no {path} yet; starting from controller.initial')
            return
        except (OSError, ValueError, KeyError, TypeError) as exc:
            self.log.error(f'warm start: {path} is not a valid state file ({exc}); starting '
                           'from controller.initial')
            return
        c = self.ctrl
        c.set_estimates(*est)
        self.log.info(f'warm start from {path}: d1_hat = {c.d1_hat:.6g}, d2_hat = '
                      f'{c.d2_hat:.6g}, D_hat = {c.D_hat:.6g} (saved at '
                      f'{saved.get("saved_at", "?")})')

    def save_state(self) -> None:
        """Write the estimates to settings.state_file (if set), atomically."""
        path = self.settings.state_file
        if not path:
            return
        c = self.ctrl
        data = {'d1_hat': c.d1_hat, 'd2_hat': c.d2_hat, 'D_hat': c.D_hat, 'steps': self.steps,
                'saved_at': time.strftime('%Y-%m-%dT%H:%M:%S%z')}
        tmp = f'{path}.tmp'
        try:
            with open(tmp, 'w') as fh:
                json.dump(data, fh)
            os.replace(tmp, path)
        except OSError as exc:
            self.log.warn(f'state not saved to {path}: {exc}')

    # -- inputs ------------------------------------------------------------------------------
    def reference(self, points: Iterable[tuple[int, Sequence[float], Sequence[float],
                                               Sequence[float]]]) -> tuple[StepResult, ...]:
        """A window of reference samples: (time [ns], positions, velocities, accelerations)
        each, one joint, in increasing time. Lockstep: the steps it completes."""
        times: list[int] = []
        values: list[Reference] = []
        for t, pos, vel, acc in points:
            if not (len(pos) == len(vel) == len(acc) == 1):
                self.reject('reference point needs one position, velocity and acceleration')
                return _NONE
            ref = (pos[0], vel[0], acc[0])
            if not all(math.isfinite(v) for v in ref):
                self.reject('non-finite reference')
                return _NONE
            if times and t <= times[-1]:
                self.reject('reference points not in increasing time order')
                return _NONE
            times.append(t)
            values.append(ref)
        if not times:
            self.reject('reference without points')
            return _NONE
        self.windows.append((times, values))
        return self._drain() if self.lockstep else _NONE

    def applied(self, u: float) -> tuple[StepResult, ...]:
        """A plain valve_applied value [V]. Lockstep: the steps it completes."""
        a = self.applied_input
        if not a.plain(u):
            self.reject('non-finite valve_applied')
        if a.n_plain == 2000 and not self.lockstep:
            self.log.warn(
                'valve_applied comes without valve_applied_stamped: delta_u of (14) pairs each '
                'applied value with the last command, which the valve may not have applied yet '
                '(a driver should publish the stamped one: docs/nodes.md, valve-driver '
                'contract)')
        return self._drain() if self.lockstep else _NONE

    def applied_stamped(self, stamp_ns: int, effort: Sequence[float]) -> None:
        """Wall mode: the valve's applied voltage (the one value of ``effort``) and the stamp
        of the command it answers (:meth:`AppliedInput.stamped`): from the first one on, the
        plain values are not used."""
        try:
            saturated = self.applied_input.stamped(stamp_ns, effort)
        except ValueError:
            self.reject('non-finite valve_applied_stamped')
            return
        # disarmed, the valve applies the safe voltage: not a saturation
        if saturated is not None and self.active:
            self.window.saturated.append(saturated)

    def joint_state(self, stamp_ns: int, names: Sequence[str], positions: Sequence[float],
                    velocities: Sequence[float], now_ns: int = 0) -> tuple[StepResult, ...]:
        """A joint state (``now_ns``: this machine's ROS time, for its age; wall mode). Returns
        the steps it runs: one in wall mode (none if the input is not used), in lockstep those
        whose reference and applied input are here."""
        self.gap.last_js = self._clock()
        if not self.active:
            self._observe(stamp_ns, names, positions, velocities)
            return _NONE
        if self.lockstep:
            self._pending.append((stamp_ns, names, positions, velocities))
            return self._drain()
        ref = held_reference(self.windows, stamp_ns)
        last = self.last_signals
        u = self.applied_input.of_wall_step(None if last is None else last.v_cmd)
        r = self._process(stamp_ns, names, positions, velocities, now_ns, ref, u)
        return _NONE if r is None else (r,)

    def _drain(self) -> tuple[StepResult, ...]:
        """Lockstep: step every pending joint state whose reference and applied u are here."""
        out: list[StepResult] = []
        while self._pending:
            ns, names, positions, velocities = self._pending[0]
            # the plant publishes one valve_applied per step, before joint_states: step k needs
            # the (k+1)-th, which carries the u of the last period
            if self.applied_input.n <= self.steps and not self.from_command:
                break
            ref = matched_reference(self.windows, ns)
            if ref is None:
                w = self.windows
                if any(x[0][0] <= ns <= x[0][-1] for x in w):
                    # covered, but no sample on this step: point_period does not divide the
                    # control period; hold the sample before it (deterministic, not exact)
                    if not self._off_grid_warned:
                        self._off_grid_warned = True
                        self.log.warn(
                            'reference samples do not fall on the control steps: set the '
                            "reference's node.point_period to the control period for exact "
                            'samples; holding the nearest earlier one')
                elif w and w[-1][0][0] > ns + SAME_STEP_NS:
                    # a newer window starts after this step: its sample was lost (a window sent
                    # before discovery completed); hold the nearest one rather than stall
                    self.reject('no reference sample for this step; held the nearest')
                else:
                    break
                ref = held_reference(w, ns)
            self._pending.popleft()
            r = self._process(ns, names, positions, velocities, 0, ref,
                              self.applied_input.of_step(self.steps))
            if r is not None:
                out.append(r)
        return tuple(out)

    def _process(self, ns: int, names: Sequence[str], positions: Sequence[float],
                 velocities: Sequence[float], now_ns: int, ref: Reference | None,
                 u: float | None) -> StepResult | None:
        try:
            i = names.index(self._joint)
        except ValueError:
            self.reject(f'joint_states without {self._joint!r}')
            return None
        n = len(names)
        if len(positions) != n or len(velocities) != n:
            self.reject('joint_states arrays of the wrong length')
            return None
        x1, x2 = positions[i], velocities[i]
        if not (math.isfinite(x1) and math.isfinite(x2)):
            self.reject('non-finite joint state')
            return None
        if self.last_stamp is not None and ns <= self.last_stamp:
            self.reject('out-of-order or repeated joint_states stamp')
            return None
        if not self.lockstep:
            # sim time moves only when the loop moves: a lockstep sample cannot be stale
            age = now_ns - ns
            w = self.window
            if abs(age) > w.offset_max * 1e9:
                w.offset_max = abs(age) * 1e-9
            if age > self.settings.stale_timeout * 1e9:
                self.reject(f'stale joint_states ({age * 1e-9:.3f} s old)')
                return None
        if ref is None:
            self.reject('no current reference (none yet, or none within 0.1 s of the joint '
                        "state's stamp)")
            return None
        return self.step_sample(ns, x1, x2, ref, u)

    # -- the step ----------------------------------------------------------------------------
    def step_sample(self, ns: int, x1: float, x2: float, ref: Reference,
                    u: float | None) -> StepResult:
        """One control step on a sample that is valid and in order (stamp ``ns``), with its
        reference and the input measured to be applied over the last period (None: unknown).
        What the node runs after its checks, and the simulator at every sample."""
        s = self.settings
        lockstep = self.lockstep
        g = self.gap
        if lockstep:
            now = 0.0           # gaps are watched, and held, in wall time: wall mode only
            flagged = False
        else:
            now = self._clock()
            flagged = g.back(now)
        last = self.last_stamp
        if last is None:
            dt = 0.0
        else:
            dt, after_gap = g.dt((ns - last) * 1e-9, now, flagged)
            if after_gap:
                self._after_gap()
            elif dt < s.dt_min or dt > s.dt_max:
                self.clamped += 1
                dt = min(max(dt, s.dt_min), s.dt_max)
        self.last_stamp = ns
        w = self.window
        nxt = w.next_ns
        due = nxt is not None and ns >= nxt
        if due:
            w.next_ns = (ns // NS_PER_S + 1) * NS_PER_S
        self.steps += 1
        if self.from_command or g.hold or g.hold_until:
            u = self._applied_u(now, u)
        if self.diverged is not None:
            self.observed = (ns, x1, x2)
            return self._safe(ns, due)
        ob = self.observer
        if ob is not None:
            x2 = self._observed_x2(ob, x1, x2, u, dt)
            if x2 is None:
                return self._safe(ns, due)
        y, yd, ydd = ref
        lim = self.limiter
        if not (lim.lower <= y <= lim.upper and -lim.velocity <= yd <= lim.velocity):
            y, yd, ydd = self._clamped(y, yd, ydd)
        elif not lim.inside:
            lim.inside = True
        try:
            sig = self.ctrl.step(x1, x2, y, yd, ydd, u, dt)
        except NumericalError as exc:
            self.diverge(f'numerical error: {exc}')
            return self._safe(ns, due)
        # left_bounds' cheap test inline (one per step); the rule itself when it fails
        B, S = s.state_bound, s.signal_bound
        v, _, _, _, _, _, _, r1, r2, _, _, d1, d2, Dh, _, m = sig
        if not (-B < x1 < B and -B < x2 < B and -S < v < S and -S < r1 < S and -S < r2 < S
                and abs(d1) + abs(d2) + Dh < S):
            why = left_bounds(x1, x2, sig, B, S)
            if why is not None:
                self.diverge(why)
                return self._safe(ns, due)
        # the margin: only with a known u_M (1: not computed); a call only where it says more
        if m < 1.0 and (m < 0.0 or m < w.margin_min) and self._margin_left(m, x1, x2):
            return self._safe(ns, due)
        if self._remedy and self.ctrl.filter_active:
            w.filtered += 1
        last_sig = self.last_signals
        if last_sig is not None:
            if u is not None and not self.applied_input.paired:
                # lockstep, or a driver without stamps: u answers the last step's command
                au = abs(u)
                w.saturated.append(abs(u - last_sig[_V_CMD]) > 1e-9 * (au if au > 1.0
                                                                        else 1.0))
            la = self.latch
            # a moving joint cannot be pinned: only a still one (or a stretch to end) is checked
            if la.timeout > 0.0 and (abs(x2) < la.velocity or la.since is not None):
                self._watch_latch(ns, x1, x2, sig, last_sig, u)
        self.last_signals = sig
        w.e_add(sig[_E])
        # a latch that engaged here with its safe_voltage action acts from the next step on
        r = _new_result(StepResult, (sig[_V_CMD], sig, ns, due))
        return r if lockstep else self._sent_as(r)

    def _after_gap(self) -> None:
        """No Euler step of (14), (28) across an input gap or a pause, nor a prediction of
        the observer."""
        self.ctrl.resume()
        if self.observer is not None:
            self.observer.reset()

    def _margin_left(self, m: float, x1: float, x2: float) -> bool:
        """The recoverable region's margin m of a step (a known u_M): the window's least, and
        a step outside (m < 0) reported; True where that latched the loop (the
        safe_voltage action)."""
        w = self.window
        if m < w.margin_min:
            w.margin_min = m
        if m < 0.0:
            self._left_region(m, x1, x2)
            return self.diverged is not None
        return False

    def _observed_x2(self, ob: VelocityObserver, x1: float, x2: float, u: float | None,
                     dt: float) -> float | None:
        """The observer's x2 for the law (controller.observer), driven by the applied u (else
        the last command); None: the observer refused its input, and the loop diverged."""
        last_sig = self.last_signals
        u_obs = u if u is not None else (0.0 if last_sig is None else last_sig[_V_CMD])
        try:
            return ob.x2(x1, x2, u_obs, dt, self.gap.period)   # dt: after a gap, the period
        except ValueError as exc:
            self.diverge(f'observer: {exc}')
            return None

    def _safe(self, ns: int, due: bool) -> StepResult:
        """The safe voltage sent for the step of stamp ``ns`` (diverged, latched, disarmed)."""
        return self._sent_as(_new_result(StepResult, (self.settings.safe_voltage, None, ns,
                                                      due)))

    def _applied_u(self, now: float, u: float | None) -> float | None:
        """The u of this step where it is not the valve_applied value received (step_sample
        asks only then; the controller reads None as u = v, delta_u = 0):

        - node.applied_input command (no valve_applied): the last command, saturated by the
          u_M the controller knows;
        - after a resume: unknown until the valve shows our commands.
        """
        if self.from_command:
            last_sig = self.last_signals
            if last_sig is None:
                u = None
            else:
                c, b = last_sig[_V_CMD], self._u_M
                u = b if c > b else (-b if c < -b else c)
        g = self.gap
        if (g.hold or g.hold_until) and g.held(now):
            return None
        return u

    def _clamped(self, y: float, yd: float, ydd: float) -> tuple[float, float, float]:
        """A reference sample beyond the joint's limits, clamped (counted, said once per
        excursion)."""
        lim = self.limiter
        y, yd, ydd = lim.apply(y, yd, ydd)
        self.window.clamped += 1
        if lim.new_excursion:
            self.log.warn(f'reference clamped: {lim.last_why} (excursion {lim.excursions}; '
                          'node.position_limits, node.velocity_limit)')
        return y, yd, ydd

    def _watch_latch(self, ns: int, x1: float, x2: float, sig: Signals, last_sig: Signals,
                     u: float | None) -> None:
        """The end-stop latch on a still joint: a command and what the valve applied of it (the
        newest pair in wall mode, or u and the last step's command)."""
        la = self.latch
        a = self.applied_input
        cmd, app = (a.pair if a.paired and a.pair is not None else (last_sig.v_cmd, u))
        was = la.latched
        if la.update(ns * 1e-9, x2, sig.e, cmd, app, self.cfg.v_limit):
            self._latched(x1, x2, sig.e, cmd, app)
        elif was and not la.latched:
            self.log.info(f'end-stop latch cleared: the joint moves or the valve is no longer '
                          f'saturated (x1={x1:.4g}, x2={x2:.4g})')

    def _sent_as(self, r: StepResult) -> StepResult:
        """Wall mode: the command is remembered by its stamp, to pair the applied values."""
        if not self.lockstep:
            self.applied_input.sent(r.stamp_ns, r.command)
        return r

    def watch_gap(self) -> None:
        """Wall mode, called often (100 Hz): :meth:`GapWatch.watch`."""
        self.gap.watch(self.last_stamp)

    def reject(self, why: str) -> None:
        """An input not used: counted, and logged at most once a second."""
        self.rejected += 1
        self.window.rejected += 1
        now = self._clock()
        if now - self._last_warn > 1.0:
            self._last_warn = now
            self.log.warn(f'input not used: {why} ({self.rejected} so far)')

    def diverge(self, why: str) -> None:
        """Latch as diverged: the safe voltage from now on."""
        if self.diverged is None:
            self.diverged = why
            self.observed = None          # a reset judges the samples after the latch only
            self.log.error(f'diverged: {why}; commanding safe voltage '
                           f'{self.settings.safe_voltage} V from now on')

    def _left_region(self, m: float, x1: float, x2: float) -> None:
        """A step outside the recoverable region (margin < 0): logged once per report window,
        counted every step."""
        w = self.window
        if not w.outside:
            c = self.ctrl
            r = c.region
            why = (f'state left the recoverable region of (48) (margin {m:.3g}, |w x| with w = '
                   f'[{r.w1:.4g}, {r.w2:.4g}] against {r.bound:.4g}, x1={x1:.4g}, '
                   f'x2={x2:.4g}): no input within u_M = {c.u_M_known:.4g} V brings it '
                   f'back for sure' if r.kind == 'strip' else
                   f'the recoverable region is {r.kind}: the disturbance bound is at least '
                   f'b0 u_M')
            if self.settings.unrecoverable_action == 'safe_voltage':
                self.diverge(why)
            else:
                self.log.error(why)
        w.outside += 1
        self.outside_total += 1

    def _latched(self, x1: float, x2: float, e: float, v_cmd: float, u: float | None) -> None:
        """The end-stop latch engaged: log why, and act per latch_action."""
        s = self.settings
        why = (f'end-stop latch: the joint has been still (|x2| < {s.latch_velocity} rad/s) for '
               f'{s.latch_timeout} s at x1={x1:.4g} rad, {abs(e):.3g} rad from the reference, '
               f'while the valve is saturated toward it (command {v_cmd:.4g} V, applied '
               f'{"?" if u is None else f"{u:.4g}"} V): an end stop, an obstacle, or a valve '
               'that cannot give the force')
        if s.latch_action == 'safe_voltage':
            self.diverge(why)
        else:
            self.log.error(f'{why}; node.latch_action is report: still controlling')

    # -- the report --------------------------------------------------------------------------
    def report(self) -> tuple[int, str, list[tuple[str, str]]]:
        """The diagnostic of the window since the last report (level, message, key-values),
        and a new window. Saves the estimates (state_file) once the loop has stepped."""
        if self.steps:
            self.save_state()
        now = self._clock()
        w = self.window
        t0, n0 = w.since
        rate = (self.steps - n0) / max(now - t0, 1e-9)
        a = self.cfg.adaptation
        c = self.ctrl
        drift = max(abs(c.d1_hat - a.d10), abs(c.d2_hat - a.d20), abs(c.D_hat - a.D0))
        sat_frac = sum(w.saturated) / len(w.saturated) if w.saturated else 0.0
        ew = w.e
        e_rms = math.sqrt(math.fsum(e * e for e in ew) / len(ew)) if ew else 0.0
        e_max = max(map(abs, ew)) if ew else 0.0
        last = self.last_signals
        margin_now = last.margin if last is not None else 1.0
        m_min = w.margin_min if self.steps != n0 else margin_now
        level, message = controller_health(ControllerWindow(
            diverged=self.diverged, latched=self.latch.latched, margin_min=m_min,
            active=self.active, clamped_window=w.clamped, gap=self.gap.open_gap(now),
            rejected_window=w.rejected, offset_max=w.offset_max,
            gaps_window=self.gap.window, drift=drift, stepped=self.steps != n0,
            tracking_rms=e_rms), self.settings)
        region = getattr(c, 'region', None)
        values: list[tuple[str, Any]] = [
            ('recoverable_region', region.kind if region is not None else 'unknown'),
            ('recoverable_margin', f'{margin_now:.4g}'),
            ('recoverable_margin_min', f'{m_min:.4g}'),
            ('steps_outside_region', self.outside_total),
            ('u_M_known', f'{getattr(c, "u_M_known", math.inf):.6g}'),
            ('remedy', self.cfg.saturation.remedy),
            ('remedy_active_steps', w.filtered),
            ('loop_rate_hz', f'{rate:.1f}'), ('steps', self.steps),
            ('tracking_rms', f'{e_rms:.4g}'), ('tracking_max', f'{e_max:.4g}'),
            ('saturation_fraction', f'{sat_frac:.3f}'), ('rejected_inputs', self.rejected),
            ('rejected_inputs_window', w.rejected), ('input_gaps', self.gap.count),
            ('input_gaps_window', self.gap.window),
            ('stamp_offset_max_ms', f'{1e3 * w.offset_max:.3f}'),
            ('dt_clamped', self.clamped), ('estimate_drift', f'{drift:.4g}'),
            ('d1_hat', f'{c.d1_hat:.6g}'), ('d2_hat', f'{c.d2_hat:.6g}'),
            ('D_hat', f'{c.D_hat:.6g}'), ('diverged', self.diverged or 'no'),
            ('latched', 'yes' if self.latch.latched else 'no'),
            ('latch_events', self.latch.events), ('active', 'yes' if self.active else 'no'),
            ('resets', self.resets),
            ('reference_clamped_steps', self.limiter.clamped),
            ('reference_clamped_window', w.clamped),
            ('reference_excursions', self.limiter.excursions)]
        w.clear(now, self.steps, margin_now if last is not None else None)
        self.gap.window = 0
        return level, message, [(k, str(v)) for k, v in values]
