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
from dataclasses import dataclass
from typing import Any

from pam_control.core.errors import ConfigError
from pam_control.core.kernel import bind
from pam_control.core.plant.integrators import rk4_plant, rk4_step2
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


# ---------------------------------------------------------------------------------------------
# The rig's effects in kernel form (pam_control.core.kernel): the plant loop runs their bound
# copies (ValveLine, Encoder), the sweeps' loop compiles them as they are

#: the valve line's state (a list; an array in the compiled path): the set point now, what the
#: muscles' pressures are at, the ring of pending changes (its head and length), the steps the
#: joint stayed stuck, then the ring: (time it takes effect, u) a change
U_SET, U_OUT, HEAD, COUNT, STUCK, RING = 0, 1, 2, 3, 4, 5


def valve_state(rp: tuple[float, ...], u: float, capacity: int) -> list[float]:
    """A valve line at rest at voltage u, with room for ``capacity`` pending changes."""
    w = dead_zone(u, rp[2])
    return [w, w, 0.0, 0.0, 0.0] + [0.0] * (2 * capacity)


def valve_params(valve: ValveConfig, friction: FrictionConfig, scale: float
                 ) -> tuple[float, float, float, float, float, float]:
    """The valve line's kernel parameters rp: its lag, delay and deadband, and the joint's dry
    friction (Coulomb, breakaway, Stribeck velocity) as accelerations (``scale``: 1 / J for the
    physical plant, 1 for (48)); a breakaway of 0 is no friction."""
    return (valve.tau, valve.delay, valve.deadband, friction.coulomb * scale,
            max(friction.static, friction.coulomb) * scale, friction.stribeck_velocity)


def valve_command(rp: tuple[float, ...], s: Any, t: float, u: float) -> bool:
    """The driver sets u at time t; the valve follows ``delay`` later (a change joins the ring
    of s). False, and nothing kept, when the ring is full (the caller makes room)."""
    tau, delay, deadband, a_c, a_s, v_s = rp
    w = dead_zone(u, deadband)
    k = (len(s) - RING) // 2
    head = int(s[HEAD])
    c = int(s[COUNT])
    last = s[U_SET] if c == 0 else s[RING + 2 * ((head + c - 1) % k) + 1]
    if w != last:
        if c == k:
            return False
        j = RING + 2 * ((head + c) % k)
        s[j] = t + delay
        s[j + 1] = w
        s[COUNT] = c + 1
    return True


def friction_level(a_c: float, a_s: float, v_s: float, x2: float) -> float:
    """The dry friction's magnitude at velocity x2 (an acceleration): Coulomb with a Stribeck
    term from the breakaway level."""
    if a_s == a_c:
        return a_c
    z = x2 / v_s
    return a_c + (a_s - a_c) * math.exp(-z * z)


def rig_deriv(rp: tuple[float, ...], f: Any, p: tuple[float, ...], w: Any, sgn: float,
              ws: float, t: float, x1: float, x2: float, uo: float
              ) -> tuple[float, float, float]:
    """(x1, x2, u_out)' of the joint ``f(p, w, t, x1, x2, u)`` behind the valve at set point
    ws: with a lag the muscles get u_out, which follows ws (else ws itself, u_out' = 0); with
    friction of sign ``sgn`` (0: none) its level is taken off x2'."""
    tau, delay, deadband, a_c, a_s, v_s = rp
    if tau > 0.0:
        a, b = f(p, w, t, x1, x2, uo)
        c = (ws - uo) / tau
    else:
        a, b = f(p, w, t, x1, x2, ws)
        c = 0.0
    if sgn != 0.0:
        b = b - sgn * friction_level(a_c, a_s, v_s, x2)
    return a, b, c


def rk4_rig(rp: tuple[float, ...], f: Any, p: tuple[float, ...], w: Any, sgn: float,
            ws: float, t: float, x1: float, x2: float, uo: float, h: float
            ) -> tuple[float, float, float]:
    """One classical RK4 step of :func:`rig_deriv` (the friction's sign fixed over it)."""
    h2 = 0.5 * h
    th = t + h2
    a1, b1, c1 = rig_deriv(rp, f, p, w, sgn, ws, t, x1, x2, uo)
    a2, b2, c2 = rig_deriv(rp, f, p, w, sgn, ws, th, x1 + h2 * a1, x2 + h2 * b1, uo + h2 * c1)
    a3, b3, c3 = rig_deriv(rp, f, p, w, sgn, ws, th, x1 + h2 * a2, x2 + h2 * b2, uo + h2 * c2)
    a4, b4, c4 = rig_deriv(rp, f, p, w, sgn, ws, t + h, x1 + h * a3, x2 + h * b3, uo + h * c3)
    h6 = h / 6.0
    return (x1 + h6 * (a1 + 2.0 * (a2 + a3) + a4), x2 + h6 * (b1 + 2.0 * (b2 + b3) + b4),
            uo + h6 * (c1 + 2.0 * (c2 + c3) + c4))


