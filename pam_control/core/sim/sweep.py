"""The sweeps' loop: :func:`~pam_control.core.sim.simulator.simulate`'s sampled mode as one kernel
function (:mod:`pam_control.core.kernel`), which numba compiles as it is
(:mod:`pam_control.core.sim.compiled`).

Offline there are no messages, stale stamps or gaps, so the loop is leaner than
``ControllerLoop.step_sample``; everything it computes comes from the kernel functions the full
simulator runs too: the law (:func:`~pam_control.core.control.controller.law_evaluate`, the
rates, :func:`~pam_control.core.control.controller.box`), the region and margin, the valve's
saturation, the plant's derivative and RK4, the end stops, and the rig's effects
(:mod:`pam_control.core.plant.rig`: the valve line's deadband, delay and lag, dry friction, the
muscles' hysteresis, the encoder). What it leaves out falls back to the full simulator
(:func:`unsupported` says why): a noise disturbance, the remedy, an observed u_M, an
observer at another period, u from the command, a change of model or of the rig, a controller
object. test_sweep.py shows it equal to the full simulator, to the bit, on
every shipped scenario and on each rig effect.

:func:`run`'s arguments (numba compiles plain values, tuples and arrays, so they are flat):
``f``, ``g``, ``p``, ``w``: the plant's kernel derivative, its hysteresis factors' setter
(:func:`~pam_control.core.plant.model.physical_factors`), its parameters and its
disturbance's table; ``m_stop``: its end stops (inf: none); ``u_M``: the valve's bound
(12); the same with 2 from sample ``k_change`` on (-1: never). ``kind``, ``q``,
``comps``: the reference (:func:`~pam_control.core.plant.reference.reference_params`),
``limits`` the joint's (lower, upper, velocity) the controller gets it within; ``noise``: the
measurement's standard normals a sample (n1, n2 their scales; empty: none), ``delay``
samples of measurement delay. ``k``: the law's gains (StepGains); the region's ``s`` with
a known u_M (``guarded``); the initial estimates, the projection's bound; the state and
signal bounds. The rig (:mod:`pam_control.core.plant.rig`): ``rig`` (2: after the
change) whether the valve line runs, its parameters ``rp`` and state ``vs``, the
hysteresis's ``hp`` (h = 0: none) and elements ``z``, the encoder's ``ep`` (q = 0: none)
and state ``es``; ``meas``: the measurements, a row a sample (the delay reads them). The
controller's compensation (Compensation): the valve lead's ``ld`` (N = 1: off) within
``v_limit``, the hysteresis's stop operators' thresholds ``hr`` and weights ``hh``. With
``pid`` the PID baseline runs instead of the law (:func:`~pam_control.core.control.
baselines.pid_step`'s ``pc``). With ``observing``, the observer
(:func:`~pam_control.core.control.observer.observe`: ``op``, its state ``xs`` and ring
``ub``) gives the controller its x2 from the second sample on, as ControllerLoop's does.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from pam_control.core.control.baselines import PID_INPUT_NON_FINITE, PID_OK, pid_step
from pam_control.core.control.controller import (box, law_derivatives, law_evaluate,
                                                 lead_inverse, lead_output, region_of,
                                                 stop_operators)
from pam_control.core.control.limits import clamp
from pam_control.core.control.observer import OP_SIZE, STATE_SIZE, observe
from pam_control.core.plant.reference import reference_at
from pam_control.core.plant.integrators import rk4_plant
from pam_control.core.plant.model import (end_stops, hysteresis_update, linear_deriv,
                                          linear_factors, physical_deriv, physical_factors, sat)
from pam_control.core.plant.rig import (encoder_count, encoder_reading, valve_command,
                                        valve_integrate)

_INF = math.inf

#: what :func:`run` returns as its code (RING_FULL: the valve's ring was sized too small, a bug)
OK, CONTROLLER_NON_FINITE, LEFT_BOUNDS, PLANT_NON_FINITE, RING_FULL = 0, 1, 2, 3, 4
#: ... and the PID's: a non-finite input, v overflowed
PID_INPUT, PID_OVERFLOWED = 5, 6


def run(f: Any, g: Any, p: tuple[float, ...], w: np.ndarray, m_stop: float, u_M: float,
        p2: tuple[float, ...], w2: np.ndarray, m_stop2: float, u_M2: float, k_change: int,
        x10: float, x20: float, n: int, Tc: float, substeps: int, h: float,
        kind: int, q: tuple[float, ...], comps: np.ndarray,
        limits: tuple[float, float, float], noise: np.ndarray, n1: float, n2: float,
        delay: int, k: Any, guarded: bool, s: tuple[bool, float, float, bool, float],
        b0: float, u_M_known: float, d1_0: float, d2_0: float, D_0: float, pbound: float,
        B: float, S: float, rig: bool, rig2: bool, rp: tuple[float, ...],
        rp2: tuple[float, ...], vs: np.ndarray, hp: tuple[float, float, float],
        hp2: tuple[float, float, float], z: np.ndarray, ep: tuple[float, float],
        es: np.ndarray, meas: np.ndarray, ld: tuple[float, float, float], v_limit: float,
        hr: np.ndarray, hh: np.ndarray, pid: bool, pc: tuple[float, ...],
        observing: bool, op: tuple[float, ...], xs: np.ndarray, ub: np.ndarray,
        out: np.ndarray) -> tuple[int, int]:
    """The closed loop of n + 1 samples, in kernel form, written into ``out`` (a row a series,
    :data:`~pam_control.core.sim.simulator.COLUMNS`, a column a sample); its arguments are
    the module docstring's.

    Returns:
        (samples written, code): :data:`OK`, or the step that failed: its column holds what
        the message needs (:func:`reason`); for :data:`PLANT_NON_FINITE` the samples include
        that step's.
    """
    x1, x2 = x10, x20
    # the law's states: r1, r2, d1_hat, d2_hat, D_hat, the last step's x1, x2, z2, v, and the
    # x1 the stop operators last saw
    cs = np.zeros(10)
    cs[2], cs[3], cs[4] = d1_0, d2_0, D_0
    u = 0.0
    last_ns = 0
    noisy = noise.shape[0] > 0
    lo, hi, vl = limits
    hyst = hp[0] > 0.0
    lst = np.zeros(3)                          # the lead's states
    hs = np.zeros(hr.shape[0])                 # the stop operators'
    pst = np.zeros(3)                          # the PID's states
    for i in range(n + 1):
        t = i * Tc
        if i == k_change:                      # a new plant: its hysteresis starts afresh
            p, w, m_stop, u_M = p2, w2, m_stop2, u_M2
            rig, rp, hp = rig2, rp2, hp2
            hyst = hp[0] > 0.0
            for j in range(z.shape[0]):
                z[j] = 0.0
        y1, y2 = measured(ep, es, delay, meas, noise, n1, n2, noisy, i, t, x1, x2)
        ns = int(round(t * 1e9))
        yr0, yr1, yr2 = reference_at(kind, q, comps, t)
        y, yd, ydd = clamp(lo, hi, vl, yr0, yr1, yr2)
        dt = 0.0 if i == 0 else (ns - last_ns) * 1e-9
        last_ns = ns
        x2c = observe(op, xs, ub, y1, u, y2) if observing and i > 0 else y2
        if pid:                                # a baseline: the PID
            code, v_cmd = pid_sample(pc, pst, out, i, y1, x2c, y, yd, ydd, u, dt, B, S)
        else:
            code, v_cmd = law_sample(k, cs, lst, hs, ld, hr, hh, s, guarded, b0, u_M_known,
                                     pbound, v_limit, out, i, y1, x2c, y, yd, ydd, u, dt, B,
                                     S)
        if code != OK:
            return i, code
        out[8, i] = y2                         # the x2 measured (the law had x2c)
        u = sat(v_cmd, u_M)                    # the valve's u, held over the period
        out[0, i], out[1, i], out[2, i] = t, x1, x2
        out[3, i], out[4, i], out[5, i], out[6, i] = yr0, yr1, yr2, u
        if i == n:
            break
        if rig:                                # the valve line, the friction, the hysteresis
            if not valve_command(rp, vs, t, u):
                return i, RING_FULL
            x1, x2, p = rig_period(f, g, p, w, m_stop, rp, vs, hyst, hp, z, t, x1, x2,
                                   substeps, h)
        else:
            for j in range(substeps):
                x1, x2 = rk4_plant(f, p, w, t + j * h, x1, x2, u, h)
                if m_stop != _INF:
                    x1, x2 = end_stops((m_stop,), x1, x2)
        if x1 - x1 != 0.0 or x2 - x2 != 0.0:
            return i + 1, PLANT_NON_FINITE
    return n + 1, OK


def measured(ep: tuple[float, float], es: np.ndarray, delay: int, meas: np.ndarray,
             noise: np.ndarray, n1: float, n2: float, noisy: bool, i: int, t: float,
             x1: float, x2: float) -> tuple[float, float]:
    """What the controller reads at sample i of the state (x1, x2): through the encoder (its
    ``ep``, state ``es``; q = 0: the state itself), ``delay`` samples late (``meas`` keeps
    them), plus the noise's sample (``noisy``: n1, n2 times ``noise[i]``)."""
    if ep[0] != 0.0:
        y1, y2 = encoder_reading(ep, es, t, encoder_count(ep[0], x1))
    else:
        y1, y2 = x1, x2
    if delay:
        meas[i, 0], meas[i, 1] = y1, y2
        j = i - delay if i >= delay else 0
        if j < i:
            y1, y2 = meas[j, 0], meas[j, 1]
    if noisy:
        y1, y2 = y1 + n1 * noise[i, 0], y2 + n2 * noise[i, 1]
    return y1, y2


