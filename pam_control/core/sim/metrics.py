"""Metrics of one closed-loop run. The offline simulator and the bag report use this one function,
so the keys and their meaning are the same for both."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike


def compute_metrics(t: ArrayLike, e: ArrayLike, u: ArrayLike, v: ArrayLike, *,
                    t_start: float, settle_band: float, bounded: bool = True,
                    t_unbounded: float | None = None,
                    reason: str | None = None) -> dict[str, Any]:
    """Tracking and actuation metrics.

    Args:
        t: sample times [s].
        e: tracking error y - y_r [rad].
        u: input actually applied by the valve [V].
        v: command sent to the valve [V].
        t_start: the error metrics use t >= t_start (after the transient).
        settle_band: |e| band of the settling time [rad].
        bounded: False if the run left its bounds.
        t_unbounded: when it did.
        reason: why, in words.

    Returns:
        ``rms_error`` and ``max_abs_error`` over t >= t_start (None if the run ended before),
        ``settling_time`` (the last entry into |e| <= settle_band; None if |e| ends outside it),
        ``saturation_fraction`` (share of samples with u != v), ``total_variation_u``
        (sum |u[k+1] - u[k]|, a measure of chattering), the keys of :func:`oscillation`
        (``limit_cycle`` and its figures), ``bounded``, ``t_unbounded``,
        ``reason``, ``samples`` and ``t_end``.
    """
    t_a = np.asarray(t, dtype=float)
    e_a, u_a, v_a = (np.asarray(a, dtype=float) for a in (e, u, v))
    tail = t_a >= t_start
    out: dict[str, Any] = {'samples': int(t_a.size),
                           't_end': float(t_a[-1]) if t_a.size else None}
    if tail.any():
        et = e_a[tail]
        out['rms_error'] = float(np.sqrt(np.mean(et * et)))
        out['max_abs_error'] = float(np.max(np.abs(et)))
    else:
        out['rms_error'] = out['max_abs_error'] = None
    outside = np.flatnonzero(np.abs(e_a) > settle_band)
    if t_a.size == 0 or (outside.size and outside[-1] == t_a.size - 1):
        out['settling_time'] = None
    else:
        out['settling_time'] = float(t_a[outside[-1] + 1]) if outside.size else float(t_a[0])
    tol = 1e-9 * np.maximum(1.0, np.abs(v_a))
    out['saturation_fraction'] = float(np.mean(np.abs(u_a - v_a) > tol)) if u_a.size else 0.0
    out['total_variation_u'] = float(np.sum(np.abs(np.diff(u_a)))) if u_a.size > 1 else 0.0
    out.update(oscillation(t_a, e_a, t_start))
    out['bounded'] = bool(bounded)
    known = t_unbounded is not None and not math.isnan(t_unbounded)
    out['t_unbounded'] = float(t_unbounded) if known else None
    out['reason'] = reason
    return out


#: a limit cycle: the error's part above OSC_F_MIN has at least OSC_RMS of RMS and at least
#: OSC_CONCENTRATION of its power in one peak (within 10 % of its frequency)
# 2 Hz: at 1 Hz the 7th harmonic (1.11 Hz) of rig_sin's 0.16 Hz reference, the error that
# hysteresis and friction leave, read as a limit cycle of 2.2 mrad once the loop tracked to
# 4 mrad; the loops' own oscillations lie at 3-9 Hz (docs/rig.md)
OSC_F_MIN = 2.0            # Hz
OSC_RMS = 2e-3             # rad
OSC_CONCENTRATION = 0.8


def oscillation(t: np.ndarray, e: np.ndarray, t_start: float) -> dict[str, Any]:
    """Whether the error oscillates on its own, over t >= t_start.

    A limit cycle is an oscillation the loop makes, not one the reference asks for: the
    error's content above OSC_F_MIN (above the references of the shipped scenarios, 0.16 Hz
    sines and steps, and the harmonics of them that a hysteresis leaves in the error, and
    below the loop's own oscillations, 3-9 Hz on the rig) with an RMS of
    at least OSC_RMS, most of it (OSC_CONCENTRATION) in one spectral peak. Broadband chatter
    (an encoder's counts) and the remaining tracking error are not one; a loop past its lag
    bound is (docs/rig.md: 19 mrad at 7.1 Hz, 100 % in the peak, where the stable loop had
    0.5 mrad).

    Returns:
        ``oscillation_rms`` [rad], ``oscillation_hz`` (the peak), ``oscillation_concentration``
        (its share of the power above OSC_F_MIN) and ``limit_cycle``; None values when fewer
        than 64 samples lie after t_start.
    """
    keep = t >= t_start
    tt, ee = t[keep], e[keep]
    none = {'oscillation_rms': None, 'oscillation_hz': None, 'oscillation_concentration': None,
            'limit_cycle': None}
    if tt.size < 64 or not np.all(np.isfinite(ee)):
        return none
    T = float(np.median(np.diff(tt)))
    if not T > 0.0:
        return none
    x = ee - float(np.mean(ee))
    f = np.fft.rfftfreq(x.size, T)
    hi = f >= OSC_F_MIN
    if not hi.any():
        return none
    E = np.fft.rfft(x)
    E[~hi] = 0.0
    rms = float(np.sqrt(np.mean(np.fft.irfft(E, x.size) ** 2)))
    P = np.abs(np.fft.rfft(x * np.hanning(x.size))) ** 2
    P[~hi] = 0.0
    total = float(P.sum())
    k = int(np.argmax(P))
    band = np.abs(f - f[k]) <= max(0.1 * f[k], 2.0 * (f[1] - f[0]))
    conc = float(P[band].sum() / total) if total > 0.0 else 0.0
    return {'oscillation_rms': rms, 'oscillation_hz': float(f[k]),
            'oscillation_concentration': conc,
            'limit_cycle': bool(rms >= OSC_RMS and conc >= OSC_CONCENTRATION)}
