"""The observer's noise levels from the excitation's data (controller.observer, pam-identify).

- **The position's noise.** An encoder's x1 lies on a grid of step q: its rounding error is
  q / sqrt(12) (:func:`~pam_control.core.control.observer.quantization_noise`). q is read from
  the data (the smallest step between samples, checked against every sample); a position off
  any grid gets the spread of its difference to a zero-phase low-pass of itself.
- **The acceleration the model misses**, white (``accel_noise``) and as a random walk, the
  filter's fourth state (``disturbance_noise``, 0 among the candidates: none). Not the fit's
  residual: that is the part of it in the fitted band, low-passed, while the friction, the
  hysteresis and the valve's nonlinearity that (48) lacks reach the observer whole. It is the
  maximum-likelihood choice over a grid of log-spaced candidates: each pair runs the filter
  over the recorded position and applied input, causally as the loop would, and its
  innovations y_k - H x_k^- are scored by the Gaussian likelihood with the variance the filter
  itself expects (log S + nu^2 / S per sample). On the filter's own model (white acceleration,
  or with a random-walk disturbance) it finds the true levels; where the model is wrong, the
  innovations' ratio nu^2 / S of the choice says how wrong (1: consistent). On rig_sin's
  excitation the disturbance state is the likelier by 0.14 per sample (1000 rad/s^3 and
  10 rad/s^2, against 56 rad/s^2 alone): the rig's friction and hysteresis are not white.
  (Choosing the candidate nearest a zero-phase derivative of the position was tried first:
  biased to slow filters by the reference's own low-pass, 56 for a true 300 rad/s^2.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_control.core.control.observer import FixedGainObserver, kalman_48

#: the candidates of accel_noise [rad/s^2], log-spaced: 3 to 3000
CANDIDATES = tuple(float(v) for v in np.round(np.logspace(0.5, 3.5, 13), 3))
#: the candidates of disturbance_noise [rad/s^3]: none, and log-spaced 10 to 1e5
DISTURBANCE_CANDIDATES = (0.0,) + tuple(float(v) for v in np.round(np.logspace(1, 5, 9), 1))


@dataclass(frozen=True)
class NoiseLevels:
    """What pam-identify writes under controller.observer: the position's noise [rad] (and
    the encoder's step q, None off a grid), the acceleration's [rad/s^2] and the
    disturbance's [rad/s^3]; for each candidate (sigma_a, sigma_d, the innovations' negative
    log-likelihood per sample up to a constant, their mean square over the variance the
    filter expects); that ratio for the one chosen (1: the filter's own model explains the
    data)."""

    position_noise: float
    q: float | None
    accel_noise: float
    disturbance_noise: float
    table: tuple[tuple[float, float, float, float], ...]
    consistency: float

    def summary(self) -> dict[str, object]:
        return {'position_noise': self.position_noise, 'encoder_step': self.q,
                'accel_noise': self.accel_noise, 'disturbance_noise': self.disturbance_noise,
                'candidates': [dict(zip(('accel_noise', 'disturbance_noise', 'nll',
                                         'innovation_ratio'), r)) for r in self.table],
                'innovation_ratio': self.consistency}

    def nll(self, sigma_a: float, sigma_d: float = 0.0) -> float:
        """The score of the candidate (sigma_a, sigma_d)."""
        return next(r[2] for r in self.table if r[0] == sigma_a and r[1] == sigma_d)


def encoder_step(x1: np.ndarray) -> float | None:
    """The grid x1 lies on (an encoder's step q), or None: the smallest step between samples,
    refined by least squares over every sample's count, if every sample is a whole number of
    it (to 1e-3 q: a file's printed digits)."""
    d = np.abs(np.diff(x1))
    d = d[d > 1e-12]
    if d.size < 10:
        return None
    q = float(np.min(d))
    k = np.rint(x1 / q)
    if np.any(k):
        q = float(np.dot(k, x1) / np.dot(k, k))
    r = x1 / q
    return q if float(np.max(np.abs(r - np.rint(r)))) < 1e-3 else None


def position_noise(x1: np.ndarray, T: float, cutoff: float) -> tuple[float, float | None]:
    """(sigma_y, q): q / sqrt(12) on an encoder's grid, else the spread of x1 about its
    zero-phase low-pass at ``cutoff``, floored at 1e-9 rad."""
    q = encoder_step(x1)
    if q is not None:
        return q / math.sqrt(12.0), q
    from scipy.signal import butter, filtfilt
    b, a = butter(4, min(cutoff * 2.0 * T, 0.9))
    return max(float(np.std(x1 - filtfilt(b, a, x1))), 1e-9), None


def _closed_loop(f: FixedGainObserver) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the filter as a linear system: x_k = A x_{k-1} + B (u_{k-delay}, 1, y_k), with
    A = (I - K H) Phi and B = (I - K H) (Gamma_u, Gamma_c), K."""
    phi = np.array(f.phi)
    n = phi.shape[0]
    K = np.array(f.gain)
    M = np.eye(n) - np.outer(K, np.eye(n)[0])
    return M @ phi, np.column_stack([M @ np.array(f.gamma_u), M @ np.array(f.gamma_c), K])


def _response(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray,
              inputs: tuple[np.ndarray, ...]) -> np.ndarray:
    """The output C s_k + D w_k of s_{k+1} = A s_k + B w_k from s_0 = 0, for the input
    columns w = ``inputs``: a transfer function per input (scipy.signal.lfilter)."""
    from scipy.signal import lfilter, ss2tf
    out = np.zeros(len(inputs[0]))
    for j, w in enumerate(inputs):
        num, den = ss2tf(A, B, C.reshape(1, -1), D.reshape(1, -1), input=j)
        out += lfilter(num[0], den, w)
    return out


def _inputs(x1: np.ndarray, u: np.ndarray, delay: int) -> tuple[np.ndarray, ...]:
    ud = np.concatenate([np.full(delay, u[0]), u[:len(u) - delay]]) if delay else u
    return ud, np.ones(len(x1)), x1


def observer_velocity(x1: np.ndarray, u: np.ndarray, T: float, model: tuple[float, ...],
                      sigma_a: float, sigma_y: float, delay: int,
                      sigma_d: float = 0.0) -> np.ndarray:
    """x2 as the loop's observer estimates it, sample by sample (u[k]: the input held over the
    period that ends at sample k), from a zero state: the filter is linear and time-invariant
    (:func:`_closed_loop`), so x2 is the sum of three transfer functions' outputs, not a loop
    over the samples."""
    f = kalman_48(*model, T, sigma_a, sigma_y, delay, sigma_d)
    A, B = _closed_loop(f)
    return _response(A, B, A[1], B[1], _inputs(x1, u, delay))


def innovations(x1: np.ndarray, u: np.ndarray, T: float, model: tuple[float, ...],
                sigma_a: float, sigma_y: float, delay: int,
                sigma_d: float = 0.0) -> tuple[np.ndarray, float]:
    """The filter's innovations y_k - H x_k^- over the data, and their variance S = H P^- H'
    + R in the filter's own steady state (R / (1 - K_0))."""
    f = kalman_48(*model, T, sigma_a, sigma_y, delay, sigma_d)
    A, B = _closed_loop(f)
    phi0 = np.array(f.phi[0])
    # x_k^- = Phi x_{k-1} + Gamma_u u + Gamma_c, with x_{k-1} the state s_k of _response
    nu = _response(A, B, -phi0, np.array([-f.gamma_u[0], -f.gamma_c[0], 1.0]),
                   _inputs(x1, u, delay))
    return nu, sigma_y ** 2 / (1.0 - f.gain[0])


def noise_levels(x1: np.ndarray, u: np.ndarray, T: float, model: tuple[float, ...],
                 delay: int, cutoff: float, settle: float = 1.0,
                 candidates: tuple[float, ...] = CANDIDATES,
                 disturbance: tuple[float, ...] = DISTURBANCE_CANDIDATES) -> NoiseLevels:
    """The observer's noise levels from a recorded excitation (x1 as measured, u applied over
    the period ending at each sample, period T) and the fitted ``model`` (d1, d2, b0, c,
    tau): see the module's docstring; every pair of ``candidates`` and ``disturbance``. The
    first ``settle`` seconds (the filter's start) are not scored."""
    sigma_y, q = position_noise(x1, T, cutoff)
    k0 = min(int(settle / T), len(x1) // 2)
    table = []
    for sd in disturbance:
        for s in candidates:
            nu, S = innovations(x1, u, T, model, s, sigma_y, delay, sd)
            r = float(np.mean(nu[k0:] ** 2) / S)
            table.append((s, sd, math.log(S) + r, r))
    best = min(table, key=lambda row: row[2])
    return NoiseLevels(sigma_y, q, best[0], best[1], tuple(table), best[3])


def observer_model(fit: object) -> tuple[tuple[float, ...], int]:
    """The observer's model from a fit: (d1, d2, b0, c, tau) and the input's delay in periods
    (the valve's, rounded, where the fit has a valve; else the fit's input delay)."""
    p: Any = fit
    tau = p.tau or 0.0
    delay = int(round((p.valve_delay or 0.0) / p.period)) if p.tau is not None else p.delay
    return (p.d1, p.d2, p.b0, p.c, tau), delay


def observer_parameters(fit: object, levels: NoiseLevels, kind: str) -> dict[str, Any]:
    """controller.observer.* for a params file: ``kind`` on the fitted model and the levels."""
    (d1, d2, _, c, tau), delay = observer_model(fit)
    period: float = fit.period
    return {'controller.observer.kind': kind,
            'controller.observer.d1': float(d1), 'controller.observer.d2': float(d2),
            'controller.observer.c': float(c),
            'controller.observer.valve_tau': float(round(tau, 6)),
            'controller.observer.valve_delay': float(round(delay * period, 6)),
            'controller.observer.accel_noise': levels.accel_noise,
            'controller.observer.disturbance_noise': levels.disturbance_noise,
            'controller.observer.position_noise': float(f'{levels.position_noise:.6g}')}