def rig_period(f: Any, g: Any, p: tuple[float, ...], w: np.ndarray, m_stop: float,
               rp: tuple[float, ...], vs: np.ndarray, hyst: bool,
               hp: tuple[float, float, float], z: np.ndarray, t: float, x1: float, x2: float,
               substeps: int, h: float) -> tuple[float, float, tuple[float, ...]]:
    """One control period of the rig's joint from time t, its valve line commanded: each
    substep through the valve line's pieces, the end stops, and the muscles' hysteresis
    (``hyst``) moving its elements ``z`` and the plant's factors in ``p``. Returns (x1, x2,
    p)."""
    for j in range(substeps):
        x1_before = x1
        x1, x2 = valve_integrate(rp, f, p, w, vs, t + j * h, x1, x2, h)
        if m_stop != _INF:
            x1, x2 = end_stops((m_stop,), x1, x2)
        if hyst and x1 == x1:
            m1, m2 = hysteresis_update(hp, z, x1_before, x1)
            p = g(p, m1, m2)
    return x1, x2, p


def law_sample(k: Any, cs: np.ndarray, lst: np.ndarray, hs: np.ndarray,
               ld: tuple[float, float, float], hr: np.ndarray, hh: np.ndarray,
               s: tuple[bool, float, float, bool, float], guarded: bool, b0: float,
               u_M_known: float, pbound: float, v_limit: float, out: np.ndarray, i: int,
               y1: float, y2: float, y: float, yd: float, ydd: float, u: float, dt: float,
               B: float, S: float) -> tuple[int, float]:
    """The adaptive law's step at sample i (AdaptiveBacksteppingController.step), its signals
    written into out's column i: (code, v_cmd); ``cs`` its states (:func:`run`)."""
    r1, r2, d1h, d2h, Dh, px1, px2, pz2, pv, sx1 = (cs[0], cs[1], cs[2], cs[3], cs[4], cs[5],
                                                    cs[6], cs[7], cs[8], cs[9])
    if i == 0:
        u_used = 0.0
        delta_u = 0.0
    else:
        u_used = u
        delta_u = lead_inverse(ld, lst, u_used, dt) if ld[2] > 1.0 else u_used - pv
        # forward Euler of (14) and (28) over the last period, then the projection
        r1_dot, r2_dot, d1_dot, d2_dot, D_dot = law_derivatives(
            k, px1, px2, pz2, r1, r2, d1h, d2h, Dh, delta_u)
        r1 += dt * r1_dot
        r2 += dt * r2_dot
        d1h += dt * d1_dot
        d2h += dt * d2_dot
        Dh += dt * D_dot
        if Dh < 0.0 or pbound != _INF:
            d1h, d2h, Dh = box(d1h, d2h, Dh, pbound)
    hc = 0.0
    if hr.shape[0]:
        hc = stop_operators(hr, hh, hs, 0.0 if i == 0 or y1 - y1 != 0.0 else y1 - sx1)
        cs[9] = y1
    v, v_cmd, alpha_bar, z1, z2, alpha1, alpha1_dot, delta = law_evaluate(
        k, y1, y2, y, yd, ydd, r1, r2, d1h, d2h, Dh, hc)
    st = r1 + r2 + d1h + d2h + Dh + v + u_used
    if st - st != 0.0:
        out[0, i], out[1, i], out[2, i], out[3, i], out[4, i] = y1, y2, y, yd, ydd
        out[5, i], out[6, i], out[7, i], out[8, i], out[9, i] = u, r1, r2, d1h, d2h
        out[10, i] = Dh
        return CONTROLLER_NON_FINITE, 0.0
    cs[0], cs[1], cs[2], cs[3], cs[4] = r1, r2, d1h, d2h, Dh
    cs[5], cs[6], cs[7], cs[8] = y1, y2, z2, v
    if ld[2] > 1.0:
        v_cmd = lead_output(ld, lst, v, dt, i == 0, v_limit)
    margin = 1.0
    if guarded:
        margin = region_of(s, b0, u_M_known, d1h, d2h, delta + Dh, y1, y2)[2]
    out[7, i], out[8, i] = y1, y2
    out[9, i], out[10, i], out[11, i], out[12, i] = v, v_cmd, alpha_bar, u_used
    out[13, i], out[14, i], out[15, i], out[16, i], out[17, i] = delta_u, z1, z2, r1, r2
    out[18, i], out[19, i], out[20, i], out[21, i], out[22, i] = alpha1, alpha1_dot, d1h, d2h, Dh
    out[23, i], out[24, i] = y1 - y, margin
    if not (-B < y1 < B and -B < y2 < B and -S < v < S and -S < r1 < S and -S < r2 < S
            and abs(d1h) + abs(d2h) + Dh < S):
        return LEFT_BOUNDS, v_cmd
    return OK, v_cmd


