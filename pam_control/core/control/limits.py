"""The joint's range of motion: position and velocity limits on the reference (not in the paper).

The paper's plant has no range; the physical joint has end stops at +-theta_max, where the
contraction would leave the force map's range (``plant.physical.eps_max``), and a real rig has
its own. A reference beyond them pins the joint at its end stop with the valve saturated (seen:
``longest_pinned_s`` 18.3 s of 20 on a +-0.42 rad rig asked for 0.8 rad), and nothing warned.

So the reference is **clamped**, by the reference node and again by the controller (the
controller is the last line: a reference from elsewhere is clamped too):

- y_r beyond [lower, upper]: y_r = the limit, y_r_dot = y_r_ddot = 0 (the clamped signal is
  constant there);
- |y_r_dot| beyond ``velocity``: y_r_dot = +-velocity, y_r_ddot = 0. The clamped derivative
  no longer matches the slope of y_r: the joint lags the reference, it is not asked to move
  faster than the limit.

Each excursion (consecutive clamped samples) is logged once (WARN) and counted; the counts are
on /diagnostics. :func:`reference_excursion` tells before a run (pam-sim, pam-run) whether a
scenario's reference leaves its limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_control.core.errors import ConfigError
from pam_control.core.kernel import bind
from pam_control.core.params import param
from pam_control.core.plant.reference import reference_at

_INF = math.inf


@dataclass(frozen=True)
class JointLimits:
    """The joint's range of motion (a scenario's ``limits``)."""

    position: tuple[float, float] = param(
        (-_INF, _INF), description='[lower, upper] of y_r; [-.inf, .inf] = from the plant: '
                                   '+-end_stop_fraction theta_max on the physical joint '
                                   '(its end stops), none on the linear model',
        unit='rad', allow_inf='both')
    velocity: float = param(_INF, description='|y_r_dot| limit; inf = none', unit='rad/s',
                            low=0.0, low_open=True, allow_inf=True)
    end_stop_fraction: float = param(0.9, description='the physical joint: limits at this '
                                                      'fraction of its end stops +-theta_max',
                                     low=0.0, high=1.0, low_open=True)

    def validate(self, path: str) -> None:
        check_position_limits(self.position, f'{path}.position')


def check_position_limits(position: tuple[float, ...], key: str) -> None:
    """[lower, upper] with lower < upper (a ConfigError naming ``key`` otherwise)."""
    if len(position) != 2:
        raise ConfigError(key, f'expected [lower, upper], got {list(position)}')
    lo, hi = position
    if not lo < hi:
        raise ConfigError(key, f'lower {lo} must be below upper {hi}')


def end_stop(plant: object) -> float:
    """theta_max of a physical plant config (inf for the linear model): the joint angle at which
    one muscle's contraction leaves [0, eps_max]."""
    phys = getattr(plant, 'physical', None)
    if getattr(plant, 'model', '') != 'physical' or phys is None:
        return _INF
    return min(phys.eps_max - phys.eps0, phys.eps0) / (phys.r / phys.l0)


def joint_limits(sc: Any) -> tuple[tuple[float, float], float]:
    """The limits of scenario ``sc`` as used: ((lower, upper), velocity), the plant's end stops
    when ``limits.position`` is [-inf, inf]."""
    lim: JointLimits = sc.limits
    lo, hi = lim.position
    if lo == -_INF and hi == _INF:
        m = lim.end_stop_fraction * end_stop(sc.plant)
        lo, hi = -m, m
    return (lo, hi), lim.velocity


def clamp(lo: float, hi: float, vl: float, y: float, yd: float,
          ydd: float) -> tuple[float, float, float]:
    """A reference sample within the position limits [lo, hi] and the velocity limit vl: held
    at the limit it passed (at rest), or at the velocity limit; in kernel form."""
    if lo <= y <= hi and -vl <= yd <= vl:
        return y, yd, ydd
    if y > hi or y < lo:
        return (hi if y > hi else lo), 0.0, 0.0
    return y, math.copysign(vl, yd), 0.0


