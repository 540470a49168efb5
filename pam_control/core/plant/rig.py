"""What a real rig adds around the model: the valve's deadband, transport delay and pressure
lag between the driver's voltage and the muscles, and the encoder that counts the joint angle
and the velocity a driver computes from the counts.

Each effect is off by default (zero), so every plant of (1)-(4) and (48) stays exact. The plant
loop (:class:`pam_control.core.plant.plant_loop.PlantLoop`) holds one :class:`ValveLine` and one
:class:`Encoder`; the offline simulator and plant_sim both go through it. docs/rig.md has the
models, their sizes and where they come from.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from pam_control.core.errors import ConfigError
from pam_control.core.plant.integrators import rk4_step, rk4_step2
from pam_control.core.params import param

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class ValveConfig:
    """The valve between the driver's voltage (after the saturation (12)) and the muscles."""

    tau: float = param(0.0, description="each muscle's pressure follows its valve's set "
                                        'pressure with this first-order lag', unit='s', low=0.0)
    delay: float = param(0.0, description='transport delay from the command to the valve (any '
                                          'value, not only whole periods)', unit='s', low=0.0)
    deadband: float = param(0.0, description='half-width of the band around the bias voltage in '
                                             'which the valve does not move: 0 inside, '
                                             'u - sign(u) deadband beyond', unit='V', low=0.0)


@dataclass(frozen=True)
class SensorConfig:
    """The joint's encoder, and how the driver turns its counts into x1 and x2."""

    counts_per_rev: int = param(0, description='encoder counts per revolution; x1 is the count '
                                               'times 2 pi / counts_per_rev (0: exact x1, x2)',
                                low=0)
    velocity_cutoff: float = param(100.0, description='x2 of a quantized x1: the backward '
                                                      'difference of the counts through a '
                                                      'first-order low-pass at this corner',
                                   unit='Hz', low=0.0, low_open=True)


@dataclass(frozen=True)
class FrictionConfig:
    """Dry friction of the joint, beside the viscous b_v of (4)."""

    coulomb: float = param(0.0, description='Coulomb friction of the joint (N m; the linear model '
                                            '(48) takes it per inertia, rad/s^2, like its eta)',
                           low=0.0)
    static: float = param(0.0, description='breakaway (static) friction, at least coulomb (0: '
                                           'the Coulomb level); the Stribeck term decays from it',
                          low=0.0)
    stribeck_velocity: float = param(0.01, description='velocity of the Stribeck decay from the '
                                                       'static to the Coulomb level',
                                     unit='rad/s', low=0.0, low_open=True)

    def validate(self, path: str) -> None:
        """A breakaway level below the Coulomb one is no friction law."""
        if 0.0 < self.static < self.coulomb:
            raise ConfigError(f'{path}.static', f'must be 0 or at least coulomb ({self.coulomb})')


class Friction:
    """Coulomb friction with a Stribeck term and a true stick phase, for a fixed-step
    integrator: over each step the friction's sign is fixed (the velocity's, or at rest the
    sign of the torque that breaks the joint loose), so RK4 integrates a smooth right-hand side;
    a joint at rest whose applied torque stays within the static level does not move, and one
    whose velocity would cross zero within a step stops there. No chattering at zero velocity.

    Args:
        cfg: the friction levels.
        scale: 1 / J for the physical plant (torques to accelerations), 1 for (48).
    """

    def __init__(self, cfg: FrictionConfig, scale: float) -> None:
        self.a_c = cfg.coulomb * scale
        self.a_s = max(cfg.static, cfg.coulomb) * scale
        self.v_s = cfg.stribeck_velocity
        self.stuck_steps = 0           # steps the joint stayed stuck

    def level(self, x2: float) -> float:
        """The friction's magnitude at velocity x2 (an acceleration)."""
        if self.a_s == self.a_c:
            return self.a_c
        z = x2 / self.v_s
        return self.a_c + (self.a_s - self.a_c) * math.exp(-z * z)

    def step(self, deriv: Callable[..., tuple[float, ...]], t: float, y: tuple[float, ...],
             h: float, rk4: Callable[..., tuple[float, ...]],
             applied: Callable[[float, tuple[float, ...]], float]) -> tuple[float, ...] | None:
        """One step of y = (x1, x2, ...) by ``rk4(f, t, y, h)`` with the friction added to
        x2'; None when the joint stays stuck (the caller integrates the rest of the state).
        ``applied(t, y)`` is x2' without friction (the torque that would move the joint)."""
        x2 = y[1]
        if x2 > 0.0:
            sgn = 1.0
        elif x2 < 0.0:
            sgn = -1.0
        else:
            a0 = applied(t, y)
            if abs(a0) <= self.a_s:
                self.stuck_steps += 1
                return None
            sgn = 1.0 if a0 > 0.0 else -1.0
        level = self.level

        def f(ti: float, yi: tuple[float, ...]) -> tuple[float, ...]:
            d = deriv(ti, yi)
            return (d[0], d[1] - sgn * level(yi[1])) + tuple(d[2:])
        out = rk4(f, t, y, h)
        if sgn * out[1] < 0.0:           # the velocity crossed zero: the joint stops there
            out = (out[0], 0.0) + tuple(out[2:])
        return out


def dead_zone(u: float, width: float) -> float:
    """The valve's deadband: 0 for |u| <= width, u - sign(u) width beyond (continuous)."""
    if u > width:
        return u - width
    if u < -width:
        return u + width
    return 0.0