def pid_sample(pc: tuple[float, ...], pst: np.ndarray, out: np.ndarray, i: int, y1: float,
               y2: float, y: float, yd: float, ydd: float, u: float, dt: float, B: float,
               S: float) -> tuple[int, float]:
    """The PID baseline's step at sample i (PIDController.step), its signals written into
    out's column i: (code, v_cmd)."""
    code, v, v_cmd, u_used, delta_u = pid_step(pc, pst, y1, y2, y, yd, ydd, u, dt, i == 0)
    if code != PID_OK:
        out[0, i], out[1, i], out[2, i], out[3, i], out[4, i] = y1, y2, y, v, pst[0]
        return (PID_INPUT if code == PID_INPUT_NON_FINITE else PID_OVERFLOWED), 0.0
    out[7, i], out[8, i] = y1, y2
    out[9, i], out[10, i], out[11, i], out[12, i], out[13, i] = v, v_cmd, v, u_used, delta_u
    out[14, i] = -(y - y1)
    for j in range(15, 23):
        out[j, i] = 0.0
    out[23, i], out[24, i] = y1 - y, 0.0
    if not (-B < y1 < B and -B < y2 < B and -S < v < S):
        return LEFT_BOUNDS, v_cmd
    return OK, v_cmd


def run_linear(*args: Any) -> tuple[int, int]:
    """:func:`run` on the linear model (48)."""
    return run(linear_deriv, linear_factors, *args)