class ReferenceLimiter:
    """Clamps reference samples (y_r, y_r_dot, y_r_ddot) to the limits and counts excursions.

    :meth:`apply` returns the sample as used; ``new_excursion`` is True right after the sample
    that started one (the caller logs it once), ``clamped`` counts clamped samples,
    ``excursions`` the excursions.
    """

    __slots__ = ('lower', 'upper', 'velocity', 'clamped', 'excursions', 'inside',
                 'new_excursion', 'last_why')

    def __init__(self, position: tuple[float, ...] = (-_INF, _INF),
                 velocity: float = _INF) -> None:
        self.clamped = 0
        self.excursions = 0
        self.inside = True
        self.new_excursion = False
        self.last_why = ''
        self.set(position, velocity)

    def set(self, position: tuple[float, ...], velocity: float) -> None:
        check_position_limits(position, 'position_limits')
        self.lower, self.upper = float(position[0]), float(position[1])
        self.velocity = float(velocity)

    @property
    def active(self) -> bool:
        """Any finite limit."""
        return (self.lower != -_INF or self.upper != _INF) or self.velocity != _INF

    def apply(self, y: float, yd: float, ydd: float, count: bool = True
              ) -> tuple[float, float, float]:
        """The sample within the limits. ``count`` False: clamped only (a sample ahead of the
        current one, in a window), no count, no excursion."""
        lo, hi, vl = self.lower, self.upper, self.velocity
        if lo <= y <= hi and -vl <= yd <= vl:
            if count:
                self.inside = True
                self.new_excursion = False
            return y, yd, ydd
        if not count:
            return clamp(lo, hi, vl, y, yd, ydd)
        why = (f'y_r = {y:.4g} rad beyond the position limit {hi if y > hi else lo:.4g} rad'
               if y > hi or y < lo else
               f'|y_r_dot| = {abs(yd):.4g} rad/s beyond the velocity limit {vl:.4g} rad/s')
        y, yd, ydd = clamp(lo, hi, vl, y, yd, ydd)
        self.clamped += 1
        self.new_excursion = self.inside
        if self.inside:
            self.inside = False
            self.excursions += 1
            self.last_why = why
        return y, yd, ydd


def first_excursion(lim: tuple[float, float, float], kind: int, q: tuple[float, ...],
                    comps: Any, n: int, dt: float) -> int:
    """The first of n samples (every dt from t = 0) at which the reference (the kernel
    :func:`~pam_control.core.plant.reference.reference_at` of kind, q, comps) leaves the limits
    lim = (lower, upper, velocity), in kernel form; -1 when it stays inside."""
    lo, hi, vl = lim
    for k in range(n):
        y, yd, ydd = reference_at(kind, q, comps, k * dt)
        if not (lo <= y <= hi) or abs(yd) > vl:
            return k
    return -1


def reference_excursion(cfg: Any, duration: float, position: tuple[float, float],
                        velocity: float, dt: float = 1e-3, scan: Any = None) -> str | None:
    """Where the reference ``cfg`` (a ReferenceConfig) first leaves the limits over [0,
    duration], sampled every ``dt`` (:func:`first_excursion`; ``scan``: its compiled entry,
    None: its pure copy); None when it stays inside."""
    from pam_control.core.plant.reference import make_reference, reference_params
    lo, hi = position
    n = int(math.floor(duration / dt)) + 1
    fn = make_reference(cfg)
    if scan is None:
        k = bind(first_excursion, (lo, hi, velocity), drop=('kind', 'q', 'comps'),
                 namespace={'reference_at': fn})(n, dt)
    else:
        kind, q, comps = reference_params(cfg)
        k = scan((lo, hi, velocity), kind, q, np.array(comps, dtype=float).reshape(-1, 3), n,
                 dt)
    if k < 0:
        return None
    t = k * dt
    y, yd, _ = fn(t)
    ys = [fn(j * dt)[0] for j in range(n)]
    if not (lo <= y <= hi):
        return (f'y_r leaves the position limits [{lo:.4g}, {hi:.4g}] rad at t = {t:.3f} s '
                f'(it spans [{min(ys):.4g}, {max(ys):.4g}] rad)')
    return (f'|y_r_dot| exceeds the velocity limit {velocity:.4g} rad/s at t = {t:.3f} s '
            f'({abs(yd):.4g} rad/s)')
