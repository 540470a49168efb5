"""A state observer for the velocity the command uses: a Kalman filter on the identified model
(48), with the valve's first-order lag as a third state and, optionally, the acceleration the
model misses as a fourth, driven by the applied voltage and corrected by the encoder's position
alone.

The model, in continuous time, with w the valve's output (tau = 0: w = u, no state of its own)
and d an acceleration disturbance (``disturbance_noise`` = 0: none):

    x1' = x2
    x2' = d1 x1 + d2 x2 + b0 w + c + d + a      a: the unmodelled acceleration, white
    w'  = (u - w) / tau
    d'  = j                                      j: white; d a random walk
    y   = x1 + n                                 n: the position's noise (an encoder's q/sqrt(12))

discretized over the control period T with u held (ZOH), and a (j) held over each period as
white noise of standard deviation ``accel_noise`` (``disturbance_noise``): the piecewise-
constant white acceleration model, whose steady state on the double integrator is Kalata's
closed form (:func:`kalata`). d is what a rig's dry friction, hysteresis, load and model error
add to (48) and change slowly against the period: estimated, it leaves x2's estimate unbiased
where a white a alone lets the filter lean on a wrong model. The filter runs with its
steady-state gain (the discrete algebraic Riccati equation's, computed once): a few
multiply-adds a step, and the covariance it would converge to is known (``covariance``).

The same fixed-gain filter on the double integrator with gains (alpha, beta / T) is the
alpha-beta filter (:func:`alpha_beta`), the simpler one the issue compares with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_control.core.errors import ConfigError
from pam_control.core.kernel import bind
from pam_control.core.params import param


#: the length of :func:`observe`'s state array ``xs``
STATE_SIZE = 6
#: the length of :func:`observe`'s parameters ``op``
OP_SIZE = 30


def quantization_noise(counts_per_rev: int) -> float:
    """The standard deviation of an encoder's rounding error, q / sqrt(12) with q = 2 pi / counts
    [rad]: what its position adds as noise when the joint moves across counts."""
    if counts_per_rev <= 0:
        raise ConfigError('counts_per_rev', f'must be > 0, got {counts_per_rev}')
    return 2.0 * math.pi / counts_per_rev / math.sqrt(12.0)


def kalata(lam: float) -> tuple[float, float]:
    """The steady-state gains (alpha, beta) of the Kalman filter of a double integrator with
    piecewise-constant white acceleration, from the tracking index lam = sigma_a T^2 / sigma_y
    (Kalata 1984); the gain on the velocity is beta / T."""
    if not lam > 0.0:
        raise ValueError(f'the tracking index must be > 0, got {lam}')
    r = math.sqrt(lam * lam + 8.0 * lam)
    alpha = -(lam * lam + 8.0 * lam - (lam + 4.0) * r) / 8.0
    beta = (lam * lam + 4.0 * lam - lam * r) / 4.0
    return alpha, beta


def observe(op: tuple[float, ...], xs: np.ndarray, ub: np.ndarray, y: float, u: float,
            x2: float) -> float:
    """One step of the fixed-gain observer in kernel form (the loop's and the compiled
    sweeps' one source): x^- = Phi x + Gamma_u u + Gamma_c, x = x^- + K (y - x^-[0]); returns
    the estimate of x2 (x1's is ``xs[1]``).

    ``op``: (n, delay, Phi by rows (4 x 4, zero-padded for n < 4), Gamma_u, Gamma_c, K);
    the states (x1, x2, w, d), n = 2: (x1, x2), n = 3: (x1, x2, w), n = 4 all four (w's row
    and column zero where the valve has no lag); ``xs``: (started, x1, x2, w, d, the delay
    ring's index); ``ub``: the ring of the last delay + 1 inputs. Not started (xs[0] = 0): the
    state is set from this sample (x1 = y, x2 as given, w = u, d = 0) and x2 returned."""
    (n, dl, p00, p01, p02, p03, p10, p11, p12, p13, p20, p21, p22, p23, p30, p31, p32, p33,
     g0, g1, g2, g3, c0, c1, c2, c3, k0, k1, k2, k3) = op
    if xs[0] == 0.0:
        xs[0], xs[1], xs[2], xs[3], xs[4], xs[5] = 1.0, y, x2, u, 0.0, 0.0
        for j in range(int(dl) + 1):
            ub[j] = u
        return x2
    if dl > 0.0:
        j = int(xs[5])
        ub[j] = u
        j = j + 1 if j < dl else 0
        xs[5] = j
        u = ub[j]
    a, b, w, f = xs[1], xs[2], xs[3], xs[4]
    if n == 4.0:                # (x1, x2, w, d): the valve's lag and the disturbance
        e1 = p00 * a + p01 * b + p02 * w + p03 * f + g0 * u + c0
        e2 = p10 * a + p11 * b + p12 * w + p13 * f + g1 * u + c1
        e3 = p20 * a + p21 * b + p22 * w + p23 * f + g2 * u + c2
        e4 = p30 * a + p31 * b + p32 * w + p33 * f + g3 * u + c3
    elif n == 3.0:              # (x1, x2, w): the valve's lag
        e1 = p00 * a + p01 * b + p02 * w + g0 * u + c0
        e2 = p10 * a + p11 * b + p12 * w + g1 * u + c1
        e3 = p20 * a + p21 * b + p22 * w + g2 * u + c2
        e4 = f
    else:
        e1 = p00 * a + p01 * b + g0 * u + c0
        e2 = p10 * a + p11 * b + g1 * u + c1
        e3 = w
        e4 = f
    nu = y - e1
    xs[1], xs[2], xs[3], xs[4] = e1 + k0 * nu, e2 + k1 * nu, e3 + k2 * nu, e4 + k3 * nu
    return xs[2]


@dataclass
class FixedGainObserver:
    """The fixed-gain observer (:func:`observe`) with its state.

    ``phi`` (n x n), ``gamma_u``, ``gamma_c`` and ``gain`` (n each) as nested tuples of floats;
    n = 2 (x1, x2), 3 (x1, x2, w) or 4 (x1, x2, w, d). ``covariance``: the steady state's
    error covariance after the correction (None where the gains were given, not computed)."""

    phi: tuple[tuple[float, ...], ...]
    gamma_u: tuple[float, ...]
    gamma_c: tuple[float, ...]
    gain: tuple[float, ...]
    covariance: np.ndarray | None = None
    #: the input's transport delay in whole periods: u of ``delay`` steps before drives the
    #: prediction
    delay: int = 0

    def __post_init__(self) -> None:
        n = len(self.gain)
        if not 2 <= n <= 4:
            raise ConfigError('observer', f'2 to 4 states, got {n}')
        rows = [tuple(r) + (0.0,) * (4 - n) for r in self.phi] + [(0.0,) * 4] * (4 - n)
        pad = (0.0,) * (4 - n)
        #: :func:`observe`'s parameters
        self.op = (float(n), float(self.delay), *(v for r in rows for v in r),
                   *self.gamma_u, *pad, *self.gamma_c, *pad, *self.gain, *pad)
        self.xs = np.zeros(STATE_SIZE)
        self.ub = np.zeros(self.delay + 1)
        self._step: Any = None        # the pure path's copy of observe, bound at first use

    @property
    def x(self) -> list[float] | None:
        """The state (x1, x2[, w[, d]]), None before the first sample."""
        return None if self.xs[0] == 0.0 else self.xs[1:1 + len(self.gain)].tolist()

    @x.setter
    def x(self, value: list[float]) -> None:
        self.xs[0] = 1.0
        self.xs[1:1 + len(value)] = value

    def reset(self) -> None:
        """Start afresh: the next sample sets the state (x1 = y, x2 as given, w = u, d = 0)."""
        self.xs[0] = 0.0

    def step(self, y: float, u: float, x2: float = 0.0) -> tuple[float, float]:
        """The estimate (x1, x2) at the sample of position y, u the input held over the period
        that ended there (``x2``: the velocity the state starts from after a reset). Non-finite
        y or u: a clear error, the state kept."""
        if not (math.isfinite(y) and math.isfinite(u) and math.isfinite(x2)):
            raise ValueError(f'observer: non-finite input (y={y}, u={u}, x2={x2})')
        if self._step is None:
            self._step = bind(observe, self.op)
        x2 = self._step(self.xs, self.ub, y, u, x2)
        return float(self.xs[1]), float(x2)


def _discretize(A: np.ndarray, B: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Gamma): Phi = e^{AT} and Gamma = int_0^T e^{As} ds B (the inputs held over T)."""
    from scipy.linalg import expm
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * T)
    return E[:n, :n], E[:n, n:]


def kalman_48(d1: float, d2: float, b0: float, c: float, tau: float, T: float,
              accel_noise: float, position_noise: float, delay: int = 0,
              disturbance_noise: float = 0.0) -> FixedGainObserver:
    """The steady-state Kalman filter of (48) with the valve's lag ``tau`` (0: none) at the
    period T, for the acceleration's noise ``accel_noise`` [rad/s^2] and the position's
    ``position_noise`` [rad]; u reaches the valve ``delay`` periods late; with
    ``disturbance_noise`` [rad/s^3] > 0, the disturbance d as a fourth state."""
    for name, v in (('T', T), ('accel_noise', accel_noise), ('position_noise', position_noise)):
        if not (math.isfinite(v) and v > 0.0):
            raise ConfigError(f'observer.{name}', f'must be finite and > 0, got {v}')
    if not (math.isfinite(disturbance_noise) and disturbance_noise >= 0.0):
        raise ConfigError('observer.disturbance_noise',
                          f'must be finite and >= 0, got {disturbance_noise}')
    if not all(math.isfinite(v) for v in (d1, d2, b0, c, tau)) or tau < 0.0:
        raise ConfigError('observer', f'the model needs finite d1, d2, b0, c and tau >= 0 (got '
                                      f'{d1}, {d2}, {b0}, {c}, {tau})')
    # the states (x1, x2, w, d), of which the model has those it needs: w with a lag, d with
    # a disturbance; B's columns: u, the constant 1, the acceleration a, the disturbance's j
    lag = 1.0 / tau if tau > 0.0 else 0.0
    A4 = np.array([[0.0, 1.0, 0.0, 0.0], [d1, d2, b0, 1.0], [0.0, 0.0, -lag, 0.0],
                   [0.0, 0.0, 0.0, 0.0]])
    B4 = np.array([[0.0, 0.0, 0.0, 0.0], [0.0 if tau > 0.0 else b0, c, 1.0, 0.0],
                   [lag, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    keep = [0, 1] + ([2] if tau > 0.0 else []) + ([3] if disturbance_noise > 0.0 else [])
    phi, gam = _discretize(A4[np.ix_(keep, keep)], B4[keep], T)
    g_a, g_j = gam[:, 2:3], gam[:, 3:4]
    Q = g_a @ g_a.T * accel_noise ** 2 + g_j @ g_j.T * disturbance_noise ** 2
    n = len(keep)
    H = np.zeros((1, n))
    H[0, 0] = 1.0
    R = np.array([[position_noise ** 2]])
    from scipy.linalg import solve_discrete_are
    Pp = solve_discrete_are(phi.T, H.T, Q, R)      # the predicted covariance
    K = Pp @ H.T / float((H @ Pp @ H.T + R)[0, 0])
    P = (np.eye(n) - K @ H) @ Pp
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(P))):
        raise ConfigError('observer', 'the Riccati equation has no finite solution for this '
                                      'model (is x1 observable?)')
    if keep == [0, 1, 3]:
        # d without a lag: in observe's layout, w's row and column zero (w = 0 throughout)
        phi, gam, K, P = (_embed(m, keep) for m in (phi, gam, K, P))
    return FixedGainObserver(tuple(tuple(float(v) for v in row) for row in phi),
                             tuple(float(v) for v in gam[:, 0]),
                             tuple(float(v) for v in gam[:, 1]),
                             tuple(float(v) for v in K[:, 0]), P, delay)


def _embed(m: np.ndarray, keep: list[int]) -> np.ndarray:
    """The rows (and, for a square matrix, the columns) of the states ``keep`` placed in the
    four states' layout, zeros elsewhere."""
    if m.shape[0] == m.shape[1]:
        out = np.zeros((4, 4))
        out[np.ix_(keep, keep)] = m
    else:
        out = np.zeros((4, m.shape[1]))
        out[keep] = m
    return out


def alpha_beta(alpha: float, beta: float, T: float) -> FixedGainObserver:
    """The alpha-beta filter: the fixed-gain observer of a double integrator, gains (alpha,
    beta / T); stable for 0 < alpha < 1 and 0 < beta < 4 - 2 alpha."""
    if not (0.0 < alpha < 1.0 and 0.0 < beta < 4.0 - 2.0 * alpha and T > 0.0):
        raise ConfigError('observer', f'alpha-beta needs 0 < alpha < 1, 0 < beta < 4 - 2 alpha '
                                      f'and T > 0 (got {alpha}, {beta}, {T})')
    return FixedGainObserver(((1.0, T), (0.0, 1.0)), (0.0, 0.0), (0.0, 0.0),
                             (alpha, beta / T))


@dataclass(frozen=True)
class Observer:
    """Not in the paper: where the law's x2 comes from (docs/rig.md, the observer)."""

    kind: str = param('none', description="the velocity the law uses: none (the joint state's "
                                         "x2, the paper's law unchanged), kalman (the steady-"
                                         'state Kalman filter of (48) with the valve lag, from '
                                         'the position and the applied u), alpha_beta (the '
                                         "double integrator's, Kalata's gains for the same "
                                         'noise levels)',
                      choices=('none', 'kalman', 'alpha_beta'))
    d1: float = param(0.0, description="the observer's model (48): d1 (pam-identify's fit)",
                      unit='1/s^2')
    d2: float = param(0.0, description="the observer's model (48): d2", unit='1/s')
    c: float = param(0.0, description="the observer's model (48): its constant term",
                     unit='rad/s^2')
    valve_tau: float = param(0.0, description="the valve's first-order lag, the model's third "
                                              'state (0: none)', unit='s', low=0.0)
    valve_delay: float = param(0.0, description="the valve's transport delay, in whole control "
                                                'periods (rounded)', unit='s', low=0.0)
    accel_noise: float = param(50.0, description='the acceleration the model misses, as white '
                                                 'noise held over each period (pam-identify '
                                                 'writes it): higher follows faster, smooths '
                                                 'less', unit='rad/s^2', low=0.0, low_open=True)
    disturbance_noise: float = param(0.0, description='kalman: the acceleration disturbance '
                                                     "(friction, hysteresis, load, the model's "
                                                     'error) as a fourth state, a random walk '
                                                     'whose rate is white noise of this size '
                                                     'held over each period; 0: no such state',
                                     unit='rad/s^3', low=0.0)
    position_noise: float = param(4.4e-4, description="the position's noise (an encoder: "
                                                      'q/sqrt(12), 4.4e-4 rad at 4096 counts; '
                                                      'pam-identify writes it)', unit='rad',
                                  low=0.0, low_open=True)
    period: float = param(0.0, description='the period the filter is discretized at; 0: the '
                                           "first step's (lockstep and offline: exact)",
                          unit='s', low=0.0)


class VelocityObserver:
    """The observer of one loop: built at the control period once it is known, started again
    after a gap or a reset (from the joint state's x2), rebuilt if the period moves by more
    than 10 %."""

    __slots__ = ('o', 'b0', 'f', 'T')

    def __init__(self, o: Observer, b0: float) -> None:
        self.o, self.b0 = o, b0
        self.f: FixedGainObserver | None = None
        self.T = 0.0
        if o.period > 0.0:
            self._build(o.period)

    def filter_at(self, T: float) -> FixedGainObserver:
        """The filter of this configuration discretized at the period T."""
        o = self.o
        if o.kind == 'kalman':
            return kalman_48(o.d1, o.d2, self.b0, o.c, o.valve_tau, T, o.accel_noise,
                             o.position_noise, int(round(o.valve_delay / T)),
                             o.disturbance_noise)
        return alpha_beta(*kalata(o.accel_noise * T * T / o.position_noise), T)

    def _build(self, T: float) -> None:
        self.f = self.filter_at(T)
        self.T = T

    def reset(self) -> None:
        if self.f is not None:
            self.f.reset()

    def x2(self, x1: float, x2: float, u: float, dt: float, period: float | None) -> float:
        """The velocity for the law at a sample of position ``x1`` (``x2`` the joint
        state's), u held over the last period, dt the time since the last sample (0: the
        first, or after a gap: the filter starts again), ``period`` the loop's learnt one."""
        f = self.f
        if f is None:
            if not dt > 0.0:
                return x2
            self._build(dt)
            f = self.f
        elif not dt > 0.0:
            f.reset()
        elif self.o.period == 0.0 and period is not None and abs(period - self.T) > 0.1 * self.T:
            self._build(period)
            f = self.f
        return f.step(x1, u, x2)[1]