def run_physical(*args: Any) -> tuple[int, int]:
    """:func:`run` on the physical joint (1)-(4)."""
    return run(physical_deriv, physical_factors, *args)


# ---------------------------------------------------------------------------------------------
# The Python side: what the loop takes, from a scenario, and what it gives back


def unsupported(sc: Any, controller: Any = None) -> str | None:
    """Why :func:`run` cannot run scenario ``sc`` (None: it can): what it leaves out."""
    from pam_control.core.config.scenario import changed_plant
    from pam_control.core.plant.model import disturbance_table
    pl, c, sim = sc.plant, sc.controller, sc.sim
    from pam_control.core.control.baselines import PIDController
    if controller is not None and type(controller) is not PIDController:
        return (f'a controller object ({type(controller).__name__}) runs in the full '
                'simulator')
    if controller is not None and not controller.at_rest:
        return 'a PID that has stepped before (its state) runs in the full simulator'
    if sim.mode != 'sampled':
        return 'the continuous mode runs in the full simulator'
    if disturbance_table(pl.disturbance) is None:
        return 'a noise disturbance (its generator is Python)'
    if c.saturation.remedy != 'none' or c.saturation.u_M_observed:
        return 'the remedy or an observed u_M (controller.saturation)'
    if c.observer.kind != 'none' and c.observer.period not in (0.0, 1.0 / sim.control_rate):
        return 'an observer discretized at another period than the control period'
    if sim.applied_input != 'valve_applied':
        return 'sim.applied_input command'
    after = changed_plant(sc)
    if after is not None and (after.model != pl.model
                              or disturbance_table(after.disturbance) is None):
        return 'a change to another model or to a noise disturbance (sim.change)'
    if after is not None and ((after.valve, after.sensor, after.friction)
                              != (pl.valve, pl.sensor, pl.friction)):
        return "a change of the rig's valve, encoder or friction (sim.change)"
    return None


