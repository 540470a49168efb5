"""Fixed-step Runge-Kutta 4 for the plant (2 states, plain floats) and for tuples of any length."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pam_control.core.kernel import bind

Deriv2 = Callable[[float, float, float, float], tuple[float, float]]
DerivN = Callable[[float, tuple[float, ...]], tuple[float, ...]]


def rk4_plant(f: Callable[..., tuple[float, float]], p: tuple[float, ...], w: Any, t: float,
              x1: float, x2: float, u: float, h: float) -> tuple[float, float]:
    """One classical RK4 step of (x1, x2)' = f(p, w, t, x1, x2, u) with u held constant (ZOH),
    in kernel form (:mod:`pam_control.core.kernel`): a kernel plant's derivative with its
    parameters p and its disturbance's table w. :func:`rk4_step2` is its pure-path copy.

    Args:
        f: derivative function.
        p, w: its parameters and its disturbance's table (passed on to f).
        t: time at the start of the step.
        x1, x2: state at t.
        u: input, constant over the step.
        h: step size.

    Returns:
        The state at t + h.
    """
    h2 = 0.5 * h
    th = t + h2
    a1, b1 = f(p, w, t, x1, x2, u)
    a2, b2 = f(p, w, th, x1 + h2 * a1, x2 + h2 * b1, u)
    a3, b3 = f(p, w, th, x1 + h2 * a2, x2 + h2 * b2, u)
    a4, b4 = f(p, w, t + h, x1 + h * a3, x2 + h * b3, u)
    h6 = h / 6.0
    return (x1 + h6 * (a1 + 2.0 * (a2 + a3) + a4),
            x2 + h6 * (b1 + 2.0 * (b2 + b3) + b4))


#: one RK4 step of (x1, x2)' = f(t, x1, x2, u), u held: :func:`rk4_plant` for a pure-path
#: derivative (its parameters bound), ``rk4_step2(f, t, x1, x2, u, h)``
rk4_step2: Callable[[Deriv2, float, float, float, float, float], tuple[float, float]] = bind(
    rk4_plant, None, drop=('p', 'w'), name='rk4_step2')


def rk4_step(f: DerivN, t: float, y: tuple[float, ...], h: float) -> tuple[float, ...]:
    """One classical RK4 step of y' = f(t, y) for a tuple state."""
    h2 = 0.5 * h
    k1 = f(t, y)
    k2 = f(t + h2, tuple(a + h2 * b for a, b in zip(y, k1)))
    k3 = f(t + h2, tuple(a + h2 * b for a, b in zip(y, k2)))
    k4 = f(t + h, tuple(a + h * b for a, b in zip(y, k3)))
    h6 = h / 6.0
    return tuple(a + h6 * (p + 2.0 * (q + r) + s) for a, p, q, r, s in zip(y, k1, k2, k3, k4))