def valve_piece(rp: tuple[float, ...], f: Any, p: tuple[float, ...], w: Any, s: Any, t: float,
                x1: float, x2: float, ws: float, h: float) -> tuple[float, float]:
    """The joint over [t, t + h] at the valve's set point ws, with the lag's state u_out (in s)
    and the dry friction's stick phase.

    Coulomb friction with a Stribeck term and a true stick phase, for a fixed-step integrator:
    over each step the friction's sign is fixed (the velocity's, or at rest the sign of the
    torque that breaks the joint loose), so RK4 integrates a smooth right-hand side; a joint at
    rest whose applied torque stays within the breakaway level does not move (only the lag
    does, in closed form), and one whose velocity would cross zero within a step stops there.
    No chattering at zero velocity."""
    tau, delay, deadband, a_c, a_s, v_s = rp
    if a_s == 0.0 and tau == 0.0:
        s[U_OUT] = ws
        return rk4_plant(f, p, w, t, x1, x2, ws, h)
    uo = s[U_OUT]
    sgn = 0.0
    if a_s > 0.0:
        if x2 > 0.0:
            sgn = 1.0
        elif x2 < 0.0:
            sgn = -1.0
        else:
            a0 = rig_deriv(rp, f, p, w, 0.0, ws, t, x1, 0.0, uo)[1]   # x2' if it moved
            if abs(a0) <= a_s:
                s[STUCK] += 1
                s[U_OUT] = ws + (uo - ws) * math.exp(-h / tau) if tau > 0.0 else ws
                return x1, 0.0
            sgn = 1.0 if a0 > 0.0 else -1.0
    x1, x2, uo = rk4_rig(rp, f, p, w, sgn, ws, t, x1, x2, uo, h)
    if sgn * x2 < 0.0:                 # the velocity crossed zero: the joint stops there
        x2 = 0.0
    s[U_OUT] = uo if tau > 0.0 else ws
    return x1, x2


def valve_integrate(rp: tuple[float, ...], f: Any, p: tuple[float, ...], w: Any, s: Any,
                    t: float, x1: float, x2: float, h: float) -> tuple[float, float]:
    """One RK4 step of the joint over [t, t + h] behind the valve line: split where its set
    point changes (the ring's changes that fall within), a :func:`valve_piece` each."""
    tau, delay, deadband, a_c, a_s, v_s = rp
    k = (len(s) - RING) // 2
    head = int(s[HEAD])
    c = int(s[COUNT])
    while c > 0 and s[RING + 2 * head] <= t:      # changes already due
        s[U_SET] = s[RING + 2 * head + 1]
        head = (head + 1) % k
        c -= 1
    end = t + h
    ti = t
    split = False
    while c > 0 and s[RING + 2 * head] < end:     # changes within the step
        tc = s[RING + 2 * head]
        wc = s[RING + 2 * head + 1]
        head = (head + 1) % k
        c -= 1
        if tc > ti:
            dur = tc - ti
            x1, x2 = valve_piece(rp, f, p, w, s, t, x1, x2, s[U_SET], dur)
            t += dur
            ti = tc
            split = True
        s[U_SET] = wc
    s[HEAD] = head
    s[COUNT] = c
    return valve_piece(rp, f, p, w, s, t, x1, x2, s[U_SET], end - ti if split else h)


def encoder_reading(ep: tuple[float, float], e: Any, t: float, n: float
                    ) -> tuple[float, float]:
    """(x1, x2) from the count n sampled at time t, in kernel form (ep = (rad per count, the
    velocity filter's corner in rad/s); e = [samples seen (0, or 1 after the first), t and n
    of the last, x2]): x1 = n q, and x2 the backward difference of the counts over their
    interval through a first-order low-pass (discretised exactly for the interval: alpha = 1 -
    exp(-wc dt)); no difference yet at the first sample: x2 = 0, at rest, as a driver
    assumes."""
    q, wc = ep
    if e[0] == 0.0:
        e[0] = 1.0
        e[1] = t
        e[2] = n
    elif t > e[1]:
        dt = t - e[1]
        raw = (n - e[2]) * q / dt
        e[3] += (1.0 - math.exp(-wc * dt)) * (raw - e[3])
        e[1] = t
        e[2] = n
    return n * q, e[3]


def encoder_count(q: float, x1: float) -> float:
    """The encoder's count at angle x1 (the nearest count: a zeroed incremental encoder)."""
    return float(round(x1 / q))


