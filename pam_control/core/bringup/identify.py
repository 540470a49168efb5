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
   and removes the noise that differencing amplifies. With ``highpass`` > 0 it is a band-pass
   from there, which also removes what the model lacks below it: a slow load (a 0.2 N m load
   at 0.3 Hz biased the valve's lag from 40 to 29 ms; above 1 Hz it came out at 40.0 ms), a
   drifting bias; the offset c is then not fitted (the filter removes a constant).
4. Ordinary least squares (scipy.linalg.lstsq). Standard errors: the OLS covariance
   s^2 (A^T A)^-1 with the sample count taken as the number of independent samples the filter
   leaves, N T 2 cutoff (filtered residuals are correlated over about 1 / (2 cutoff)).
5. An input delay n_d in whole periods is chosen as the one with the smallest residual over
   0..max_delay.
5'. With ``valve`` the input reaches the joint through the valve of a real rig instead: a
   transport delay delta of any length and a first-order pressure lag tau (docs/rig.md),

       tau w' = -w + u(t - delta),   x2' = d1 x1 + d2 x2 + b0 w + c,

   and w over each period is its exact mean for the held u (:func:`valve_input`). (tau, delta)
   are found by separable least squares: for each pair the linear parameters are the OLS
   solution, and the pair minimises the residual (a grid, then Nelder-Mead inside the bounds).
   Their standard errors come from the Jacobian of the whole model in all six parameters at
   the optimum (the same covariance as step 4). tau and delta trade against each other below
   the lag's corner frequency 1 / (2 pi tau); an excitation that does not reach above it
   leaves them poorly separated, which standard errors do not show (they measure noise, not a
   model the data cannot tell apart), so the input's power above the corner is checked.
5''. With ``friction`` a Coulomb term -f_c sign(x2) (per inertia, rad/s^2) joins the model,
   smoothed over ``friction_velocity``. With ``hysteresis`` a Prandtl-Ishlinskii hysteresis
   of x1 does: stop operators of x1 (:func:`stop_operators`) at thresholds of 1-30 % of x1's
   range, their weights linear parameters like d1 (the muscles' Maxwell-slip elements are
   such operators on their contraction).
6. Validation: the fitted model is simulated over the held-out last ``holdout`` share of the
   data, from the measured state at its start, with the measured u, and compared with the
   measured x1 (fit % = 100 (1 - |x1 - x1_sim| / |x1 - mean x1|)).

What the model cannot explain is reported, not hidden: :func:`residual_structure` splits the
residual by the direction of motion in bins of x1. Dry friction and force hysteresis both show
as a split between the two directions (a constant one for Coulomb friction, one that grows with
the force for hysteresis); noise and a missing linear term do not.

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
from collections.abc import Callable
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
    valve: bool = False           # fit the valve's lag tau and a delay of any length
    max_tau: float = 0.2          # s, bounds of the valve's search
    max_valve_delay: float = 0.05  # s
    max_rel_se_tau: float = 0.25  # relative standard error of tau + delta above this: refuse
    friction: bool = False        # also fit a Coulomb term f_c sign(x2)
    highpass: float = 0.0         # Hz; > 0: a band-pass [highpass, cutoff], no offset c
    # x2 of the fit: the recorded one ('measured'), or the central difference of x1
    # ('from_x1'): a driver's velocity from encoder counts lags by its filter (2.2 ms on
    # rig_sin's), which a valve fit takes for transport delay (9.8 ms for 7.5)
    velocity: str = 'measured'
    min_power_above_corner: float = 0.05   # share of u's power above half the lag's corner
    # for tau and delta apart (below it only their sum is reported as resolved)
    min_power_in_band: float = 0.2   # share of u's power inside [highpass, cutoff], or refuse
    friction_velocity: float = 0.01   # rad/s, sign(x2) smoothed as tanh(x2 / this)
    hysteresis: bool = False      # also fit a Prandtl-Ishlinskii hysteresis of x1
    # its stop operators' thresholds, as shares of x1's range (geometric from 1 to 30 %)
    hysteresis_thresholds: tuple[float, ...] = (0.01, 0.02, 0.039, 0.077, 0.15, 0.3)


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
    tau: float | None = None      # s, the valve's lag (valve fits only)
    valve_delay: float | None = None   # s, the delay of any length (valve fits only)
    fc: float | None = None       # rad/s^2, Coulomb friction per inertia (friction fits only)
    # valve fits: False when the excitation stays below the lag's corner, where only
    # tau + delay is determined (the gains use the sum)
    valve_split: bool | None = None
    # the Prandtl-Ishlinskii hysteresis (hysteresis fits only): thresholds [rad] and the
    # weights [1/s^2] of its stop operators in the acceleration
    hysteresis_thresholds: tuple[float, ...] = ()
    hysteresis_weights: tuple[float, ...] = ()
    structure: dict[str, Any] = field(default_factory=dict)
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
                                            'idle_trimmed', 'tau', 'valve_delay', 'fc',
                                            'valve_split')}
        out['hysteresis_thresholds'] = list(self.hysteresis_thresholds)
        out['hysteresis_weights'] = list(self.hysteresis_weights)
        out['structure'] = dict(self.structure)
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


