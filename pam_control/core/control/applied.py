"""What the valve applied of the controller's commands: the u of (14), as the loop hears it.

Two ways in, one record of them:

- plain ``valve_applied`` values: the latest is u; lockstep: one per step, in order, and step k
  takes the k-th (:meth:`AppliedInput.of_step`), not the latest: a replayed plant's stream runs
  ahead of a controller that lags a step, and the latest would pair one period late;
- wall mode, ``valve_applied_stamped``: each applied value carries the stamp of the command it
  answers, so it is paired with that command. The pair says whether the valve saturated it and
  at which levels the valve clips; from the first stamped value on, the plain ones are not used
  and u of a step is the last command within those levels.

ROS-free: :class:`~pam_control.core.control.control_loop.ControllerLoop` holds one and does the
logging and the counting of what is refused.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

#: the commands remembered for pairing (a second's worth at 1 kHz)
SENT_KEPT = 1000


class AppliedInput:
    """The applied input u of the loop's steps (see the module's docstring)."""

    __slots__ = ('u', 'paired', 'n_plain', 'n', 'clip', 'pair', '_sent', '_order', '_queue',
                 '_base')

    def __init__(self) -> None:
        self.u: float | None = None           # the latest plain valve_applied
        #: applied values come stamped: pairs are used (the plain ones are then ignored)
        self.paired = False
        self.n_plain = 0                      # plain valve_applied values received
        self.n = 0                            # ... counted for lockstep's one per step
        #: the levels the valve was last seen to clip at (from paired values) [V]
        self.clip = (-math.inf, math.inf)
        self.pair: tuple[float, float] | None = None   # (command, applied): the newest pair
        self._sent: dict[int, float] = {}     # the commands sent, by the stamp they answer
        self._order: deque[int] = deque()
        #: lockstep: the plain values not yet taken by a step (the k-th for step k), the
        #: first of them the ``_base``-th
        self._queue: deque[float | None] = deque()
        self._base = 0

    def plain(self, u: float) -> bool:
        """A plain valve_applied value [V]; False (and u kept) when it is not finite."""
        self.n_plain += 1
        self.n += 1
        ok = u - u == 0.0
        if ok:
            self.u = u
        q = self._queue
        q.append(self.u)                  # a non-finite one counts, as the last good value
        if len(q) > SENT_KEPT:            # wall mode takes none: a bounded memory
            q.popleft()
            self._base += 1
        return ok

    def of_step(self, k: int) -> float | None:
        """Lockstep: the u of step k (0-based), the k-th plain value counted from the last
        :meth:`restart` (the latest where it is no longer kept)."""
        q = self._queue
        while q and self._base < k:
            q.popleft()
            self._base += 1
        return q[0] if q and self._base == k else self.u

    def restart(self, k: int) -> None:
        """Lockstep, after a pause: the values that came while not stepping answer no step;
        the next one is step k's."""
        self.n = k
        self._queue.clear()
        self._base = k

    def sent(self, stamp_ns: int, command: float) -> None:
        """Wall mode: a command sent, remembered by its stamp to pair the applied values. A
        second command at one stamp (the disarm's safe voltage, stamped with the newest joint
        state, which the last step's command answered too) makes that stamp's applied values
        answer neither: which of the two each one applied is not known."""
        sent = self._sent
        if stamp_ns in sent:
            sent[stamp_ns] = math.nan
            return
        sent[stamp_ns] = command
        order = self._order
        order.append(stamp_ns)
        if len(order) > SENT_KEPT:
            sent.pop(order.popleft(), None)

    def stamped(self, stamp_ns: int, effort: Sequence[float]) -> bool | None:
        """Wall mode: the applied voltage (the one value of ``effort``) of the command sent at
        ``stamp_ns``. Returns whether the valve saturated that command; None when it answers no
        command of ours (the safe voltage, one forgotten, or two at one stamp).

        Raises:
            ValueError: the applied value is not finite.
        """
        if not self.paired:
            self.paired = True
            self.u = None
        v = self._sent.get(stamp_ns)
        if v is None or v != v or len(effort) != 1:
            return None
        u = effort[0]
        if u - u != 0.0:
            raise ValueError(f'non-finite applied value {u!r}')
        tol = 1e-9 * max(1.0, abs(u))
        lo, hi = self.clip
        if u < v - tol:
            hi = u                        # the valve applied less: it clips from above at u
        elif u > v + tol:
            lo = u
        else:                             # applied as asked: no clip within |v|
            hi, lo = max(hi, v), min(lo, v)
        self.clip = (lo, hi)
        self.pair = (v, u)
        return abs(u - v) > tol

    def of_wall_step(self, last_command: float | None) -> float | None:
        """The u of a wall-mode step: paired, the last command within the levels the valve
        clips at (None before the first command); else the latest plain value."""
        if not self.paired:
            return self.u
        if last_command is None:
            return None
        lo, hi = self.clip
        return min(max(last_command, lo), hi)
