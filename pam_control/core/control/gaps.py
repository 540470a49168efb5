"""The time between the loop's inputs: the control period learnt from the stamps, the input
gaps, and the hold of u after a resume.

- The period is a running mean of the stamps' spacing. A step longer than ``gap_periods``
  periods is a gap, unless it is the third such step in a row: then the period itself is longer
  (two samples of a burst, or a plant that slowed down) and is learnt again.
- A gap is logged when it starts (wall mode: :meth:`GapWatch.watch`, called often), or, when
  this process was stalled itself and saw nothing, at the step after it.
- After a gap or a resume, u is unknown (delta_u = 0) for ``gap_periods`` steps and twice that
  in time: samples queued during the gap come in a burst, and the valve shows our commands only
  once fresh ones reach it.

ROS-free: :class:`~pam_control.core.control.control_loop.ControllerLoop` holds one.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pam_control.core.base import Log
from pam_control.core.config.settings import ControllerNodeSettings

#: long steps in a row that are a longer period, not gaps
LONG_STEPS = 3


class GapWatch:
    """The period, the gaps and the hold of one loop (see the module's docstring).

    Args:
        settings: the node's settings (gap_periods).
        lockstep: sim time: no wall-time watching, holds count steps only.
        log: where gaps are said.
        clock: monotonic seconds.
    """

    __slots__ = ('settings', 'lockstep', 'log', 'clock', 'period', 'long_steps', 'hold',
                 'hold_until', 'last_rx', 'last_js', 'in_gap', 'cause', 'count', 'window')

    def __init__(self, settings: ControllerNodeSettings, lockstep: bool, log: Log,
                 clock: Callable[[], float]) -> None:
        self.settings = settings
        self.lockstep = lockstep
        self.log = log
        self.clock = clock
        self.period: float | None = None      # the control period, from the stamps (EMA)
        self.long_steps = 0                   # steps in a row longer than a gap
        self.hold = 0                         # steps left with u unknown after a gap
        self.hold_until = 0.0                 # ... and until this time (monotonic)
        now = clock()
        self.last_rx = now                    # when the last step ran
        self.last_js = now                    # when the last joint state arrived
        self.in_gap = False
        self.cause = ''                       # what the gap lacks, as logged
        self.count = 0                        # gaps since the start
        self.window = 0                       # ... in the report window

    def back(self, now: float) -> bool:
        """Wall mode, at a step: whether :meth:`watch` saw a gap that ends here."""
        flagged = self.in_gap
        if flagged:
            self.in_gap = False
            self.log.info(f'inputs back after {now - self.last_rx:.3f} s; resuming with '
                          'r1, r2 and the estimates of before the gap')
        self.last_rx = now
        return flagged

    def dt(self, dt: float, now: float, flagged: bool) -> tuple[float, bool]:
        """The time since the last sample, ``dt``: (the dt to integrate over, whether it ends
        a gap). After a gap it is the period, and u is held from here on."""
        p = self.period
        gap = p is not None and dt > self.settings.gap_periods * p
        if gap:
            gap, p = self._long_step(dt, p)
        elif self.long_steps:
            self.long_steps = 0
        if gap:
            if not flagged:
                self._counted()
                self.log.warn(f'input gap: joint_states stamps {dt:.3f} s apart (this process, '
                              'or what feeds it, stalled); resuming with r1, r2 and the '
                              'estimates of before the gap')
            self.start_hold(now, p)
            return p, True
        self.period = dt if p is None else 0.99 * p + 0.01 * dt
        return dt, False

    def _long_step(self, dt: float, p: float) -> tuple[bool, float | None]:
        """A step longer than gap_periods: a gap, unless it is the third in a row. Returns
        (a gap, the period learnt: None to learn it again)."""
        self.long_steps += 1
        if self.long_steps < LONG_STEPS:
            return True, p
        self.log.info(f'the control period is {1e3 * dt:.3g} ms, not the {1e3 * p:.3g} ms '
                      'learnt before: learnt again')
        self.long_steps = 0
        return False, None

    def _counted(self) -> None:
        self.count += 1
        self.window += 1

    def start_hold(self, now: float, period: float | None) -> None:
        """u unknown from the next step on, for gap_periods steps and (wall mode) twice that
        in time."""
        g = self.settings.gap_periods
        self.hold = int(math.ceil(g))
        if not self.lockstep and period is not None:
            self.hold_until = now + 2.0 * g * period

    def resume(self) -> None:
        """Stepping again after a pause (arming, a reset): no gap is open, u is held."""
        self.in_gap = False
        now = self.clock()
        self.last_rx = now
        self.start_hold(now, self.period)

    def held(self, now: float) -> bool:
        """Whether u is unknown at this step (called while a hold is on)."""
        if now < self.hold_until or self.hold:
            self.hold = max(self.hold - 1, 0)
            return True
        self.hold_until = 0.0
        return False

    def watch(self, last_stamp_ns: int | None) -> None:
        """Wall mode, called often (100 Hz): the start of an input gap is logged when it
        starts, not after. A gap that started without joint states (the plant stalled too)
        and goes on once they arrive again lacks the reference: said once, not counted again."""
        if self.period is None:
            return
        if self.in_gap:
            if self.cause == 'no joint_states':
                cause = self.missing()
                if cause != self.cause:
                    self.cause = cause
                    self.log.warn(f'input gap goes on: {cause}')
            return
        quiet = self.clock() - self.last_rx
        if quiet > max(self.settings.gap_periods * self.period, 0.02):
            self.in_gap = True
            self._counted()
            self.cause = cause = self.missing()
            self.log.warn(f'input gap: {cause} for {quiet:.3f} s (last step at stamp '
                          f"{(last_stamp_ns or 0) * 1e-9:.3f} s); the plant's watchdog will "
                          'apply its safe voltage')

    def missing(self) -> str:
        """What a gap lacks: the joint states, or (they arrive, no step runs) the reference."""
        fresh = self.clock() - self.last_js < max(self.settings.gap_periods
                                                  * (self.period or 0.0), 0.02)
        return 'no current reference (joint_states arrive)' if fresh else 'no joint_states'

    def open_gap(self, now: float) -> str | None:
        """The gap open now, for a report (what it lacks, for how long), or None."""
        return f'{self.missing()} for {now - self.last_rx:.2f} s' if self.in_gap else None
