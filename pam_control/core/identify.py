"""Identification of the linear model (48) from a recorded loop, and a controller from it.

The model, with an offset c for the bias torque and the load:

    x2' = d1 x1 + d2 x2 + b0 u(t - n_d T) + c   [+ b2 x1^2 u, the theta^2 gain (6) drops]

Method (filtered derivatives, then least squares):

1. The samples are put on a uniform grid of period T (the control period); u is the input
   applied over [t_k, t_k + T) (zero-order hold), x1, x2 the sampled state.
2. The acceleration over a period is a_k = (x2[k+1] - x2[k]) / T; its regressors are taken at
   the period's midpoint, (x[k] + x[k+1]) / 2, and u_k. For a ZOH input this is exact to O(T^2).
3. Every column (a, x1, x2, u, 1) goes through the same zero-phase Butterworth low-pass
   (``cutoff``; scipy.signal.filtfilt). A linear filter keeps the linear relation between them
   and removes the noise that differencing amplifies.
4. Ordinary least squares (scipy.linalg.lstsq). Standard errors: the OLS covariance
   s^2 (A^T A)^-1 with the sample count taken as the number of independent samples the filter
   leaves, N T 2 cutoff (filtered residuals are correlated over about 1 / (2 cutoff)).
5. An input delay n_d in whole periods is chosen as the one with the smallest residual over
   0..max_delay.
6. Validation: the fitted model is simulated over the held-out last ``holdout`` share of the
   data, from the measured state at its start, with the measured u, and compared with the
   measured x1 (fit % = 100 (1 - |x1 - x1_sim| / |x1 - mean x1|)).

It refuses (:class:`IdentificationError`, naming what is missing) rather than fit badly: too few
samples or seconds, an input that barely moves, a valve saturated most of the time, parameters
the data cannot determine (relative standard errors above their limits), a low R^2, or b0 <= 0.

:func:`controller_parameters` turns a fit into adaptive_controller parameters by the rule of the
docs/bringup.md: c1 = c2 = clip(bandwidth_ratio * omega_n, c_min, control_rate / rate_ratio),
ck1 = ck2 = c / 4, leakage centres and initial estimates at the fit, the adaptation stated as
time constants (controller.adaptation.tau_*), u_M from the recorded valve range when the valve
was seen to saturate. No ROS import.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pam_control.core.errors import ConfigError


class IdentificationError(ConfigError):
    """The data cannot identify the model; the message says what is missing."""

    def __init__(self, message: str) -> None:
        ValueError.__init__(self, message)
        self.key = 'identification'
        self.message = message

    def __str__(self) -> str:
        return f'cannot identify (48): {self.message}'


@dataclass(frozen=True)
class FitOptions:
    """How :func:`fit` treats the data, and when it refuses."""

    cutoff: float = 20.0          # Hz, zero-phase low-pass on every column
    theta2: bool = False          # also fit b2 of x1^2 u
    max_delay: int = 0            # input delay searched over 0..max_delay periods
    holdout: float = 0.3          # share of the data (the end) kept for validation
    min_duration: float = 5.0     # s
    min_samples: int = 500
    max_saturated: float = 0.5    # share of samples where the valve applied less than asked
    max_rel_se_b0: float = 0.05   # relative standard error of b0 above this: refuse
    max_rel_se_d1: float = 0.10
    min_r2: float = 0.8
    min_validation_fit: float = 60.0   # % on the held-out data (good fits here: 90-94 %)


@dataclass
class Fit:
    """A fit of (48) and what it is worth."""

    d1: float
    d2: float
    b0: float
    c: float
    b2: float | None
    delay: int                    # periods
    se: dict[str, float]
    r2: float
    residual_std: float           # rad/s^2, of the filtered acceleration
    n_samples: int
    n_effective: float
    period: float
    duration: float
    u_range: tuple[float, float]
    saturated_fraction: float
    x1_rms: float
    x2_rms: float
    validation_fit: float         # % (100 = perfect), on the held-out part
    idle_trimmed: float = 0.0     # s of idle input cut from the ends before the fit
    validation: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    @property
    def omega_n(self) -> float:
        """Natural frequency sqrt(-d1) [rad/s] (0 when d1 >= 0: no stiffness)."""
        return math.sqrt(-self.d1) if self.d1 < 0.0 else 0.0

    @property
    def zeta(self) -> float:
        """Damping ratio -d2 / (2 omega_n) (0 without stiffness)."""
        w = self.omega_n
        return -self.d2 / (2.0 * w) if w > 0.0 else 0.0

    def summary(self) -> dict[str, Any]:
        """Everything but the validation series, JSON-ready."""
        out = {k: getattr(self, k) for k in ('d1', 'd2', 'b0', 'c', 'b2', 'delay', 'r2',
                                            'residual_std', 'n_samples', 'n_effective',
                                            'period', 'duration', 'saturated_fraction',
                                            'x1_rms', 'x2_rms', 'validation_fit',
                                            'idle_trimmed')}
        out['se'] = dict(self.se)
        out['u_range'] = list(self.u_range)
        out['omega_n'] = self.omega_n
        out['zeta'] = self.zeta
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in out.items()}


def uniform(t: np.ndarray, x1: np.ndarray, x2: np.ndarray, u: np.ndarray,
            v: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """The samples on a uniform grid of the median period: x1, x2 interpolated, u and v held
    (the input is piecewise constant). Samples must be in increasing time order.

    Raises:
        IdentificationError: fewer than 3 samples, times not increasing, or non-finite values.
    """
    t = np.asarray(t, dtype=float)
    cols = [np.asarray(a, dtype=float) for a in (x1, x2, u)]
    if v is not None:
        cols.append(np.asarray(v, dtype=float))
    if len(t) < 3:
        raise IdentificationError(f'{len(t)} samples: too short')
    if any(len(a) != len(t) for a in cols):
        raise IdentificationError('the series have different lengths')
    if not np.all(np.isfinite(t)) or not all(np.all(np.isfinite(a)) for a in cols):
        raise IdentificationError('non-finite samples in the data')
    dt = np.diff(t)
    if np.any(dt <= 0.0):
        raise IdentificationError('sample times are not strictly increasing')
    T = float(np.median(dt))
    if np.max(np.abs(dt - T)) <= 1e-3 * T:
        return (t, *cols, T)
    grid = t[0] + T * np.arange(int(math.floor((t[-1] - t[0]) / T + 1e-9)) + 1)
    out = [np.interp(grid, t, cols[0]), np.interp(grid, t, cols[1])]
    idx = np.clip(np.searchsorted(t, grid + 1e-9 * T, side='right') - 1, 0, len(t) - 1)
    out += [c[idx] for c in cols[2:]]
    return (grid, *out, T)


def _lowpass(cutoff: float, T: float) -> tuple[np.ndarray, np.ndarray] | None:
    from scipy.signal import butter
    nyq = 0.5 / T
    if cutoff >= 0.9 * nyq:
        return None
    return butter(4, cutoff / nyq)


def _regressors(x1: np.ndarray, x2: np.ndarray, u: np.ndarray, T: float, delay: int,
                theta2: bool) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """a_k and its regressors for k = delay .. n-2."""
    a = (x2[1:] - x2[:-1]) / T
    m1 = 0.5 * (x1[1:] + x1[:-1])
    m2 = 0.5 * (x2[1:] + x2[:-1])
    ud = np.empty_like(u[:-1])
    ud[delay:] = u[:len(u) - 1 - delay]
    ud[:delay] = u[0]
    cols = [m1, m2, ud, np.ones_like(m1)]
    names = ['d1', 'd2', 'b0', 'c']
    if theta2:
        cols.append(m1 * m1 * ud)
        names.append('b2')
    A = np.column_stack(cols)
    return a[delay:], A[delay:], names


def _solve(y: np.ndarray, A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from scipy.linalg import lstsq
    theta, _, _, _ = lstsq(A, y)
    return theta, y - A @ theta


def simulate_48(p: Fit, x1_0: float, x2_0: float, u: np.ndarray, T: float) -> np.ndarray:
    """x1 of the fitted model driven by the held input u (RK4 per period; from x(0))."""
    d1, d2, c, b2 = p.d1, p.d2, p.c, (p.b2 or 0.0)
    ud = np.concatenate([np.full(p.delay, u[0]), u])[:len(u)]
    x1 = np.empty(len(u))
    y1, y2 = x1_0, x2_0
    for k, uk in enumerate(ud):
        x1[k] = y1
        if not (abs(y1) < 1e6 and abs(y2) < 1e6):
            x1[k:] = np.nan
            break

        def f(a: float, b: float, uk: float = uk) -> tuple[float, float]:
            return b, d1 * a + d2 * b + (p.b0 + b2 * a * a) * uk + c
        k1 = f(y1, y2)
        k2 = f(y1 + 0.5 * T * k1[0], y2 + 0.5 * T * k1[1])
        k3 = f(y1 + 0.5 * T * k2[0], y2 + 0.5 * T * k2[1])
        k4 = f(y1 + T * k3[0], y2 + T * k3[1])
        y1 += T / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        y2 += T / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return x1


def fit(t: np.ndarray, x1: np.ndarray, x2: np.ndarray, u: np.ndarray,
        v: np.ndarray | None = None, options: FitOptions = FitOptions()) -> Fit:
    """Fit (48) to a recorded loop.

    Args:
        t: sample times [s] (joint_states stamps).
        x1, x2: measured angle and velocity at t.
        u: the input applied over [t_k, t_k+1) (valve_applied).
        v: the command sent (to measure saturation); None when not recorded.
        options: filter, model options and refusal limits.

    Returns:
        The fit, with its quality and validation.

    Raises:
        IdentificationError: the data cannot identify the model (the message says why).
    """
    o = options
    t, x1, x2, u, *rest = uniform(t, x1, x2, u, v)
    T = rest[-1]
    v = rest[0] if len(rest) == 2 else None
    # only the experiment: a recording that starts before it and ends after it holds idle
    # input at both ends, which identifies nothing and made the held-out part (the end) idle
    # (a weak fit, b0 -18 %, held-out 35.5 %, was not refused)
    t_all = float(t[-1] - t[0])
    moving = np.flatnonzero(np.abs(u - u[0]) > 1e-9 * max(1.0, abs(float(u[0]))))
    if len(moving):
        still = np.flatnonzero(np.abs(u - u[-1]) > 1e-9 * max(1.0, abs(float(u[-1]))))
        i0, i1 = max(int(moving[0]) - 1, 0), min(int(still[-1]) + 2, len(t))
        t, x1, x2, u = t[i0:i1], x1[i0:i1], x2[i0:i1], u[i0:i1]
        v = v[i0:i1] if v is not None else None
    n = len(t)
    duration = float(t[-1] - t[0])
    if n < o.min_samples or duration < o.min_duration:
        raise IdentificationError(f'{n} samples over {duration:.3g} s: too short (needs at '
                                  f'least {o.min_samples} samples and {o.min_duration} s)')
    span = float(np.ptp(u))
    if span < 1e-3 * max(1.0, float(np.max(np.abs(u)))):
        raise IdentificationError(f'the applied input barely moves (range {span:.3g} V): no '
                                  'excitation; run the excitation experiment')
    sat_frac = 0.0
    if v is not None:
        # commands beyond anything the valve was seen to apply: clipped, surely. Not the
        # element-wise u != v, which counts a wall-mode loop's delay (the applied value of a
        # period belongs to an earlier command) as saturation: 2.2 % on a loop that never
        # saturated
        tol = 1e-6 * max(1.0, float(np.max(np.abs(u))))
        sat_frac = float(np.mean((v > np.max(u) + tol) | (v < np.min(u) - tol)))
        if sat_frac > o.max_saturated:
            raise IdentificationError(f'the valve applied less than commanded {100 * sat_frac:.0f}'
                                      f' % of the time (at most {100 * o.max_saturated:.0f} %): '
                                      'saturated; lower the excitation amplitude or the gains')
    if np.ptp(x1) < 1e-6:
        raise IdentificationError('the joint did not move: x1 is constant')
    n_fit = int(round(n * (1.0 - o.holdout)))
    if n_fit < o.min_samples // 2:
        raise IdentificationError(f'only {n_fit} samples left for the fit after the holdout')
    ba = _lowpass(o.cutoff, T)
    best: tuple[float, Any] | None = None
    for d in range(o.max_delay + 1):
        y, A, names = _regressors(x1[:n_fit], x2[:n_fit], u[:n_fit], T, d, o.theta2)
        if ba is not None:
            from scipy.signal import filtfilt
            y = filtfilt(*ba, y)
            A = filtfilt(*ba, A, axis=0)
        theta, res = _solve(y, A)
        ss = float(res @ res)
        if best is None or ss < best[0]:
            best = (ss, (d, y, A, names, theta, res))
    assert best is not None
    d, y, A, names, theta, res = best[1]
    m, k = A.shape
    n_eff = min(float(m), m * T * 2.0 * o.cutoff) if ba is not None else float(m)
    dof = max(n_eff - k, 1.0)
    s2 = float(res @ res) / m * n_eff / dof
    try:
        cov = s2 * np.linalg.inv(A.T @ A) * (m / n_eff)
    except np.linalg.LinAlgError as exc:
        raise IdentificationError('the regressors are linearly dependent: the data do not '
                                  'excite x1, x2 and u independently') from exc
    se = {nm: float(math.sqrt(max(cov[i, i], 0.0))) for i, nm in enumerate(names)}
    est = dict(zip(names, (float(x) for x in theta)))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(res @ res) / ss_tot if ss_tot > 0.0 else 0.0
    if not all(math.isfinite(x) for x in est.values()):
        raise IdentificationError('the least-squares solution is not finite')
    if est['b0'] <= 0.0:
        raise IdentificationError(f'b0 comes out {est["b0"]:.4g} <= 0: the command and the '
                                  'motion do not match (sign, topics, or no excitation)')
    rel_b0 = se['b0'] / est['b0']
    rel_d1 = se['d1'] / max(abs(est['d1']), 1e-12)
    if rel_b0 > o.max_rel_se_b0 or rel_d1 > o.max_rel_se_d1:
        raise IdentificationError(
            f'too little excitation: b0 = {est["b0"]:.4g} +- {se["b0"]:.2g} '
            f'({100 * rel_b0:.1f} %, at most {100 * o.max_rel_se_b0:.0f} %), d1 = '
            f'{est["d1"]:.4g} +- {se["d1"]:.2g} ({100 * rel_d1:.1f} %, at most '
            f'{100 * o.max_rel_se_d1:.0f} %); excite longer, wider or stronger')
    if r2 < o.min_r2:
        raise IdentificationError(f'(48) explains only R^2 = {r2:.3f} of the acceleration (at '
                                  f'least {o.min_r2}): the joint is not linear over this '
                                  'range, or the data are not from one loop')
    p = Fit(d1=est['d1'], d2=est['d2'], b0=est['b0'], c=est['c'], b2=est.get('b2'), delay=d,
            se=se, r2=r2, residual_std=float(np.std(res)), n_samples=n,
            n_effective=n_eff, period=T, duration=duration,
            u_range=(float(np.min(u)), float(np.max(u))), saturated_fraction=sat_frac,
            x1_rms=float(np.sqrt(np.mean(x1 ** 2))), x2_rms=float(np.sqrt(np.mean(x2 ** 2))),
            validation_fit=float('nan'), idle_trimmed=t_all - float(t[-1] - t[0]))
    if n - n_fit > 10:
        sim = simulate_48(p, x1[n_fit], x2[n_fit], u[n_fit:], T)
        meas = x1[n_fit:]
        den = float(np.linalg.norm(meas - meas.mean()))
        ok = np.all(np.isfinite(sim))
        p.validation_fit = (100.0 * (1.0 - float(np.linalg.norm(meas - sim)) / den)
                            if ok and den > 0.0 else -math.inf)
        p.validation = {'t': t[n_fit:], 'x1': meas, 'x1_sim': sim, 'u': u[n_fit:]}
        if not p.validation_fit >= o.min_validation_fit:
            raise IdentificationError(
                f'the fit predicts the held-out data poorly: {p.validation_fit:.1f} % (at least '
                f'{o.min_validation_fit:.0f} %; b0 = {p.b0:.4g}, R^2 {p.r2:.3f}): the joint is '
                'not (48) over this range, or the experiment changed part-way; excite longer '
                'or within a smaller range')
    return p


@dataclass(frozen=True)
class GainRule:
    """The rule that picks the gains from a fit (docs/bringup.md)."""

    bandwidth_ratio: float = 1.2   # c = ratio * omega_n: error dynamics faster than the joint
    c_min: float = 5.0             # rad/s, for a joint with little stiffness
    rate_ratio: float = 25.0       # c <= control_rate / rate_ratio: 40 steps per 1/c at 1 kHz
    tau_adapt: float = 2.0         # s, time constant of d1_hat, d2_hat at the operating scale
    tau_leak: float = 30.0         # s, of the pull back to the leakage centres


def controller_parameters(p: Fit, control_rate: float, rule: GainRule = GainRule()
                          ) -> dict[str, Any]:
    """adaptive_controller parameters (dotted names) from a fit, by ``rule``.

    The stabilising gains: with exact cancellation the error dynamics of (15) are
    z1' = -c1 z1 + z2, z2' = -z1 - c2 z2, poles -c +- j for c1 = c2 = c. The rule sets c a
    margin above the joint's natural frequency, so the loop is faster than the joint, and well
    below the control rate.
    """
    c = min(max(rule.bandwidth_ratio * p.omega_n, rule.c_min), control_rate / rule.rate_ratio)
    c = float(round(c, 3))
    params = {
        'controller.b0': float(p.b0),
        'controller.gains.c1': c,
        'controller.gains.c2': c,
        'controller.gains.ck1': round(c / 4.0, 3),
        'controller.gains.ck2': round(c / 4.0, 3),
        'controller.adaptation.d10': float(p.d1),
        'controller.adaptation.d20': float(p.d2),
        'controller.adaptation.tau_d1': rule.tau_adapt,
        'controller.adaptation.tau_d2': rule.tau_adapt,
        'controller.adaptation.tau_leak': rule.tau_leak,
        'controller.adaptation.x1_scale': round(max(p.x1_rms, 1e-3), 6),
        'controller.adaptation.x2_scale': round(max(p.x2_rms, 1e-3), 6),
        'controller.initial.d1_hat': float(p.d1),
        'controller.initial.d2_hat': float(p.d2),
        # the rest of a complete controller, fixed by the rule: a smooth D term (a real valve
        # must not chatter) and the uncertainty terms of the shipped physical joints
        'controller.robust.d_term': 'tanh',
        'controller.robust.boundary_layer': 0.05,
        'controller.robust.delta_c': 1.0,
        'controller.adaptation.D0': 1.0,
        'controller.adaptation.eta_D': 1.0,
        'controller.adaptation.l_D': 0.1,
        'controller.initial.D_hat': 1.0,
    }
    if p.saturated_fraction > 0.0:
        # the valve was seen to clip: its bound is the largest |u| it applied. Unsaturated
        # data show only a lower bound, and a bound the data did not show is not written
        params['controller.saturation.u_M'] = float(max(abs(p.u_range[0]), abs(p.u_range[1])))
    return params
