"""Reference signals y_r with analytic first and second derivatives (Assumption 1).

Each kind is a frozen record; :func:`make_reference` turns it into ``t -> (y_r, y_r_dot,
y_r_ddot)``. All are bounded with bounded, continuous first derivatives, as Assumption 1 requires;
the second derivative is continuous too except for the chirp, whose y_r_ddot jumps by at most
2 pi A |f1 - f0| / T at the end of the sweep, t = T.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from math import cos, exp, sin
from typing import Any, Union

from pam_control.core.errors import ConfigError
from pam_control.core.kernel import bind
from pam_control.core.params import param

Triple = tuple[float, float, float]
ReferenceFn = Callable[[float], Triple]


@dataclass(frozen=True)
class SinReference:
    """y_r = offset + A sin(omega t + phase); the paper's y_r = sin t."""

    KIND = 'sin'
    amplitude: float = param(1.0, description='amplitude A', unit='rad')
    omega: float = param(1.0, description='angular frequency', unit='rad/s', low=0.0)
    phase: float = param(0.0, description='phase', unit='rad')
    offset: float = param(0.0, description='offset', unit='rad')


@dataclass(frozen=True)
class ExpReference:
    """y_r = offset + A exp(-rate t); the paper's y_r = 0.5 e^(-t)."""

    KIND = 'exp'
    amplitude: float = param(0.5, description='amplitude A', unit='rad')
    rate: float = param(1.0, description='decay rate', unit='1/s', low=0.0)
    offset: float = param(0.0, description='offset', unit='rad')


@dataclass(frozen=True)
class StepReference:
    """A step from ``initial`` to ``final`` smoothed by a quintic over ``rise_time`` (C2)."""

    KIND = 'step'
    initial: float = param(0.0, description='value before the step', unit='rad')
    final: float = param(0.5, description='value after the step', unit='rad')
    t0: float = param(1.0, description='start of the transition', unit='s', low=0.0)
    rise_time: float = param(0.5, description='duration of the quintic transition', unit='s',
                             low=0.0, low_open=True)


@dataclass(frozen=True)
class ChirpReference:
    """Linear chirp A sin(2 pi (f0 t + (f1 - f0) t^2 / (2 T))) + offset, frequency held at f1
    after T (phase kept continuous)."""

    KIND = 'chirp'
    amplitude: float = param(0.5, description='amplitude', unit='rad')
    f0: float = param(0.05, description='start frequency', unit='Hz', low=0.0)
    f1: float = param(1.0, description='end frequency', unit='Hz', low=0.0)
    sweep_time: float = param(20.0, description='duration T of the sweep', unit='s', low=0.0,
                              low_open=True)
    offset: float = param(0.0, description='offset', unit='rad')


@dataclass(frozen=True)
class SumOfSinesReference:
    """y_r = offset + sum_i A_i sin(omega_i t + phase_i)."""

    KIND = 'sum_of_sines'
    amplitudes: tuple[float, ...] = param((0.5, 0.2), description='amplitudes A_i', unit='rad')
    omegas: tuple[float, ...] = param((1.0, 3.0), description='angular frequencies',
                                      unit='rad/s', low=0.0)
    phases: tuple[float, ...] = param((0.0, 0.0), description='phases', unit='rad')
    offset: float = param(0.0, description='offset', unit='rad')

    def validate(self, path: str) -> None:
        """The three lists must have one entry per component."""
        if not len(self.amplitudes) == len(self.omegas) == len(self.phases):
            raise ConfigError(path, 'amplitudes, omegas and phases must have the same length')
        if not self.amplitudes:
            raise ConfigError(f'{path}.amplitudes', 'needs at least one component')


@dataclass(frozen=True)
class ConstantReference:
    """y_r = value (regulation)."""

    KIND = 'constant'
    value: float = param(0.0, description='set point', unit='rad')


ReferenceConfig = Union[SinReference, ExpReference, StepReference, ChirpReference,
                        SumOfSinesReference, ConstantReference]


# Each kind's y_r, y_r_dot, y_r_ddot at t, in kernel form (:mod:`pam_control.core.kernel`): q the
# kind's constants, padded to _Q (:func:`reference_params`); the pure path binds them
# (:func:`make_reference`), the compiled path calls :func:`reference_at`.
def ref_sin(q: tuple[float, ...], t: float) -> Triple:
    A, w, ph, c, _, _, _, _ = q
    s, co = sin(w * t + ph), cos(w * t + ph)
    return c + A * s, A * w * co, -A * w * w * s


def ref_exp(q: tuple[float, ...], t: float) -> Triple:
    A, lam, c, _, _, _, _, _ = q
    e = A * exp(-lam * t)
    return c + e, -lam * e, lam * lam * e


