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
        self.reset()

    def reset(self) -> None:
        """Integrator to 0, no previous sample."""
        self.integral = 0.0
        self._prev: tuple[float, float] | None = None    # e, v of the last step

    def step(self, x1: float, x2: float, y_r: float, y_r_dot: float, y_r_ddot: float,
             u: float | None, dt: float) -> Signals:
        """One control period (see AdaptiveBacksteppingController.step)."""
        s = x1 + x2 + y_r + y_r_dot + y_r_ddot
        if s - s != 0.0:
            raise NumericalError(f'non-finite input: x1={x1}, x2={x2}, y_r={y_r}')
        c = self.cfg
        e = y_r - x1
        delta_u = 0.0
        u_used = 0.0 if u is None else u
        if self._prev is not None:
            if not dt > 0.0:
                raise ValueError(f'dt must be > 0, got {dt!r}')
            pe, pv = self._prev
            u_used = pv if u is None else u
            delta_u = u_used - pv
            if c.anti_windup == 'back_calculation':
                # I is in units of e s; the correction (u - v) / T_t enters through 1 / ki
                corr = self.k_aw * delta_u / c.ki if c.ki > 0.0 else 0.0
                self.integral += dt * (pe + corr)
            elif c.anti_windup == 'conditional':
                saturated = abs(delta_u) > 1e-12 * max(1.0, abs(pv))
                if not (saturated and pe * pv > 0.0):
                    self.integral += dt * pe
            else:
                self.integral += dt * pe
        e_dot = y_r_dot - x2
        v = c.kp * e + c.ki * self.integral + c.kd * e_dot + c.kff * y_r_ddot
        v_cmd = limit(v, c.v_limit)
        if v - v != 0.0:
            raise NumericalError(f'PID output overflowed: v={v}, integral={self.integral}')
        self._prev = (e, v)
        return Signals(v, v_cmd, v, u_used, delta_u, -e, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                       0.0, x1 - y_r, 0.0)