def _plant_args(cfg: Any) -> tuple[Any, ...]:
    """The plant's arguments of :func:`run`: p, w, m_stop, u_M; and its rig's: whether the
    valve line runs, its rp, the hysteresis's hp (h = 0: none)."""
    from pam_control.core.plant.model import disturbance_table, make_plant
    from pam_control.core.plant.rig import valve_params
    plant = make_plant(cfg)
    m = getattr(plant, 'theta_max', _INF) if getattr(plant, 'has_end_stops', False) else _INF
    c = cfg.physical
    rp = valve_params(cfg.valve, cfg.friction, 1.0 / c.J if c is not None else 1.0)
    hp = getattr(plant, 'hysteresis', None) or (0.0, 1.0, 0.0)
    return (plant.kernel_params(), disturbance_table(cfg.disturbance), m, plant.u_M,
            cfg.valve_line, rp, hp)


def arguments(sc: Any, controller: Any = None) -> tuple[Any, tuple[Any, ...]]:
    """The controller loop the full simulator would build (its gains, limits and bounds, read
    from it) and :func:`run`'s arguments after ``f`` and ``g`` for scenario ``sc`` and
    ``controller`` (None: the scenario's; a PIDController) (:func:`unsupported` is None)."""
    from pam_control.core.config.scenario import changed_plant
    from pam_control.core.plant.model import HYSTERESIS_ELEMENTS
    from pam_control.core.plant.reference import reference_params
    from pam_control.core.plant.rig import Encoder, valve_state
    from pam_control.core.sim.simulator import COLUMNS, controller_loop
    sim = sc.sim
    Tc = 1.0 / sim.control_rate
    n = int(round(sim.duration * sim.control_rate))
    m = sim.substeps
    loop = controller_loop(sc)
    ctrl = loop.ctrl
    p, w, m_stop, u_M, rig, rp, hp = before = _plant_args(sc.plant)
    after = changed_plant(sc)
    k_change = (int(math.ceil(sim.change_at * sim.control_rate - 1e-9))
                if after is not None and sim.change_at != _INF else -1)
    p2, w2, m2, u_M2, rig2, rp2, hp2 = _plant_args(after) if k_change >= 0 else before
    kind, q, comps = reference_params(sc.reference)
    lim = loop.limiter
    noisy = sim.noise_x1 > 0.0 or sim.noise_x2 > 0.0
    noise = (np.random.default_rng(sim.noise_seed).standard_normal((n + 1, 2)) if noisy
             else np.zeros((0, 2)))
    delay = int(round(sim.measurement_delay * sim.control_rate))
    g = ctrl.gains
    i = ctrl.cfg.initial
    s = loop.settings
    out = np.zeros((len(COLUMNS), n + 1))
    # the rig: the valve line's state with room for the changes within its delay, the
    # hysteresis's elements, the encoder's
    vs = np.array(valve_state(rp, 0.0, int(max(rp[1], rp2[1]) * sim.control_rate) + 3))
    z = np.zeros(2 * HYSTERESIS_ELEMENTS if max(hp[0], hp2[0]) > 0.0 else 0)
    enc = Encoder(sc.plant.sensor)
    meas = np.zeros((n + 1 if delay else 0, 2))
    # the observer, as ControllerLoop builds it at the first step's dt (the stamps' spacing)
    ob = loop.observer
    fo = None if ob is None else ob.filter_at(ob.o.period or int(round(Tc * 1e9)) * 1e-9)
    op = fo.op if fo is not None else (0.0,) * OP_SIZE
    xs, ub = np.zeros(STATE_SIZE), np.zeros(fo.delay + 1 if fo is not None else 1)
    return loop, (p, w, m_stop, u_M, p2, w2, m2, u_M2, k_change,
                  float(sc.plant.x0[0]), float(sc.plant.x0[1]), n, Tc, m, Tc / m,
                  kind, q, np.array(comps, dtype=float).reshape(-1, 3),
                  (lim.lower, lim.upper, lim.velocity), noise, float(sim.noise_x1),
                  float(sim.noise_x2), delay, g,
                  ctrl.cfg.saturation.u_M != _INF, ctrl.cfg.saturation.region_params(),
                  ctrl.b0, ctrl.cfg.saturation.u_M, i.d1_hat, i.d2_hat, i.D_hat,
                  g.projection_bound, s.state_bound, s.signal_bound, rig, rig2, rp, rp2, vs,
                  hp, hp2, z, (enc.q, enc.wc), np.array(enc.e), meas,
                  ctrl._lead or (0.0, 0.0, 1.0), g.v_limit, np.array(ctrl._sr, dtype=float),
                  np.array(ctrl._sh, dtype=float), controller is not None,
                  controller.params if controller is not None else (0.0,) * 7,
                  fo is not None, op, xs, ub, out)