def _lowpass(cutoff: float, T: float, highpass: float = 0.0
             ) -> Callable[..., np.ndarray] | None:
    """The zero-phase filter of every column: a 4th-order Butterworth low-pass at ``cutoff``,
    and a 4th-order high-pass at ``highpass`` after it when that is > 0 (None: no filter
    below Nyquist)."""
    from scipy.signal import butter, filtfilt, sosfiltfilt
    nyq = 0.5 / T
    if highpass > 0.0:
        # the low-pass first: the differenced columns' noise rises as f^2, and a band-pass
        # in one pass let the ends of the record ring for seconds (R^2 0.27 on an encoder's
        # position; 0.65 with the low-pass first; 0.82 with the ends cut too, in fit); then
        # the high-pass, in second-order sections
        low = _lowpass(cutoff, T)
        sos = butter(4, highpass / nyq, btype='highpass', output='sos')
        if low is None:
            return lambda x, axis=-1: sosfiltfilt(sos, x, axis=axis)
        return lambda x, axis=-1: sosfiltfilt(sos, low(x, axis=axis), axis=axis)
    if cutoff >= 0.9 * nyq:
        return None
    b, a = butter(4, cutoff / nyq)
    return lambda x, axis=-1: filtfilt(b, a, x, axis=axis)


def valve_input(u: np.ndarray, T: float, tau: float, delay: float) -> np.ndarray:
    """The mean over each period of w, tau w' = -w + u(t - delay), for u held over each
    period (exact: each period is two pieces of constant input, the delayed u[k-n-1] for
    f T and u[k-n] for (1 - f) T, where delay = (n + f) T). w starts at rest at u[0]."""
    from scipy.signal import lfilter
    u = np.asarray(u, dtype=float)
    n = int(math.floor(delay / T + 1e-9))
    f = min(max(delay / T - n, 0.0), 1.0)
    pad = np.full(n + 1, u[0])
    ua = np.concatenate([pad, u])[:len(u)]          # u[k-n-1], over the first f T
    ub = np.concatenate([pad[:n], u])[:len(u)]      # u[k-n], over the rest
    h1, h2 = f * T, (1.0 - f) * T
    if tau <= 0.0:
        return (ua * h1 + ub * h2) / T
    e1, e2 = math.exp(-h1 / tau), math.exp(-h2 / tau)
    # w at the start of each period: w[k+1] = e1 e2 w[k] + e2 (1 - e1) ua[k] + (1 - e2) ub[k]
    g = e2 * (1.0 - e1) * ua + (1.0 - e2) * ub
    w_next, _ = lfilter([1.0], [1.0, -e1 * e2], g, zi=[e1 * e2 * u[0]])
    w0 = np.concatenate([[u[0]], w_next[:-1]])
    w_mid = e1 * w0 + (1.0 - e1) * ua
    # the integral of w over a piece of length h from w_s toward c: c h + (w_s - c) tau (1 - e)
    return (ua * h1 + (w0 - ua) * tau * (1.0 - e1)
            + ub * h2 + (w_mid - ub) * tau * (1.0 - e2)) / T


def stop_operators(x1: np.ndarray, thresholds: tuple[float, ...]) -> np.ndarray:
    """The stop (elastic-plastic) operators of x1, one column per threshold r: each follows
    the changes of x1 and saturates at +-r, from 0 at the start. A weighted sum of them is the
    Prandtl-Ishlinskii model of a rate-independent hysteresis, linear in its weights; a muscle's
    Maxwell-slip elements are such operators on its contraction (docs/rig.md)."""
    out = np.empty((len(x1), len(thresholds)))
    dx = np.diff(x1, prepend=x1[0])
    for j, r in enumerate(thresholds):
        e = 0.0
        col = out[:, j]
        for k, d in enumerate(dx.tolist()):
            e += d
            e = r if e > r else (-r if e < -r else e)
            col[k] = e
    return out


