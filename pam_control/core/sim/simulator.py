"""Offline closed-loop simulator: the same controller code the node runs, around either plant.

Two modes:

- ``sampled`` (default, what a node does): the controller is sampled at ``control_rate``; its
  command is held (ZOH) while the plant is integrated by fixed-step RK4 with ``substeps`` steps per
  control period; the controller measures the input the valve applied over the last period.
- ``continuous`` (for comparison with the paper's figures): the controller's states (14), (28)
  join the plant's in one RK4 integration, the law (26) evaluated at every stage.

The sampled mode can also add what a real loop has (``sim.*``): white Gaussian noise on the
measurement the controller gets, a measurement delay of whole control periods, and a change of
the plant's parameters at ``change_at``. The recorded x1, x2 and the metrics are the true
state's; the controller's own signals (e among them) are what it computed from what it got. Any
object with the controller's ``step`` signature can be passed in (the baselines are).

A run that leaves its bounds (``sim.state_bound``, ``sim.signal_bound``) or produces a
non-finite value stops cleanly at that sample: the series end there, nothing NaN or inf is
written, and the metrics say ``bounded: false`` with the time and the reason.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pam_control.core.control.control_loop import ControllerLoop, left_bounds
from pam_control.core.control.limits import joint_limits
from pam_control.core.control.controller import (SIGNAL_NAMES, Signals, StepGains, make_law,
                                                 margin_of, project)
from pam_control.core.errors import ConfigError
from pam_control.core.plant.integrators import rk4_step
from pam_control.core.control.latch import longest_pinned
from pam_control.core.sim.metrics import compute_metrics
from pam_control.core.plant.model import derived_coefficients, make_plant, sat
from pam_control.core.params import to_dict
from pam_control.core.plant.plant_loop import PlantLoop
from pam_control.core.plant.reference import make_reference
from pam_control.core.config.settings import ControllerNodeSettings, PlantSimSettings
from pam_control.core.config.scenario import Scenario, changed_plant, resolve_b0

#: Columns of a simulation: time, state, reference, the input the valve applied over
#: [t, t + period), then every controller signal (see controller.Signals).
#: the series of a run: the true state x1, x2; the reference; the applied input; x1, x2 as the
#: controller measured them (through the encoder, the measurement delay and the noise: what a
#: bag's joint_states holds, and what pam-identify reads); the controller's signals
COLUMNS: tuple[str, ...] = ('t', 'x1', 'x2', 'y_r', 'y_r_dot', 'y_r_ddot', 'u_applied',
                            'x1_measured', 'x2_measured') + SIGNAL_NAMES


@dataclass
class SimResult:
    """Series and metrics of one run."""

    scenario: Scenario
    data: dict[str, np.ndarray]
    metrics: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.data[key]


class _Quiet:
    """The simulator's log: the loop's events are in the series and the metrics."""

    def info(self, msg: str) -> None:
        pass

    warn = error = info


def controller_loop(sc: Scenario, ctrl: Any = None) -> ControllerLoop:
    """The controller node's loop as the simulator runs it: lockstep, the run's bounds; no
    clamp of dt, no gaps, no latch (the metrics measure the pinned time afterwards)."""
    sim = sc.sim
    cfg = dataclasses.replace(sc.controller, b0=resolve_b0(sc))
    position, velocity = joint_limits(sc)
    settings = ControllerNodeSettings(sync='lockstep', dt_min=1e-12, dt_max=math.inf,
                                      state_bound=sim.state_bound,
                                      signal_bound=sim.signal_bound, latch_timeout=0.0,
                                      position_limits=position, velocity_limit=velocity,
                                      applied_input=sim.applied_input)
    return ControllerLoop(cfg, settings, lockstep=True, log=_Quiet(), controller=ctrl)


def _run_sampled(sc: Scenario, ctrl: Any = None
                 ) -> tuple[list[tuple[float, ...]], str | None, float | None]:
    """The node's loop objects, sample by sample: ControllerLoop.step_sample (the law, dt from
    the stamps, the divergence rule) and PlantLoop (the valve's saturation, the ZOH and RK4),
    as a lockstep run steps them, without the messages."""
    sim = sc.sim
    Tc = 1.0 / sim.control_rate
    n = int(round(sim.duration * sim.control_rate))
    m = sim.substeps
    h = Tc / m
    plant = PlantLoop(sc.plant, PlantSimSettings(mode='lockstep', control_rate=sim.control_rate,
                                                 substeps=m), log=_Quiet())
    ref = make_reference(sc.reference)
    loop = controller_loop(sc, ctrl)
    step = loop.step_sample
    apply, advance = plant.apply, plant.advance
    encoder = plant.encoder.q != 0.0           # x1, x2 as a driver reports them from counts
    u_prev: float | None = None
    rows: list[tuple[float, ...]] = []
    append = rows.append
    # what a real loop adds: measurement noise, measurement delay, a plant that changes
    noisy = sim.noise_x1 > 0.0 or sim.noise_x2 > 0.0
    rng = np.random.default_rng(sim.noise_seed)
    delay = int(round(sim.measurement_delay * sim.control_rate))
    past: deque[tuple[float, float]] = deque(maxlen=delay + 1)
    after = changed_plant(sc)
    k_change = (int(math.ceil(sim.change_at * sim.control_rate - 1e-9))
                if after is not None and sim.change_at != math.inf else -1)
    for k in range(n + 1):
        t = k * Tc
        if k == k_change:
            plant.set_plant(after)
            encoder = plant.encoder.q != 0.0
        yr = ref(t)
        yr0, yr1, yr2 = yr
        x1, x2 = plant.x1, plant.x2
        y1, y2 = plant.measure(t) if encoder else (x1, x2)
        if delay:
            past.append((y1, y2))
            y1, y2 = past[0]
        if noisy:
            w1, w2 = rng.standard_normal(2)
            y1, y2 = y1 + sim.noise_x1 * w1, y2 + sim.noise_x2 * w2
        v_cmd, sig, _, _ = step(round(t * 1e9), y1, y2, yr, u_prev)    # stamp in ns
        if sig is None:
            return rows, loop.diverged, t
        u_prev = apply(v_cmd)               # the valve's u, held over the period
        append((t, x1, x2, yr0, yr1, yr2, u_prev, y1, y2) + sig)
        if k == n:
            break
        if not advance(t, h, m):
            return rows, f'plant state became non-finite after t={t:.6g}', t + Tc
    return rows, None, None


def _run_continuous(sc: Scenario) -> tuple[list[tuple[float, ...]], str | None, float | None]:
    if sc.controller.compensation.valve_tau > 0.0 or sc.controller.compensation.hysteresis:
        raise ConfigError('controller.compensation', 'the valve lead and the hysteresis '
                          'compensation are states of the sampled controller: use sim.mode '
                          'sampled')
    plant = make_plant(sc.plant)
    ref = make_reference(sc.reference)
    cfg = sc.controller.resolved()   # the time constants of (28) as rates
    b0 = resolve_b0(sc)
    u_M = plant.u_M
    h = sc.sim.continuous_step
    n = int(round(sc.sim.duration / h))
    i = cfg.initial

    law_at, derivatives = make_law(StepGains.of(cfg, b0))   # the step's law, once

    def evaluate(t: float, y: tuple[float, ...]) -> tuple[tuple[float, ...], float]:
        x1, x2, r1, r2, d1h, d2h, Dh = y
        yr, yrd, yrdd = ref(t)
        out = law_at(x1, x2, yr, yrd, yrdd, r1, r2, d1h, d2h, Dh)
        return out, sat(out[1], u_M)

    def f(t: float, y: tuple[float, ...]) -> tuple[float, ...]:
        out, u = evaluate(t, y)
        dx1, dx2 = plant.deriv(t, y[0], y[1], u)
        return (dx1, dx2) + derivatives(y[0], y[1], out[4], y[2], y[3], y[4], y[5], y[6],
                                        u - out[0])

    y: tuple[float, ...] = (sc.plant.x0[0], sc.plant.x0[1], 0.0, 0.0, i.d1_hat, i.d2_hat,
                            i.D_hat)
    rows: list[tuple[float, ...]] = []
    for k in range(n + 1):
        t = k * h
        (v, v_cmd, alpha_bar, z1, z2, alpha1, alpha1_dot, _), u = evaluate(t, y)
        yr, yrd, yrdd = ref(t)
        x1, x2, r1, r2, d1h, d2h, Dh = y
        sig = (v, v_cmd, alpha_bar, u, u - v, z1, z2, r1, r2, alpha1, alpha1_dot, d1h, d2h, Dh,
               x1 - yr, margin_of(cfg, b0, x1, x2, d1h, d2h, Dh))
        if not all(math.isfinite(s) for s in sig):
            return rows, 'non-finite value in the controller', t
        why = left_bounds(x1, x2, Signals(*sig), sc.sim.state_bound, sc.sim.signal_bound)
        if why is not None:
            return rows, why, t
        rows.append((t, x1, x2, yr, yrd, yrdd, u, x1, x2) + sig)
        if k == n:
            break
        y = rk4_step(f, t, y, h)
        x1, x2 = plant.constrain(y[0], y[1])
        y = (x1, x2, y[2], y[3]) + project(cfg, y[4], y[5], y[6])
    return rows, None, None


#: simulate()'s engines: the compiled loop where it runs and pays (else the full simulator),
#: the full simulator, the compiled loop or an error
ENGINES = ('auto', 'pure', 'compiled')
#: 'auto' loads the compiled loop for a run of at least this many steps, or in a process that
#: has loaded it (a sweep: compiled.runners()): loading numba and the cached code takes about
#: 1 s (benchmarks/bench_core.py), what the pure path takes for some 80 000 steps
AUTO_MIN_STEPS = 100_000


def engine_for(sc: Scenario, controller: Any = None, engine: str = 'auto'
               ) -> tuple[Any, dict[str, str]]:
    """The compiled loop's entry points for ``sc`` (None: the full simulator runs) and what
    metrics.json says of it: ``{'path': 'compiled' | 'pure', 'why': ...}``.

    Raises:
        ConfigError: ``engine`` 'compiled' where it cannot run, or an unknown engine.
    """
    from pam_control.core.sim import compiled, sweep
    if engine not in ENGINES:
        raise ConfigError('engine', f'must be one of {", ".join(ENGINES)}, got {engine!r}')
    if engine == 'pure':
        return None, {'path': 'pure', 'why': 'asked for'}
    why = sweep.unsupported(sc, controller)
    steps = sc.sim.duration * sc.sim.control_rate
    if why is None and engine == 'auto' and not compiled.loaded() and steps < AUTO_MIN_STEPS:
        why = (f'the pure path: {steps:.0f} steps, fewer than the {AUTO_MIN_STEPS} that pay '
               'for loading the compiled loop (engine compiled runs it)')
    runners, how = (None, '') if why else compiled.runners()
    if runners is None:
        why = why or how
        if engine == 'compiled':
            raise ConfigError('engine', f'the compiled path cannot run this: {why}')
        return None, {'path': 'pure', 'why': why}
    return runners, {'path': 'compiled', 'why': how}


def simulate(sc: Scenario, controller: Any = None, engine: str = 'auto') -> SimResult:
    """Run one scenario and compute its metrics.

    Args:
        sc: a validated scenario.
        controller: a controller object to use instead of the scenario's (anything with the
            ``step`` of :class:`AdaptiveBacksteppingController`, e.g. a baseline); sampled mode
            only.
        engine: 'auto' (the compiled loop, :mod:`pam_control.core.sim.compiled`, where it
            runs this scenario and pays: :data:`AUTO_MIN_STEPS`; else the full simulator),
            'pure' (the full simulator, what lockstep is compared with) or 'compiled'.
            ``metrics['engine']`` says which ran.

    Returns:
        The series (one array per name in :data:`COLUMNS`) and the metrics, which also hold
        every resolved parameter.
    """
    if sc.sim.mode == 'continuous':
        if sc.controller.saturation.remedy != 'none':
            raise ConfigError('controller.saturation.remedy',
                              'the remedy runs in the sampled mode only')
        if controller is not None:
            raise ConfigError('sim.mode', 'a controller object runs in the sampled mode only')
        if sc.controller.observer.kind != 'none':
            raise ConfigError('controller.observer.kind', 'the observer runs in the sampled '
                                                          'mode only')
        if (sc.sim.noise_x1 or sc.sim.noise_x2 or sc.sim.measurement_delay
                or sc.sim.change.strip()):
            raise ConfigError('sim.mode', 'noise, delay and change need the sampled mode')
        if sc.plant.rig_effects:
            raise ConfigError('sim.mode', "the rig's effects (plant.valve, plant.sensor, "
                                          'plant.friction, plant.physical.hysteresis) need the '
                                          'sampled mode')
    runners, path = engine_for(sc, controller, engine)
    if runners is not None:
        from pam_control.core.sim.sweep import simulate_series
        cols, reason, t_fail = simulate_series(sc, runners, controller)
    else:
        if sc.sim.mode == 'continuous':
            rows, reason, t_fail = _run_continuous(sc)
        else:
            rows, reason, t_fail = _run_sampled(sc, controller)
        # one contiguous series a column (views of one transposed copy)
        cols = np.ascontiguousarray(np.array(rows, dtype=float).reshape(-1, len(COLUMNS)).T)
    data = {name: cols[j] for j, name in enumerate(COLUMNS)}
    # the true tracking error (the controller's e is what it measured; equal without noise or
    # delay)
    metrics = compute_metrics(data['t'], data['x1'] - data['y_r'], data['u_applied'],
                              data['v_cmd'],
                              t_start=sc.metrics.t_start, settle_band=sc.metrics.settle_band,
                              bounded=reason is None, t_unbounded=t_fail, reason=reason)
    # the end-stop latch of core.control.latch, with the controller node's default thresholds
    metrics['longest_pinned_s'] = longest_pinned(data['t'], data['x2'], data['x1'] - data['y_r'],
                                                 data['v_cmd'], data['u_applied'],
                                                 sc.controller.v_limit)
    metrics['parameters'] = resolved_parameters(sc)
    metrics['engine'] = path
    return SimResult(sc, data, metrics)


def resolved_parameters(sc: Scenario) -> dict[str, Any]:
    """Every parameter of the run, with b0 resolved and, for the physical joint, (9) derived."""
    out: dict[str, Any] = to_dict(sc)
    out['controller']['b0_resolved'] = resolve_b0(sc)
    eff = sc.controller.adaptation.effective(sc.controller.gains.c2)
    out['controller']['adaptation_effective'] = {k: getattr(eff, k) for k in
                                                 ('eta_d1', 'eta_d2', 'l_d1', 'l_d2')}
    if sc.plant.physical is not None:
        for conv in ('eq3', 'eq9'):
            out['plant']['physical'][f'derived_{conv}'] = \
                derived_coefficients(sc.plant.physical, conv)._asdict()
    return out
