"""End-stop latch: the joint held still while the valve is saturated toward where it cannot go.

A step is *pinned* when all hold:

- the joint is still: |x2| < ``velocity``;
- the valve is saturated: it applied less than commanded (|u| < |v_cmd|, beyond a relative 1e-6),
  or the command sits at the hardware bound v_limit;
- the command pushes toward the reference and the reference is not reached: sign(v_cmd) =
  sign(y_r - x1) and |y_r - x1| > ``error``.

At an end stop (or against any obstacle, or with a valve that cannot give the force) that lasts:
the controller keeps integrating its error into a saturated command and nothing moves. After
``timeout`` seconds of consecutive pinned steps the detector latches; one step that is not pinned
clears it. No ROS import: the controller node and the offline metrics use it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def pinned(x2: Any, e: Any, v_cmd: Any, u: Any, v_limit: float, velocity: float,
           error: float) -> Any:
    """The rule above (e = x1 - y_r; u NaN: not measured), written once for one step (floats:
    the node's detector) and for a whole run (numpy arrays: the offline metric)."""
    a = abs(v_cmd)
    # still, short of the reference, and pushing toward it
    toward = (abs(x2) < velocity) & (abs(e) > error) & (v_cmd * e < 0.0)
    at_limit = (a >= v_limit * (1.0 - 1e-9)) & (v_limit != math.inf)
    held_back = abs(u) < a - 1e-6 * np.maximum(1.0, a)
    return toward & (at_limit | held_back)


class LatchDetector:
    """Consecutive pinned time, and the latch after ``timeout`` of it (0 = off)."""

    __slots__ = ('timeout', 'velocity', 'error', 'since', 'latched', 'events')

    def __init__(self, timeout: float, velocity: float = 0.05, error: float = 0.02) -> None:
        self.timeout = timeout
        self.velocity = velocity
        self.error = error
        self.since: float | None = None     # time the current pinned stretch began
        self.latched = False
        self.events = 0

    def update(self, t: float, x2: float, e: float, v_cmd: float, u: float | None,
               v_limit: float) -> bool:
        """Feed one step at time t [s]; True on the step the latch engages."""
        if self.timeout <= 0.0:
            return False
        if not pinned(x2, e, v_cmd, math.nan if u is None else u, v_limit, self.velocity,
                      self.error):
            self.since = None
            self.latched = False
            return False
        if self.since is None:
            self.since = t
        if not self.latched and t - self.since >= self.timeout:
            self.latched = True
            self.events += 1
            return True
        return False


def longest_pinned(t: np.ndarray, x2: np.ndarray, e: np.ndarray, v_cmd: np.ndarray,
                   u_next: np.ndarray, v_limit: float, velocity: float = 0.05,
                   error: float = 0.02) -> float:
    """The longest pinned stretch [s] of a recorded run (offline metrics), by :func:`pinned`
    on the whole run, the rule the node's detector applies each step.

    ``u_next[k]`` is the input applied over [t_k, t_k+1) answering v_cmd[k] (the simulator's
    u_applied).
    """
    if len(t) < 2:
        return 0.0
    p = pinned(np.asarray(x2), np.asarray(e), np.asarray(v_cmd), np.asarray(u_next), v_limit,
               velocity, error)
    best, start = 0.0, None
    for k in np.flatnonzero(np.diff(np.concatenate(([0], p.astype(np.int8), [0])))):
        # the edges of the pinned stretches: a rise at k starts one, a fall at k ends it at k-1
        if start is None:
            start = t[k]
        else:
            best = max(best, t[k - 1] - start)
            start = None
    return float(best)
