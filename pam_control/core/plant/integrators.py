"""Fixed-step Runge-Kutta 4 for the plant (2 states, plain floats) and for tuples of any length."""

from __future__ import annotations

from collections.abc import Callable

Deriv2 = Callable[[float, float, float, float], tuple[float, float]]
DerivN = Callable[[float, tuple[float, ...]], tuple[float, ...]]


def rk4_step2(f: Deriv2, t: float, x1: float, x2: float, u: float,
              h: float) -> tuple[float, float]:
    """One classical RK4 step of (x1, x2)' = f(t, x1, x2, u) with u held constant (ZOH).

    Args:
        f: derivative function.
        t: time at the start of the step.
        x1, x2: state at t.
        u: input, constant over the step.
        h: step size.

    Returns:
        The state at t + h.
    """
    h2 = 0.5 * h
    th = t + h2
    a1, b1 = f(t, x1, x2, u)
    a2, b2 = f(th, x1 + h2 * a1, x2 + h2 * b1, u)
    a3, b3 = f(th, x1 + h2 * a2, x2 + h2 * b2, u)
    a4, b4 = f(t + h, x1 + h * a3, x2 + h * b3, u)
    h6 = h / 6.0
    return (x1 + h6 * (a1 + 2.0 * (a2 + a3) + a4),
            x2 + h6 * (b1 + 2.0 * (b2 + b3) + b4))


def rk4_step(f: DerivN, t: float, y: tuple[float, ...], h: float) -> tuple[float, ...]:
    """One classical RK4 step of y' = f(t, y) for a tuple state."""
    h2 = 0.5 * h
    k1 = f(t, y)
    k2 = f(t + h2, tuple(a + h2 * b for a, b in zip(y, k1)))
    k3 = f(t + h2, tuple(a + h2 * b for a, b in zip(y, k2)))
    k4 = f(t + h, tuple(a + h * b for a, b in zip(y, k3)))
    h6 = h / 6.0
    return tuple(a + h6 * (p + 2.0 * (q + r) + s) for a, p, q, r, s in zip(y, k1, k2, k3, k4))