def ref_step(q: tuple[float, ...], t: float) -> Triple:
    y0, h, t0, T, _, _, _, _ = q
    if t <= t0:
        return y0, 0.0, 0.0
    if t >= t0 + T:
        return y0 + h, 0.0, 0.0
    s = (t - t0) / T    # quintic 10s^3 - 15s^4 + 6s^5: C2 at both ends
    return (y0 + h * s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s),
            h * 30.0 * s * s * (1.0 - s) ** 2 / T,
            h * 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / (T * T))


def ref_chirp(q: tuple[float, ...], t: float) -> Triple:
    A, f0, f1, Tc, c, k, two_pi, phase_T = q
    if t < Tc:
        ph, w, wd = two_pi * (f0 * t + 0.5 * k * t * t), two_pi * (f0 + k * t), two_pi * k
    else:
        ph, w, wd = phase_T + two_pi * f1 * (t - Tc), two_pi * f1, 0.0
    s, co = sin(ph), cos(ph)
    return c + A * s, A * w * co, A * (wd * co - w * w * s)


def ref_sum(q: tuple[float, ...], comps: Any, t: float) -> Triple:
    c, _, _, _, _, _, _, _ = q
    y, yd, ydd = c, 0.0, 0.0
    for i in range(len(comps)):             # (A, omega, phase) each
        A, w, ph = comps[i][0], comps[i][1], comps[i][2]
        s, co = sin(w * t + ph), cos(w * t + ph)
        y += A * s
        yd += A * w * co
        ydd -= A * w * w * s
    return y, yd, ydd


def ref_constant(q: tuple[float, ...], t: float) -> Triple:
    value, _, _, _, _, _, _, _ = q
    return value, 0.0, 0.0


def reference_at(kind: int, q: tuple[float, ...], comps: Any, t: float) -> Triple:
    """The reference of kind ``kind`` (its index in :data:`REFERENCES`) at t, in kernel form."""
    if kind == 0:
        return ref_sin(q, t)
    if kind == 1:
        return ref_exp(q, t)
    if kind == 2:
        return ref_step(q, t)
    if kind == 3:
        return ref_chirp(q, t)
    if kind == 4:
        return ref_sum(q, comps, t)
    return ref_constant(q, t)


_Q = 8


def _constants(cfg: ReferenceConfig) -> tuple[float, ...]:
    if isinstance(cfg, SinReference):
        return cfg.amplitude, cfg.omega, cfg.phase, cfg.offset
    if isinstance(cfg, ExpReference):
        return cfg.amplitude, cfg.rate, cfg.offset
    if isinstance(cfg, StepReference):
        return cfg.initial, cfg.final - cfg.initial, cfg.t0, cfg.rise_time
    if isinstance(cfg, ChirpReference):
        k = (cfg.f1 - cfg.f0) / cfg.sweep_time
        two_pi = 2.0 * math.pi
        T = cfg.sweep_time
        return (cfg.amplitude, cfg.f0, cfg.f1, T, cfg.offset, k, two_pi,
                two_pi * (cfg.f0 * T + 0.5 * k * T * T))
    if isinstance(cfg, SumOfSinesReference):
        return (cfg.offset,)
    return (cfg.value,)


#: the kinds, in :func:`reference_at`'s order
REFERENCES: tuple[type, ...] = (SinReference, ExpReference, StepReference, ChirpReference,
                                SumOfSinesReference, ConstantReference)
_KERNEL = dict(zip(REFERENCES, (ref_sin, ref_exp, ref_step, ref_chirp, ref_sum, ref_constant)))


def reference_params(cfg: ReferenceConfig) -> tuple[int, tuple[float, ...],
                                                     tuple[tuple[float, float, float], ...]]:
    """(kind, q, components) of :func:`reference_at` for ``cfg``."""
    q = tuple(float(v) for v in _constants(cfg))
    comps = (tuple(zip(cfg.amplitudes, cfg.omegas, cfg.phases))
             if isinstance(cfg, SumOfSinesReference) else ())
    return REFERENCES.index(type(cfg)), q + (0.0,) * (_Q - len(q)), comps


def make_reference(cfg: ReferenceConfig) -> ReferenceFn:
    """Return t -> (y_r, y_r_dot, y_r_ddot) for the configured reference (its kernel, bound)."""
    kind, q, comps = reference_params(cfg)
    fn = _KERNEL[REFERENCES[kind]]
    if comps:
        return bind(fn, q, drop=('comps',), namespace={'comps': comps})
    return bind(fn, q)
