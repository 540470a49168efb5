"""A state observer for the velocity the command uses: a Kalman filter on the identified model
(48), with the valve's first-order lag as a third state, driven by the applied voltage and
corrected by the encoder's position alone.

The model, in continuous time, with w the valve's output (tau = 0: w = u, no third state):

    x1' = x2
    x2' = d1 x1 + d2 x2 + b0 w + c + a          a: the unmodelled acceleration
    w'  = (u - w) / tau
    y   = x1 + n                                 n: the position's noise (an encoder's q/sqrt(12))

discretized over the control period T with u held (ZOH), and a held over each period as white
noise of standard deviation ``accel_noise`` (the piecewise-constant white acceleration model:
on the double integrator its steady state is Kalata's closed form, :func:`kalata`). The filter
runs with its steady-state gain (the discrete algebraic Riccati equation's, computed once): a
few multiply-adds a step, and the covariance it would converge to is known (``covariance``).

The same fixed-gain filter on the double integrator with gains (alpha, beta / T) is the
alpha-beta filter (:func:`alpha_beta`), the simpler one the issue compares with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pam_control.core.errors import ConfigError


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


@dataclass
class FixedGainObserver:
    """x^- = Phi x + Gamma_u u + Gamma_c, x = x^- + K (y - x^-[0]): the observer a step.

    ``phi`` (n x n), ``gamma_u``, ``gamma_c`` and ``gain`` (n each) as nested tuples of floats;
    n = 2 (x1, x2) or 3 (x1, x2, w). ``covariance``: the steady state's error covariance after
    the correction (None where the gains were given, not computed)."""

    phi: tuple[tuple[float, ...], ...]
    gamma_u: tuple[float, ...]
    gamma_c: tuple[float, ...]
    gain: tuple[float, ...]
    covariance: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.x: list[float] | None = None

    def reset(self) -> None:
        """Start afresh: the next sample sets the state (x1 = y, x2 = 0, w = u)."""
        self.x = None

    def step(self, y: float, u: float) -> tuple[float, float]:
        """The estimate (x1, x2) at the sample of position y, u the input held over the period
        that ended there. Non-finite y or u: a clear error, the state kept."""
        if not (math.isfinite(y) and math.isfinite(u)):
            raise ValueError(f'observer: non-finite input (y={y}, u={u})')
        x = self.x
        if x is None:
            self.x = [y, 0.0, u][:len(self.gain)]
            return y, 0.0
        phi, gu, gc, k = self.phi, self.gamma_u, self.gamma_c, self.gain
        pred = [sum(p * xi for p, xi in zip(row, x)) + gu[i] * u + gc[i]
                for i, row in enumerate(phi)]
        nu = y - pred[0]
        self.x = x = [pi + ki * nu for pi, ki in zip(pred, k)]
        return x[0], x[1]


def _discretize(A: np.ndarray, B: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Gamma): Phi = e^{AT} and Gamma = int_0^T e^{As} ds B (the inputs held over T)."""
    from scipy.linalg import expm
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * T)
    return E[:n, :n], E[:n, n:]


def kalman_48(d1: float, d2: float, b0: float, c: float, tau: float, T: float,
              accel_noise: float, position_noise: float) -> FixedGainObserver:
    """The steady-state Kalman filter of (48) with the valve's lag ``tau`` (0: none) at the
    period T, for the acceleration's noise ``accel_noise`` [rad/s^2] and the position's
    ``position_noise`` [rad]."""
    for name, v in (('T', T), ('accel_noise', accel_noise), ('position_noise', position_noise)):
        if not (math.isfinite(v) and v > 0.0):
            raise ConfigError(f'observer.{name}', f'must be finite and > 0, got {v}')
    if not all(math.isfinite(v) for v in (d1, d2, b0, c, tau)) or tau < 0.0:
        raise ConfigError('observer', f'the model needs finite d1, d2, b0, c and tau >= 0 (got '
                                      f'{d1}, {d2}, {b0}, {c}, {tau})')
    if tau > 0.0:
        A = np.array([[0.0, 1.0, 0.0], [d1, d2, b0], [0.0, 0.0, -1.0 / tau]])
        B = np.array([[0.0, 0.0, 0.0], [0.0, c, 1.0], [1.0 / tau, 0.0, 0.0]])
    else:
        A = np.array([[0.0, 1.0], [d1, d2]])
        B = np.array([[0.0, 0.0, 0.0], [b0, c, 1.0]])
    phi, gam = _discretize(A, B, T)          # columns: u, the constant 1, the acceleration
    g_a = gam[:, 2:3]
    Q = g_a @ g_a.T * accel_noise ** 2
    n = A.shape[0]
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
    return FixedGainObserver(tuple(tuple(float(v) for v in row) for row in phi),
                             tuple(float(v) for v in gam[:, 0]),
                             tuple(float(v) for v in gam[:, 1]),
                             tuple(float(v) for v in K[:, 0]), P)


def alpha_beta(alpha: float, beta: float, T: float) -> FixedGainObserver:
    """The alpha-beta filter: the fixed-gain observer of a double integrator, gains (alpha,
    beta / T); stable for 0 < alpha < 1 and 0 < beta < 4 - 2 alpha."""
    if not (0.0 < alpha < 1.0 and 0.0 < beta < 4.0 - 2.0 * alpha and T > 0.0):
        raise ConfigError('observer', f'alpha-beta needs 0 < alpha < 1, 0 < beta < 4 - 2 alpha '
                                      f'and T > 0 (got {alpha}, {beta}, {T})')
    return FixedGainObserver(((1.0, T), (0.0, 1.0)), (0.0, 0.0), (0.0, 0.0),
                             (alpha, beta / T))