def _regressors(x1: np.ndarray, x2: np.ndarray, u: np.ndarray, T: float, delay: int,
                theta2: bool, friction_velocity: float = 0.0, offset: bool = True,
                stops: np.ndarray | None = None, x2_smooth: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """a_k and its regressors for k = delay .. n-2 (u already through the valve when the valve
    is fitted: then delay = 0). A Coulomb column when friction_velocity > 0; no offset column
    when the filter is a band-pass (it removes a constant)."""
    a = (x2[1:] - x2[:-1]) / T
    m1 = 0.5 * (x1[1:] + x1[:-1])
    m2 = 0.5 * (x2[1:] + x2[:-1])
    ud = np.empty_like(u[:-1])
    ud[delay:] = u[:len(u) - 1 - delay]
    ud[:delay] = u[0]
    cols = [m1, m2, ud]
    names = ['d1', 'd2', 'b0']
    if offset:
        cols.append(np.ones_like(m1))
        names.append('c')
    if theta2:
        cols.append(m1 * m1 * ud)
        names.append('b2')
    if friction_velocity > 0.0:
        # the sign of a smoothed x2: an encoder's x2 flips by a count's worth from one sample
        # to the next, and its raw sign would be noise near rest
        v = m2 if x2_smooth is None else 0.5 * (x2_smooth[1:] + x2_smooth[:-1])
        cols.append(-np.tanh(v / friction_velocity))
        names.append('fc')
    if stops is not None:
        for j in range(stops.shape[1]):
            cols.append(0.5 * (stops[1:, j] + stops[:-1, j]))
            names.append(f'h{j + 1}')
    A = np.column_stack(cols)
    return a[delay:], A[delay:], names


def refusal_hint(o: FitOptions, structure: dict[str, Any]) -> str:
    """What a fit (48) refuses for too little R^2 says of its residual, and the options, off in
    ``o``, that model it (pam-identify's flags of the same names): the residual following the
    direction of motion is dry friction (``--friction``) or hysteresis (``--hysteresis``); a
    valve's lag or delay (``--valve``) leaves a residual of no direction."""
    hint = ''
    directional = structure['direction_share'] > 0.1 or structure['split_to_drive'] > 0.02
    if directional:
        hint = (f'; the residual follows the direction of motion (a split of '
                f'{100 * structure["split_to_drive"]:.0f} % of the drive): dry friction or '
                'hysteresis, larger than this excitation moves the joint through')
    off = [flag for flag, on, fits in (('--valve', o.valve, True),
                                       ('--friction', o.friction, directional),
                                       ('--hysteresis', o.hysteresis, directional))
           if fits and not on]
    if off:
        hint += (f'; fit what the model lacks: {" ".join(off)} (a valve lag or delay'
                 + (', dry friction, hysteresis' if directional else '') + ')')
    return hint


def residual_structure(res: np.ndarray, x1: np.ndarray, x2: np.ndarray, scale: float,
                       bins: int = 8) -> dict[str, Any]:
    """What is left in a residual that depends on the direction of motion.

    In each of ``bins`` quantile bins of x1 the residual's mean is taken apart for x2 > 0 and
    x2 < 0 (samples at |x2| below 2 % of its RMS are left out: neither direction). The split
    of a bin is mean(x2 > 0) - mean(x2 < 0): dry friction the model lacks gives a constant
    negative split of 2 f_c; force hysteresis gives one that changes with the force along x1.
    ``direction_share`` is the part of the residual's variance those bin-direction means
    explain; ``split_to_drive`` the mean |split| over twice ``scale`` (b0 times the RMS of the
    input): the size of the structure against what the valve drives.
    """
    keep = np.abs(x2) > 0.02 * max(float(np.sqrt(np.mean(x2 ** 2))), 1e-12)
    out: dict[str, Any] = {'bins_x1': [], 'split': [], 'direction_share': 0.0,
                           'mean_split': 0.0, 'split_to_drive': 0.0}
    if keep.sum() < 4 * bins:
        return out
    r, q, s = res[keep], x1[keep], x2[keep] > 0.0
    edges = np.quantile(q, np.linspace(0.0, 1.0, bins + 1))
    idx = np.clip(np.searchsorted(edges, q, side='right') - 1, 0, bins - 1)
    means = np.zeros_like(r)
    splits, centres = [], []
    for b in range(bins):
        inb = idx == b
        up, down = inb & s, inb & ~s
        if up.sum() < 2 or down.sum() < 2:
            continue
        mu, md = float(r[up].mean()), float(r[down].mean())
        means[up], means[down] = mu, md
        splits.append(mu - md)
        centres.append(float(np.median(q[inb])))
    var = float(np.var(r))
    out['bins_x1'], out['split'] = centres, splits
    if splits and var > 0.0:
        out['direction_share'] = float(np.var(means) / var)
        out['mean_split'] = float(np.mean(splits))
        out['split_to_drive'] = float(np.mean(np.abs(splits)) / (2.0 * max(scale, 1e-12)))
    return out


def _solve(y: np.ndarray, A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from scipy.linalg import lstsq
    theta, _, _, _ = lstsq(A, y, lapack_driver='gelsy')     # QR: 5x faster than gelsd
    return theta, y - A @ theta


def simulate_48(p: Fit, x1_0: float, x2_0: float, u: np.ndarray, T: float,
                stops0: np.ndarray | None = None) -> np.ndarray:
    """x1 of the fitted model driven by the held input u (RK4 per period; from x(0)); u is
    what reaches the joint (through the fitted valve, :func:`valve_input`, for a valve fit).
    A fitted hysteresis runs its stop operators on the simulated x1 from ``stops0`` (their
    state at x(0)), held over each period."""
    d1, d2, c, b2, fc = p.d1, p.d2, p.c, (p.b2 or 0.0), (p.fc or 0.0)
    fv = p.structure.get('friction_velocity') or 0.01
    r = p.hysteresis_thresholds
    w = [p.hysteresis_weights[j] for j in range(len(r))]
    e = list(stops0) if stops0 is not None and r else [0.0] * len(r)
    ud = np.concatenate([np.full(p.delay, u[0]), u])[:len(u)]
    x1 = np.empty(len(u))
    y1, y2 = x1_0, x2_0
    for k, uk in enumerate(ud):
        x1[k] = y1
        if not (abs(y1) < 1e6 and abs(y2) < 1e6):
            x1[k:] = np.nan
            break
        h = sum(wj * ej for wj, ej in zip(w, e)) if r else 0.0

        def f(a: float, b: float, uk: float = uk, h: float = h) -> tuple[float, float]:
            return b, (d1 * a + d2 * b + (p.b0 + b2 * a * a) * uk + c + h
                       - (fc * math.tanh(b / fv) if fc else 0.0))
        k1 = f(y1, y2)
        k2 = f(y1 + 0.5 * T * k1[0], y2 + 0.5 * T * k1[1])
        k3 = f(y1 + 0.5 * T * k2[0], y2 + 0.5 * T * k2[1])
        k4 = f(y1 + T * k3[0], y2 + T * k3[1])
        step = T / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        y1 += step
        y2 += T / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        for j, rj in enumerate(r):
            e[j] = min(max(e[j] + step, -rj), rj)
    return x1


def _power_share_above(u: np.ndarray, T: float, f0: float, f_low: float, f_high: float
                       ) -> float:
    """The share of u's power in [f_low, f_high] that lies above f0."""
    U = np.abs(np.fft.rfft(u - np.mean(u))) ** 2
    f = np.fft.rfftfreq(len(u), T)
    band = (f >= max(f_low, 1e-12)) & (f <= f_high)
    total = float(U[band].sum())
    return float(U[band & (f >= f0)].sum()) / total if total > 0.0 else 0.0


def solve_at(profile: Any, valve: list[float], theta: np.ndarray) -> np.ndarray:
    """The prediction A(tau, delta) theta of the filtered acceleration, theta held
    (``profile(tau, delta)`` as in :func:`_fit_valve`)."""
    _, (_, _, A, _, _, _) = profile(*valve)
    return A @ theta


def _fit_valve(profile: Any, o: FitOptions, T: float) -> tuple[tuple[float, float], Any]:
    """(tau, delta) minimising the residual of the linear least squares (``profile(tau,
    delta)`` -> (ss, solution)): a grid over the bounds, then Nelder-Mead from its best."""
    from scipy.optimize import minimize
    taus = np.linspace(0.0, o.max_tau, 11)
    delays = np.linspace(0.0, o.max_valve_delay, 11)
    grid = [(profile(tau, dl)[0], tau, dl) for tau in taus for dl in delays]
    _, tau0, dl0 = min(grid)
    scale = np.array([max(o.max_tau, T), max(o.max_valve_delay, T)])

    def cost(z: np.ndarray) -> float:
        tau, dl = z * scale
        if not (0.0 <= tau <= o.max_tau and 0.0 <= dl <= o.max_valve_delay):
            return math.inf
        return profile(float(tau), float(dl))[0]

    z0 = np.array([tau0, dl0]) / scale
    simplex = np.array([z0, z0 + [0.05, 0.0], z0 + [0.0, 0.05]])
    simplex = np.clip(simplex, 0.0, [o.max_tau / scale[0], o.max_valve_delay / scale[1]])
    if np.linalg.matrix_rank(simplex[1:] - simplex[0]) < 2:
        simplex = np.array([z0, z0 - [0.05, 0.0], z0 - [0.0, 0.05]])
    r = minimize(cost, z0, method='Nelder-Mead',
                 options={'initial_simplex': simplex, 'xatol': 2e-3, 'fatol': 0.0,
                          'maxfev': 200})
    z = r.x if math.isfinite(r.fun) and r.fun <= min(grid)[0] else z0
    tau, dl = (float(max(v, 0.0)) for v in z * scale)
    return (tau, dl), profile(tau, dl)


def _experiment(t: np.ndarray, x1: np.ndarray, x2: np.ndarray, u: np.ndarray,
                v: np.ndarray | None, o: FitOptions) -> tuple[Any, ...]:
    """The samples on a uniform grid, x2 as the fit takes it, and only the experiment: a
    recording that starts before it and ends after it holds idle input at both ends, which
    identifies nothing and made the held-out part (the end) idle (a weak fit, b0 -18 %,
    held-out 35.5 %, was not refused). Returns (t, x1, x2, u, v, T, the whole record's
    length)."""
    t, x1, x2, u, *rest = uniform(t, x1, x2, u, v)
    T = rest[-1]
    if o.velocity not in ('measured', 'from_x1'):
        raise IdentificationError(f'velocity must be measured or from_x1, not {o.velocity!r}')
    if o.velocity == 'from_x1':
        x2 = np.gradient(x1, T)
    v = rest[0] if len(rest) == 2 else None
    t_all = float(t[-1] - t[0])
    moving = np.flatnonzero(np.abs(u - u[0]) > 1e-9 * max(1.0, abs(float(u[0]))))
    if len(moving):
        still = np.flatnonzero(np.abs(u - u[-1]) > 1e-9 * max(1.0, abs(float(u[-1]))))
        i0, i1 = max(int(moving[0]) - 1, 0), min(int(still[-1]) + 2, len(t))
        t, x1, x2, u = t[i0:i1], x1[i0:i1], x2[i0:i1], u[i0:i1]
        v = v[i0:i1] if v is not None else None
    return t, x1, x2, u, v, T, t_all


def _excited(t: np.ndarray, x1: np.ndarray, u: np.ndarray, v: np.ndarray | None,
             o: FitOptions) -> float:
    """The refusals of data that cannot identify anything: too short, an input that barely
    moves, a valve that saturated, a joint that did not move. Returns the saturated share."""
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
    return sat_frac


class _Regression:
    """(48)'s least squares on the fit's part of the record: the columns, filtered (the input's
    anew for each valve), and the solution for an input and a delay."""

    def __init__(self, x1: np.ndarray, x2: np.ndarray, u: np.ndarray, T: float, n_fit: int,
                 o: FitOptions) -> None:
        n = len(x1)
        self.o, self.T, self.n_fit, self.u = o, T, n_fit, u
        self.ba = _lowpass(o.cutoff, T, o.highpass)
        self.fv = fv = o.friction_velocity if o.friction else 0.0
        # With the band-pass the columns are built and filtered over the whole record and the
        # fit takes its first part less ``edge`` samples at each end: a record cut at the
        # held-out part, or ending, starts the high-pass's transient from a noisy acceleration
        # (an encoder's: R^2 0.65 where 0.82 was in the data). The low-pass alone filters the
        # fit's part as it always did.
        nf, edge = (n, int(math.ceil(1.0 / (o.highpass * T)))) if o.highpass > 0.0 \
            else (n_fit, 0)
        if n_fit - 1 - 2 * edge < o.min_samples // 2:
            raise IdentificationError(f'{n_fit} samples before the held-out part leave fewer '
                                      f'than {o.min_samples // 2} once the band-pass edges '
                                      f'({edge} each) are cut: record longer, or lower '
                                      '--highpass')
        self.nf, self.edge = nf, edge
        self.h_r = tuple(float(np.ptp(x1)) * r for r in o.hysteresis_thresholds) \
            if o.hysteresis else ()
        self.stops = stop_operators(x1[:nf], self.h_r) if o.hysteresis else None
        smooth = _lowpass(o.cutoff, T) if fv else None
        self.x2_s = smooth(x2[:nf]) if smooth is not None else None
        self.x1, self.x2 = x1, x2
        self.fixed: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # filtered y, columns by d

    def solve(self, uu: np.ndarray, d: int) -> tuple[float, tuple[Any, ...]]:
        """The solution for the input uu delayed d periods: (its squared residual, (d, y, A,
        names, theta, residual))."""
        o, ba, nf, edge, n_fit = self.o, self.ba, self.nf, self.edge, self.n_fit
        y, A, names = _regressors(self.x1[:nf], self.x2[:nf], uu, self.T, d, o.theta2, self.fv,
                                  offset=o.highpass <= 0.0, stops=self.stops,
                                  x2_smooth=self.x2_s)
        if ba is not None:
            # only the input's columns change with the valve's (tau, delta): the others are
            # filtered once per delay
            moving = [j for j, nm in enumerate(names) if nm in ('b0', 'b2')]
            if d not in self.fixed:
                self.fixed[d] = (ba(y), ba(A, axis=0))
            y, Af = self.fixed[d][0], self.fixed[d][1].copy()
            Af[:, moving] = ba(A[:, moving], axis=0)
            A = Af
        if edge:                                  # rows k = j + d of a_k; keep edge..n_fit-edge
            rows = slice(max(edge - d, 0), n_fit - 1 - edge - d)
            y, A = y[rows], A[rows]
        theta, res = _solve(y, A)
        return float(res @ res), (d, y, A, names, theta, res)

    def profile(self, tau: float, dl: float) -> tuple[float, tuple[Any, ...]]:
        """The solution with the input through a valve of lag tau and delay dl [s]."""
        return self.solve(valve_input(self.u[:self.nf], self.T, tau, dl), 0)

    def best(self) -> tuple[tuple[float, float] | None, tuple[Any, ...]]:
        """The valve (searched, with FitOptions.valve) or the delay in periods (0..max_delay)
        that fits best, and its solution."""
        o = self.o
        if o.valve:
            valve, (_, sol) = _fit_valve(self.profile, o, self.T)
            return valve, sol
        best: tuple[float, Any] | None = None
        for d in range(o.max_delay + 1):
            ss, sol = self.solve(self.u[:self.nf], d)
            if best is None or ss < best[0]:
                best = (ss, sol)
        assert best is not None
        return None, best[1]


def _covariance(reg: _Regression, valve: tuple[float, float] | None, A: np.ndarray,
                theta: np.ndarray, res: np.ndarray) -> tuple[np.ndarray, float]:
    """The estimates' covariance, with the valve's two parameters beside the linear ones
    (their columns of the Jacobian by central differences, one-sided at the bound 0), over
    the effective number of samples of filtered data. Returns (covariance, n_eff)."""
    T, o = reg.T, reg.o
    m = A.shape[0]
    J = A
    if valve is not None:
        cols = []
        for i, h in ((0, max(1e-4, 1e-3 * valve[0])), (1, max(2e-2 * T, 1e-3 * valve[1]))):
            lo, hi = list(valve), list(valve)
            lo[i], hi[i] = max(valve[i] - h, 0.0), valve[i] + h
            ya = solve_at(reg.profile, lo, theta)
            yb = solve_at(reg.profile, hi, theta)
            cols.append((yb - ya) / (hi[i] - lo[i]))
        J = np.column_stack([A, *cols])
    kk = J.shape[1]
    n_eff = min(float(m), m * T * 2.0 * o.cutoff) if reg.ba is not None else float(m)
    dof = max(n_eff - kk, 1.0)
    s2 = float(res @ res) / m * n_eff / dof
    try:
        cov = s2 * np.linalg.inv(J.T @ J) * (m / n_eff)
    except np.linalg.LinAlgError as exc:
        raise IdentificationError('the regressors are linearly dependent: the data do not '
                                  'excite x1, x2 and u independently') from exc
    return cov, n_eff


def _identifiable(est: dict[str, float], se: dict[str, float], o: FitOptions) -> None:
    """The refusals of a solution the data do not determine: not finite, b0 <= 0, standard
    errors of b0 or d1 beyond their limits."""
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


def _valve_determined(valve: tuple[float, float], names: list[str], cov: np.ndarray,
                      est: dict[str, float], se: dict[str, float], u_fit: np.ndarray, T: float,
                      o: FitOptions) -> bool:
    """The valve's estimates and their refusals: at the search's bound, an excitation that
    does not reach it, a lag and a delay not told apart, a sum not determined. Returns
    whether the lag and the delay are told apart (an excitation above the lag's corner)."""
    tau, dl = valve
    est['tau'], est['valve_delay'] = tau, dl
    i, j = names.index('tau'), names.index('valve_delay')
    se_sum = math.sqrt(max(cov[i, i] + cov[j, j] + 2.0 * cov[i, j], 0.0))
    se['tau+delay'] = se_sum
    if tau >= 0.99 * o.max_tau or dl >= 0.99 * o.max_valve_delay:
        raise IdentificationError(
            f'the valve comes out at the bound of the search (tau = {tau:.4g} s of at most '
            f'{o.max_tau:g}, delay = {dl:.4g} s of at most {o.max_valve_delay:g}): a valve '
            'this slow is beyond what the search covers, or something other than a lag '
            'dominates; raise the bounds only if the valve really is that slow')
    # the standard errors measure noise, not a model the data cannot tell apart. An
    # excitation below the band-pass leaves only noise and what the model lacks to fit: a
    # lag 2x off with a 4 % standard error (a multisine to 0.5 Hz, band-pass from 1 Hz)
    inside = _power_share_above(u_fit, T, o.highpass, 0.0, o.cutoff)
    if inside < o.min_power_in_band:
        raise IdentificationError(
            f'the excitation does not reach the valve: {100 * inside:.1f} % of its power '
            f'lies in the fitted band {o.highpass:g}-{o.cutoff:g} Hz (at least '
            f"{100 * o.min_power_in_band:.0f} %): raise the excitation's f_high well above "
            f'{o.highpass:g} Hz')
    # below the lag's corner tau and delta act alike: only their sum is seen (a valve of
    # 7.5 ms delay and no lag came out at 7.2 ms in all); the split is reported as such
    f_corner = 1.0 / (2.0 * math.pi * max(tau + dl, T))
    split = _power_share_above(u_fit, T, 0.5 * f_corner, 0.0, o.cutoff) \
        >= o.min_power_above_corner
    se_tau = math.sqrt(max(cov[i, i], 0.0))
    if split and se_tau > o.max_rel_se_tau * max(tau + dl, T):
        raise IdentificationError(
            f'the lag and the delay are not told apart: tau = {tau:.4g} +- {se_tau:.2g} s, '
            f'delay = {dl:.4g} s (a standard error of tau above '
            f'{100 * o.max_rel_se_tau:.0f} % of their sum); excite above the lag corner '
            f'{1.0 / (2 * math.pi * max(tau + dl, T)):.3g} Hz, or longer')
    if se_sum > o.max_rel_se_tau * max(tau + dl, T):
        raise IdentificationError(
            f'the valve is not determined: tau + delay = {tau + dl:.4g} +- {se_sum:.2g} s '
            f'(at most {100 * o.max_rel_se_tau:.0f} %); excite above the lag corner '
            f'(f_high of a few times 1 / (2 pi tau) = {1.0 / (2 * math.pi * max(tau, T)):.3g}'
            ' Hz)')
    return bool(split)


def _validate(p: Fit, t: np.ndarray, x1: np.ndarray, x2: np.ndarray, u: np.ndarray, T: float,
              n_fit: int, valve: tuple[float, float] | None, o: FitOptions) -> None:
    """The fit run on the held-out end of the record against what the joint did there
    (p.validation_fit, p.validation); refused below FitOptions.min_validation_fit."""
    n = len(t)
    # the input the joint saw: through the valve when it was fitted (over the whole record,
    # so the held-out part starts with the valve's state)
    u_joint = valve_input(u, T, *valve) if valve is not None else u
    if n - n_fit <= 10:
        return
    s0 = None
    if o.hysteresis:
        s0 = stop_operators(x1[:n_fit + 1], p.hysteresis_thresholds)[-1]
    sim = simulate_48(p, x1[n_fit], x2[n_fit], u_joint[n_fit:], T, s0)
    meas = x1[n_fit:]
    den = float(np.linalg.norm(meas - meas.mean()))
    ok = np.all(np.isfinite(sim))
    p.validation_fit = (100.0 * (1.0 - float(np.linalg.norm(meas - sim)) / den)
                        if ok and den > 0.0 else -math.inf)
    p.validation = {'t': t[n_fit:], 'x1': meas, 'x1_sim': sim, 'u': u[n_fit:]}
    if valve is not None:
        p.validation['w'] = u_joint[n_fit:]
    if not p.validation_fit >= o.min_validation_fit:
        raise IdentificationError(
            f'the fit predicts the held-out data poorly: {p.validation_fit:.1f} % (at least '
            f'{o.min_validation_fit:.0f} %; b0 = {p.b0:.4g}, R^2 {p.r2:.3f}): the joint is '
            'not (48) over this range, or the experiment changed part-way; excite longer '
            'or within a smaller range' + refusal_hint(o, p.structure))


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
    t, x1, x2, u, v, T, t_all = _experiment(t, x1, x2, u, v, o)
    sat_frac = _excited(t, x1, u, v, o)
    n = len(t)
    n_fit = int(round(n * (1.0 - o.holdout)))
    if n_fit < o.min_samples // 2:
        raise IdentificationError(f'only {n_fit} samples left for the fit after the holdout')
    reg = _Regression(x1, x2, u, T, n_fit, o)
    valve, (d, y, A, names, theta, res) = reg.best()
    cov, n_eff = _covariance(reg, valve, A, theta, res)
    if valve is not None:
        names = [*names, 'tau', 'valve_delay']
    se = {nm: float(math.sqrt(max(cov[i, i], 0.0))) for i, nm in enumerate(names)}
    est = dict(zip(names, (float(x) for x in theta)))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(res @ res) / ss_tot if ss_tot > 0.0 else 0.0
    _identifiable(est, se, o)
    valve_split = None if valve is None else \
        _valve_determined(valve, names, cov, est, se, u[:n_fit], T, o)
    structure = residual_structure(res, A[:, 0], A[:, 1], est['b0'] * float(np.std(u)))
    structure['friction_velocity'] = reg.fv
    if r2 < o.min_r2:
        raise IdentificationError(f'(48) explains only R^2 = {r2:.3f} of the acceleration (at '
                                  f'least {o.min_r2}): the joint is not linear over this '
                                  'range, or the data are not from one loop'
                                  + refusal_hint(o, structure))
    h_r = reg.h_r
    p = Fit(d1=est['d1'], d2=est['d2'], b0=est['b0'], c=est.get('c', 0.0), b2=est.get('b2'),
            delay=d,
            se=se, r2=r2, residual_std=float(np.std(res)), n_samples=n,
            n_effective=n_eff, period=T, duration=float(t[-1] - t[0]),
            u_range=(float(np.min(u)), float(np.max(u))), saturated_fraction=sat_frac,
            x1_rms=float(np.sqrt(np.mean(x1 ** 2))), x2_rms=float(np.sqrt(np.mean(x2 ** 2))),
            validation_fit=float('nan'), idle_trimmed=t_all - float(t[-1] - t[0]),
            tau=est.get('tau'), valve_delay=est.get('valve_delay'), fc=est.get('fc'),
            valve_split=valve_split,
            hysteresis_thresholds=h_r,
            hysteresis_weights=tuple(est[f'h{j + 1}'] for j in range(len(h_r))))
    p.structure = structure
    _validate(p, t, x1, x2, u, T, n_fit, valve, o)
    return p


@dataclass(frozen=True)
class GainRule:
    """The rule that picks the gains from a fit (docs/bringup.md)."""

    bandwidth_ratio: float = 1.2   # c = ratio * omega_n: error dynamics faster than the joint
    c_min: float = 5.0             # rad/s, for a joint with little stiffness
    rate_ratio: float = 25.0       # c <= control_rate / rate_ratio: 40 steps per 1/c at 1 kHz
    tau_adapt: float = 2.0         # s, time constant of d1_hat, d2_hat at the operating scale
    tau_leak: float = 30.0         # s, of the pull back to the leakage centres
    # a fitted valve bounds c by the phase it takes at omega = c: atan(c tau) + c delta <=
    # valve_phase, pi/4 (what a lag alone takes at c tau = 1). On rig_sin's valve alone (tau
    # 40 ms, delay 7.5 ms) the loop began to oscillate at 1.21 rad (c = 35); with every
    # effect on it cycled at 0.90 (delay doubled) and 0.95 (delay 30 ms), and held at 0.785
    # and 0.81. The bound c <= 1 / (tau + delta) it replaces gives a delay-dominated valve more
    # phase (docs/rig.md)
    valve_phase: float = math.pi / 4
    coulomb_velocity: float = 0.05  # rad/s, the friction compensation's width (core.control)
    # delta_c of (11) with a fitted valve: its psi_sgn term is nearly a relay, and a relay
    # behind a lag cycles. At 1.0 a step on the valve alone doubled (80 ms, 15 ms) held a
    # 4.5 Hz limit cycle of 2.2 mrad; at 0.1 none (0.5 mrad), rig_sin 0.0198 for 0.0190 rad
    delta_c_valve: float = 0.1
    # the valve lead (controller.compensation.valve_tau): the lag tau replaced by tau /
    # valve_lead, c <= lead_lag_ratio / (tau / valve_lead + delta). On rig_sin's valve alone
    # doubled (80 ms, 15 ms) a step drifted d2_hat into a limit cycle at c (tau/4 + delta) =
    # 0.73 and held at 0.49: 0.5 (docs/rig.md). 1 = never a lead, the bound above alone
    valve_lead: float = 4.0
    lead_lag_ratio: float = 0.5
    # the lead multiplies the command's noise by valve_lead (rig_sin with its delay doubled:
    # TV(u) 2897 -> 12025 V), so it is written only where the phase bound alone would cut c
    # below lead_below times the joint's rule, where tracking suffers (0.03 rad on rig_sin
    # with its lag doubled), and only where the lag the lead leaves still dominates the delay
    # (delta <= lead_max_delay_share tau / N): behind 30 ms of delay the lead cycled (2.4 mrad
    # at 6.1 Hz) where the phase bound alone did not
    lead_below: float = 0.75
    lead_max_delay_share: float = 1.0


def phase_bound(tau: float, delay: float, phase: float) -> float:
    """The largest c at which a first-order lag ``tau`` and a delay ``delay`` take at most
    ``phase`` [rad] at omega = c: the root of atan(c tau) + c delay = phase, which grows with
    c (bisection); inf when neither term is there."""
    if not phase > 0.0:
        raise ValueError(f'phase must be > 0, got {phase!r}')
    if delay <= 0.0 and (tau <= 0.0 or phase >= math.pi / 2):
        return math.tan(phase) / tau if tau > 0.0 and phase < math.pi / 2 else math.inf
    lo, hi = 0.0, 1.0
    while math.atan(hi * tau) + hi * delay < phase:
        hi *= 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if math.atan(mid * tau) + mid * delay > phase:
            hi = mid
        else:
            lo = mid
    return lo


def controller_parameters(p: Fit, control_rate: float, rule: GainRule = GainRule()
                          ) -> dict[str, Any]:
    """adaptive_controller parameters (dotted names) from a fit, by ``rule``.

    The stabilising gains: with exact cancellation the error dynamics of (15) are
    z1' = -c1 z1 + z2, z2' = -z1 - c2 z2, poles -c +- j for c1 = c2 = c. The rule sets c a
    margin above the joint's natural frequency, so the loop is faster than the joint, and well
    below the control rate. A fitted valve bounds c further: the loop must stay slower than
    the valve's lag and delay, or it oscillates. When the fit resolved the lag from the delay
    (``valve_split``) and ``rule.valve_lead`` > 1, the controller's lead cancels the lag
    down to tau / valve_lead, and c <= lead_lag_ratio / (tau / valve_lead + delta);
    otherwise c is bounded by the valve's phase at omega = c (:func:`phase_bound`). The lead
    is written only where it is needed and helps: where the phase bound would cut c below
    ``rule.lead_below`` times the joint's rule, the delay is at most
    ``rule.lead_max_delay_share`` times tau / valve_lead, and the lead's bound is higher.
    """
    c = min(max(rule.bandwidth_ratio * p.omega_n, rule.c_min), control_rate / rule.rate_ratio)
    extra: dict[str, Any] = {}
    if p.tau is not None:
        delay = p.valve_delay or 0.0
        c_bound = phase_bound(p.tau, delay, rule.valve_phase)
        c_lead = (rule.lead_lag_ratio / max(p.tau / rule.valve_lead + delay, 1e-9)
                  if p.valve_split and rule.valve_lead > 1.0 and p.tau > 0.0
                  and delay <= rule.lead_max_delay_share * p.tau / rule.valve_lead else 0.0)
        if c_bound < rule.lead_below * c and c_lead > c_bound:
            c = min(c, c_lead)
            extra['controller.compensation.valve_tau'] = float(round(p.tau, 6))
            extra['controller.compensation.valve_lead'] = rule.valve_lead
        else:
            c = min(c, c_bound)
        extra['controller.robust.delta_c'] = rule.delta_c_valve
    c = float(round(c, 3))
    if p.fc is not None and p.fc > 0.0:
        # the identified dry friction, cancelled from the velocity (15) asks for, with the
        # compensation's own width (wider than the fit's smoothing: core.control.controller)
        extra['controller.compensation.coulomb'] = float(p.fc)
        extra['controller.compensation.coulomb_velocity'] = rule.coulomb_velocity
    if p.hysteresis_weights:
        # the fitted Prandtl-Ishlinskii hysteresis, cancelled in (26) like d1 x1
        extra['controller.compensation.hysteresis_thresholds'] = [
            float(round(r, 6)) for r in p.hysteresis_thresholds]
        extra['controller.compensation.hysteresis_weights'] = [
            float(h) for h in p.hysteresis_weights]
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
        **extra,
    }
    if p.saturated_fraction > 0.0:
        # the valve was seen to clip: its bound is the largest |u| it applied. Unsaturated
        # data show only a lower bound, and a bound the data did not show is not written
        params['controller.saturation.u_M'] = float(max(abs(p.u_range[0]), abs(p.u_range[1])))
    return params