class ValveLine:
    """The driver's voltage u into what the valve applies to the muscles: the deadband, then
    the transport delay, then the pressure lag.

    The valve's set point is piecewise constant (:meth:`pieces` gives it over an integration
    step, split where it changes). With a lag, each muscle's pressure P0 +- ku u_out follows its
    set pressure P0 +- ku u_set with time constant tau: one state u_out, exact while the set
    pressures are within [0, P_supply] (the plant clips them after; see docs/rig.md).

    Args:
        cfg: the valve's lag, delay and deadband.
        u: the voltage at rest before the first command [V].
    """

    def __init__(self, cfg: ValveConfig, u: float = 0.0) -> None:
        self.tau = cfg.tau
        self.delay = cfg.delay
        self.deadband = cfg.deadband
        self.u_set = dead_zone(u, self.deadband)    # the valve's set point now
        self.u_out = self.u_set                      # what the muscles' pressures are at
        self._changes: deque[tuple[float, float]] = deque()   # (time it takes effect, u)

    def command(self, t: float, u: float) -> None:
        """The driver sets u at time t; the valve follows ``delay`` later."""
        w = dead_zone(u, self.deadband)
        last = self._changes[-1][1] if self._changes else self.u_set
        if w != last:
            self._changes.append((t + self.delay, w))

    def integrate(self, deriv: Callable[[float, float, float, float], tuple[float, float]],
                  t: float, x1: float, x2: float, h: float,
                  friction: Friction | None = None) -> tuple[float, float]:
        """One RK4 step of the joint over [t, t + h] with the valve's input: split where the
        set point changes, with the lag's state integrated alongside and the joint's dry
        friction (its stick phase) where there is one."""
        for dur, w in self.pieces(t, h):
            if friction is None and not self.tau:
                x1, x2 = rk4_step2(deriv, t, x1, x2, w, dur)
                self.u_out = w
            else:
                x1, x2 = self._piece(friction, deriv, t, x1, x2, w, dur)
            t += dur
        return x1, x2

    def _piece(self, friction: Friction | None,
               deriv: Callable[[float, float, float, float], tuple[float, float]],
               t: float, x1: float, x2: float, w: float, h: float) -> tuple[float, float]:
        """One piece of constant set point w with the lag's state and/or the friction."""
        tau = self.tau
        if tau:
            def f(ti: float, y: tuple[float, ...]) -> tuple[float, ...]:
                return (*deriv(ti, y[0], y[1], y[2]), (w - y[2]) / tau)
            y0: tuple[float, ...] = (x1, x2, self.u_out)
        else:
            def f(ti: float, y: tuple[float, ...]) -> tuple[float, ...]:
                return deriv(ti, y[0], y[1], w)
            y0 = (x1, x2)
        if friction is None:
            out: tuple[float, ...] | None = rk4_step(f, t, y0, h)
        else:
            out = friction.step(f, t, y0, h, rk4_step,
                                lambda ti, y: f(ti, (y[0], 0.0) + y[2:])[1])
        if out is None:                  # stuck: only the lag moves (closed form)
            self.u_out = w + (self.u_out - w) * math.exp(-h / tau) if tau else w
            return x1, 0.0
        self.u_out = out[2] if tau else w
        return out[0], out[1]

    def pieces(self, t: float, h: float) -> list[tuple[float, float]]:
        """The valve's input over [t, t + h] as (duration, u) pieces in time order."""
        q = self._changes
        while q and q[0][0] <= t:
            self.u_set = q.popleft()[1]
        end = t + h
        if not q or q[0][0] >= end:
            return [(h, self.u_set)]
        out = []
        s = t
        while q and q[0][0] < end:
            tc, w = q.popleft()
            if tc > s:
                out.append((tc - s, self.u_set))
                s = tc
            self.u_set = w
        out.append((end - s, self.u_set))
        return out


class Encoder:
    """x1 counted by an encoder, and x2 as a driver computes it from the counts: the backward
    difference of successive counts over their sample interval, through a first-order low-pass
    (discretised exactly for the interval: alpha = 1 - exp(-2 pi f_c dt)).

    Args:
        cfg: counts per revolution and the velocity filter's corner.
    """

    def __init__(self, cfg: SensorConfig) -> None:
        self.q = _TWO_PI / cfg.counts_per_rev if cfg.counts_per_rev else 0.0   # rad per count
        self.wc = _TWO_PI * cfg.velocity_cutoff
        self._last: tuple[float, int] | None = None   # (t, count) of the last sample
        self.x2 = 0.0

    def count(self, x1: float) -> int:
        """The encoder's count at angle x1 (the nearest count: a zeroed incremental encoder)."""
        return round(x1 / self.q)

    def sample(self, t: float, x1: float, x2: float) -> tuple[float, float]:
        """(x1, x2) as the driver reports them at time t; exact when the encoder is off."""
        if not self.q:
            return x1, x2
        return self.reading(t, self.count(x1))

    def reading(self, t: float, n: int) -> tuple[float, float]:
        """(x1, x2) from the count n sampled at time t: what a driver computes from a board's
        counts (valve_driver), and :meth:`sample` from the exact angle."""
        last = self._last
        if last is None:                   # no difference yet: x2 = 0, at rest, as a driver
            self._last = (t, n)            # assumes
        elif t > last[0]:
            dt = t - last[0]
            raw = (n - last[1]) * self.q / dt
            self.x2 += (1.0 - math.exp(-self.wc * dt)) * (raw - self.x2)
            self._last = (t, n)
        return n * self.q, self.x2
