"""Baseline controllers to compare the paper's against, on the same plant and saturation.

:class:`PIDController` is a PID on the tracking error with anti-windup, in the two forms
control_toolbox offers:

- ``back_calculation`` (default): the integrator is driven back by (u - v) / T_t, where u is the
  input the valve was measured to apply (the same measurement the paper's controller uses for
  delta_u), so it stops winding up as soon as the valve saturates. T_t defaults to
  sqrt(T_i T_d) (Astrom and Hagglund), or T_i when there is no derivative action.
- ``conditional``: the integrator is frozen while the valve is saturated (u != v) and the error
  would drive v further into saturation.
- ``none``: a plain PID, to show what anti-windup does.

    e = y_r - x1,  e_dot = y_r_dot - x2 (measured velocity: no differentiated noise)
    v = kp e + ki I + kd e_dot + kff y_r_ddot

It has the paper controller's ``step`` signature and returns the same
:class:`~pam_control.core.control.controller.Signals`, so the simulator, the metrics and the
plots serve both: v, v_cmd, u, delta_u and e are its own; alpha_bar holds the PID sum before the
limit, z1 = x1 - y_r, and the signals it has no counterpart of (z2, r1, r2, alpha1, alpha1_dot, the
three estimates and the margin) are 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pam_control.core.control.controller import Signals, limit
from pam_control.core.errors import NumericalError
from pam_control.core.params import param

_INF = math.inf


@dataclass(frozen=True)
class PIDConfig:
    """PID gains and anti-windup."""

    kp: float = param(10.0, description='proportional gain', unit='V/rad', low=0.0)
    ki: float = param(0.0, description='integral gain', unit='V/(rad s)', low=0.0)
    kd: float = param(0.0, description='derivative gain (on the measured velocity)',
                      unit='V s/rad', low=0.0)
    kff: float = param(0.0, description='feed-forward of y_r_ddot (0 = pure PID)',
                       unit='V s^2/rad', low=0.0)
    anti_windup: str = param('back_calculation', description='back_calculation, conditional '
                                                             'or none',
                             choices=('back_calculation', 'conditional', 'none'))
    tracking_time: float = param(0.0, description='back-calculation T_t; 0 = sqrt(T_i T_d), '
                                                  'or T_i without derivative action',
                                 unit='s', low=0.0)
    v_limit: float = param(_INF, description='hardware bound on |v|; inf = off', unit='V',
                           low=0.0, low_open=True, allow_inf=True)


#: the anti-windup forms as :func:`pid_step` numbers them
ANTI_WINDUP = ('none', 'back_calculation', 'conditional')
#: what :func:`pid_step` returns as its code
PID_OK, PID_INPUT_NON_FINITE, PID_OVERFLOW = 0, 1, 2


def pid_step(pc: tuple[float, ...], st: Any, x1: float, x2: float, y_r: float,
             y_r_dot: float, y_r_ddot: float, u: float, dt: float, first: bool
             ) -> tuple[int, float, float, float, float]:
    """One control period of the PID, in kernel form (pc = (kp, ki, kd, kff, the
    :data:`ANTI_WINDUP` form's index, 1 / T_t, v_limit); st = [I, e and v of the last step]).
    ``u``: the input applied over the last period (ignored on the ``first`` step).

    Returns:
        (code, v, v_cmd, u used, delta_u): :data:`PID_OK`, or why the step failed (a
        non-finite input; v overflowed, with I updated).
    """
    kp, ki, kd, kff, aw, k_aw, v_limit = pc
    s = x1 + x2 + y_r + y_r_dot + y_r_ddot
    if s - s != 0.0:
        return PID_INPUT_NON_FINITE, 0.0, 0.0, 0.0, 0.0
    e = y_r - x1
    delta_u = 0.0
    u_used = u
    if not first:
        pe = st[1]
        pv = st[2]
        delta_u = u_used - pv
        if aw == 1.0:
            # I is in units of e s; the correction (u - v) / T_t enters through 1 / ki
            corr = k_aw * delta_u / ki if ki > 0.0 else 0.0
            st[0] += dt * (pe + corr)
        elif aw == 2.0:
            saturated = abs(delta_u) > 1e-12 * max(1.0, abs(pv))
            if not (saturated and pe * pv > 0.0):
                st[0] += dt * pe
        else:
            st[0] += dt * pe
    e_dot = y_r_dot - x2
    v = kp * e + ki * st[0] + kd * e_dot + kff * y_r_ddot
    v_cmd = limit(v, v_limit)
    if v - v != 0.0:
        return PID_OVERFLOW, v, v_cmd, u_used, delta_u
    st[1] = e
    st[2] = v
    return PID_OK, v, v_cmd, u_used, delta_u


class PIDController:
    """Discrete PID with anti-windup; same interface as the adaptive controller.

    Args:
        cfg: gains and anti-windup form.
    """

    def __init__(self, cfg: PIDConfig) -> None:
        self.cfg = cfg
        tt = cfg.tracking_time
        if tt == 0.0 and cfg.ki > 0.0 and cfg.kp > 0.0:
            ti = cfg.kp / cfg.ki
            tt = math.sqrt(ti * cfg.kd / cfg.kp) if cfg.kd > 0.0 else ti
        self.k_aw = 1.0 / tt if tt > 0.0 else 0.0      # back-calculation gain 1 / T_t
        self._pc = self.params
        self.reset()

    def reset(self) -> None:
        """Integrator to 0, no previous sample."""
        self._st = [0.0, 0.0, 0.0]          # pid_step's: I, e and v of the last step
        self._first = True

    @property
    def at_rest(self) -> bool:
        """Whether it has not stepped since its reset."""
        return self._first and self._st == [0.0, 0.0, 0.0]

    @property
    def integral(self) -> float:
        """The integrator I [rad s]."""
        return self._st[0]

    @property
    def params(self) -> tuple[float, ...]:
        """:func:`pid_step`'s pc."""
        c = self.cfg
        return (c.kp, c.ki, c.kd, c.kff, float(ANTI_WINDUP.index(c.anti_windup)), self.k_aw,
                c.v_limit)

    def step(self, x1: float, x2: float, y_r: float, y_r_dot: float, y_r_ddot: float,
             u: float | None, dt: float) -> Signals:
        """One control period (see AdaptiveBacksteppingController.step; :func:`pid_step`)."""
        st = self._st
        first = self._first
        if not first and not dt > 0.0:
            raise ValueError(f'dt must be > 0, got {dt!r}')
        code, v, v_cmd, u_used, delta_u = pid_step(
            self._pc, st, x1, x2, y_r, y_r_dot, y_r_ddot,
            (0.0 if first else st[2]) if u is None else u, dt, first)
        if code == PID_INPUT_NON_FINITE:
            raise NumericalError(f'non-finite input: x1={x1}, x2={x2}, y_r={y_r}')
        if code == PID_OVERFLOW:
            raise NumericalError(f'PID output overflowed: v={v}, integral={st[0]}')
        self._first = False
        e = y_r - x1
        return Signals(v, v_cmd, v, u_used, delta_u, -e, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                       0.0, x1 - y_r, 0.0)