# ---------------------------------------------------------------------------------------------
# The plant loop's side: the state kept between calls, and the pure path's copies


def dead_zone(u: float, width: float) -> float:
    """The valve's deadband: 0 for |u| <= width, u - sign(u) width beyond (continuous)."""
    if u > width:
        return u - width
    if u < -width:
        return u + width
    return 0.0


class ValveLine:
    """The driver's voltage u into what the valve applies to the muscles: the deadband, then
    the transport delay, then the pressure lag; and the joint's dry friction, which the same
    integration step holds (:func:`valve_piece`).

    The valve's set point is piecewise constant. With a lag, each muscle's pressure P0 +- ku
    u_out follows its set pressure P0 +- ku u_set with time constant tau: one state u_out, exact
    while the set pressures are within [0, P_supply] (the plant clips them after; see
    docs/rig.md).

    Args:
        cfg: the valve's lag, delay and deadband.
        u: the voltage at rest before the first command [V].
        friction: the joint's dry friction (None: none).
        scale: 1 / J for the physical plant (torques to accelerations), 1 for (48).
        period: the shortest interval between commands expected (the ring's first size).
    """

    def __init__(self, cfg: ValveConfig, u: float = 0.0, friction: FrictionConfig | None = None,
                 scale: float = 1.0, period: float = 1e-3) -> None:
        #: :func:`valve_params`: the kernel functions' rp
        self.params = rp = valve_params(cfg, friction or FrictionConfig(), scale)
        #: the line's state (:data:`U_SET` ...), a list the bound copies update in place
        self.s = valve_state(rp, u, int(cfg.delay / period) + 3)
        # the pure path's copies, rp bound, each calling the others' (kernel.bind)
        kernel_only = ('p', 'w', 'rp')
        deriv = bind(rig_deriv, rp, drop=kernel_only)
        piece = bind(valve_piece, rp, drop=kernel_only, namespace={
            'rk4_plant': rk4_step2, 'rig_deriv': deriv,
            'rk4_rig': bind(rk4_rig, None, drop=kernel_only, namespace={'rig_deriv': deriv})})
        self._command = bind(valve_command, rp)
        #: ``integrate(deriv, s, t, x1, x2, h)``: :func:`valve_integrate` of ``deriv(t, x1,
        #: x2, u)`` over [t, t + h] from the line's state s (:attr:`s`)
        self.integrate = bind(valve_integrate, rp, drop=kernel_only,
                              namespace={'valve_piece': piece})

    @property
    def u_set(self) -> float:
        """The valve's set point now."""
        return self.s[U_SET]

    @property
    def u_out(self) -> float:
        """What the muscles' pressures are at."""
        return self.s[U_OUT]

    @property
    def stuck_steps(self) -> int:
        """The integration steps the joint stayed stuck."""
        return int(self.s[STUCK])

    def command(self, t: float, u: float) -> None:
        """The driver sets u at time t; the valve follows ``delay`` later."""
        while not self._command(self.s, t, u):      # the ring is full: twice the room
            s = self.s
            k = (len(s) - RING) // 2
            head, c = int(s[HEAD]), int(s[COUNT])
            ring = [s[RING + 2 * ((head + i) % k) + j] for i in range(c) for j in (0, 1)]
            self.s = s[:RING] + ring + [0.0] * (2 * k)
            self.s[HEAD] = 0.0


class Encoder:
    """x1 counted by an encoder, and x2 as a driver computes it from the counts
    (:func:`encoder_reading`).

    Args:
        cfg: counts per revolution and the velocity filter's corner.
    """

    def __init__(self, cfg: SensorConfig) -> None:
        self.q = _TWO_PI / cfg.counts_per_rev if cfg.counts_per_rev else 0.0   # rad per count
        self.wc = _TWO_PI * cfg.velocity_cutoff
        self.e = [0.0, 0.0, 0.0, 0.0]           # encoder_reading's state
        self._reading = bind(encoder_reading, (self.q, self.wc))

    @property
    def x2(self) -> float:
        """The filtered velocity last reported."""
        return self.e[3]

    def count(self, x1: float) -> int:
        """The encoder's count at angle x1 (the nearest count: a zeroed incremental encoder)."""
        return round(x1 / self.q)

    def sample(self, t: float, x1: float, x2: float) -> tuple[float, float]:
        """(x1, x2) as the driver reports them at time t; exact when the encoder is off."""
        if not self.q:
            return x1, x2
        return self._reading(self.e, t, self.count(x1))

    def reading(self, t: float, n: int) -> tuple[float, float]:
        """(x1, x2) from the count n sampled at time t: what a driver computes from a board's
        counts (valve_driver), and :meth:`sample` from the exact angle."""
        return self._reading(self.e, t, n)