def reason(code: int, row: np.ndarray, i: int, Tc: float, B: float, S: float,
           ) -> tuple[str | None, float | None]:
    """The full simulator's reason and time for :func:`run`'s code at sample i (``row``: what
    :func:`run` wrote for it)."""
    from pam_control.core.control.control_loop import left_bounds
    from pam_control.core.control.controller import Signals, _non_finite
    t = i * Tc
    if code == OK:
        return None, None
    if code == RING_FULL:
        raise RuntimeError(f"the valve line's ring is full at t={t:.6g}: sized too small")
    if code == PID_INPUT:
        x1, x2, y_r = row[:3].tolist()
        return f'numerical error: non-finite input: x1={x1}, x2={x2}, y_r={y_r}', t
    if code == PID_OVERFLOWED:
        v, integral = row[3:5].tolist()
        return f'numerical error: PID output overflowed: v={v}, integral={integral}', t
    if code == PLANT_NON_FINITE:
        t = (i - 1) * Tc
        return f'plant state became non-finite after t={t:.6g}', t + Tc
    if code == CONTROLLER_NON_FINITE:
        a = row[:11].tolist()
        return ('numerical error: ' + _non_finite(*a[:5], None if i == 0 else a[5], *a[6:]),
                t)
    sig = Signals(*row[9:].tolist())
    return left_bounds(row[7], row[8], sig, B, S), t


def simulate_series(sc: Any, runners: tuple[Any, Any] | None = None, controller: Any = None
                    ) -> tuple[np.ndarray, str | None, float | None]:
    """The series of :func:`run` for ``sc``, one row each (with ``runners``: the compiled
    (linear, physical) entry points; None: this module's, pure Python; ``controller``: a
    PIDController instead of the law, at rest), the reason it stopped and when."""
    loop, args = arguments(sc, controller)
    linear, physical = runners or (run_linear, run_physical)
    entry = linear if sc.plant.model == 'linear' else physical
    count, code = entry(*args)
    out = args[-1]
    s = loop.settings
    why, t_fail = reason(code, out[:, min(count, out.shape[1] - 1)], count,
                         1.0 / sc.sim.control_rate, s.state_bound, s.signal_bound)
    return out[:, :count], why, t_fail
