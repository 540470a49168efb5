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
        (sum |u[k+1] - u[k]|, a measure of chattering), ``bounded``, ``t_unbounded``,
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
    out['bounded'] = bool(bounded)
    known = t_unbounded is not None and not math.isnan(t_unbounded)
    out['t_unbounded'] = float(t_unbounded) if known else None
    out['reason'] = reason
    return out
