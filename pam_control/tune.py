"""Gains tuned for a rig over its uncertainty (pam-tune): a seeded search of the controller's
knobs, each candidate scored over the same draws of the plant.

ROS-free; the console script is :mod:`pam_control.cli.tune`.

- **The cost of one run** (:func:`run_cost`): the RMS error over t >= metrics.t_start plus
  ``tv_weight`` times TV(u) per second (the command's roughness: a valve driven with a
  rough command buzzes, heats and wears). A run that leaves its bounds, saturates 5 % of the
  time or more, holds a limit cycle or latches (the joint pinned, still and short of the
  reference under a saturated command, for the controller node's latch_timeout, 1 s, or
  longer: :mod:`pam_control.core.control.latch`) is infeasible: it costs
  :data:`INFEASIBLE` plus its RMS (where it has one), so that among infeasible candidates the
  search still moves towards the feasible ones.
- **Robust** (:func:`draws`): every candidate runs on the same draws of the plant (common
  random numbers): the nominal plant first, then the model's parameters each times
  U(1 - band, 1 + band) and the rig's effects' sizes each times U(1 - rig_band, 1 + rig_band),
  from one seeded generator. The candidate's cost is the statistic over its draws: ``worst``
  (the largest), ``p90`` (the 90th percentile, the draw at rank ceil(0.9 n)) or ``nominal``
  (the nominal plant's, provided every draw is feasible: else the worst).
- **The search** (:func:`tune`): scipy.optimize.differential_evolution over the knobs in log
  scale (gains span decades), seeded, with the start (the scenario's or the file's values)
  in its first population, ``updating='deferred'`` so that a whole generation (candidates x
  draws) goes to the executor at once, no polishing (a gradient step on a cost of limit
  cycles and saturation is noise). DE was chosen over optuna and nevergrad: it is in scipy
  (a rosdep key the package already needs, python3-scipy), it is deterministic under its
  seed with parallel generations, and its budget is exact (generations x population).
  Deterministic: the same seed, budget and draws give the same gains on any executor.
- **Ctrl-C** stops the search at once; the best candidate evaluated so far is returned
  (:attr:`Result.interrupted`), and pam-tune writes it.

The law's knobs (:data:`LAW_KNOBS`) and the PID's (:data:`PID_KNOBS`, b0-normalised as
:mod:`pam_control.compare` tunes it) are searched with the same cost, draws and budget.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from pam_control.compare import Task, pid_from_normalised, run_all
from pam_control.core.config.scenario import Scenario, load_scenario, resolve_b0
from pam_control.core.config.settings import ControllerNodeSettings
from pam_control.core.errors import ConfigError

#: the cost of an infeasible run, plus its RMS where finite
INFEASIBLE = 1000.0
#: the feasibility bound on the time saturated
MAX_SATURATION = 0.05
#: a run whose longest pinned stretch reaches this [s] latches: the controller node's default
#: latch_timeout, the rule the node would apply on the rig
LATCH_S: float = ControllerNodeSettings().latch_timeout
STATISTICS = ('nominal', 'worst', 'p90')
#: the statistic over the draws where none is given: the best on the nominal plant among the
#: candidates feasible on every draw
DEFAULT_STATISTIC = 'nominal'


@dataclass(frozen=True)
class Knob:
    """One searched value: a dotted parameter (the law's: ``controller.gains.c1``; the PID's:
    ``Kp``, ``inv_Ti``, ``Td``), its bounds, searched in log scale."""

    name: str
    low: float
    high: float

    def __post_init__(self) -> None:
        if not (0.0 < self.low < self.high and math.isfinite(self.high)):
            raise ConfigError(f'knob {self.name}', f'needs 0 < low < high, got {self.low}, '
                                                   f'{self.high}')


#: the law's knobs: factors of the start's value (low, high), each where its start is > 0 (a
#: log-scale search needs one; the adaptation's time constants are pam-identify's) and means
#: something (the observer's where it is on, the boundary layer with a smooth D term)
LAW_KNOBS: tuple[tuple[str, float, float], ...] = (
    ('controller.gains.c1', 0.2, 5.0), ('controller.gains.c2', 0.2, 5.0),
    ('controller.robust.boundary_layer', 0.1, 10.0),
    ('controller.robust.delta_c', 0.1, 10.0),
    ('controller.adaptation.tau_d1', 0.1, 10.0), ('controller.adaptation.tau_d2', 0.1, 10.0),
    ('controller.observer.accel_noise', 0.1, 10.0),
    ('controller.observer.disturbance_noise', 0.1, 10.0))
#: the PID's knobs, b0-normalised (compare.pid_from_normalised): absolute bounds
PID_KNOBS: tuple[Knob, ...] = (Knob('Kp', 0.5, 500.0), Knob('inv_Ti', 0.01, 50.0),
                               Knob('Td', 1e-4, 1.0))

#: the model's parameters the draws perturb, by plant model
MODEL_PARAMS = {'linear': ('plant.linear.d1', 'plant.linear.d2', 'plant.linear.b0'),
                'physical': ('plant.physical.J', 'plant.physical.b_v', 'plant.physical.ku')}
#: the rig's effects the draws perturb (those that are on)
RIG_PARAMS = ('plant.valve.tau', 'plant.valve.delay', 'plant.valve.deadband',
              'plant.friction.coulomb', 'plant.friction.static', 'plant.physical.hysteresis')


def value_of(sc: Scenario, name: str) -> Any:
    """The value of a dotted parameter in a scenario (``controller.gains.c1``).

    Raises:
        AttributeError: no such parameter.
    """
    obj: Any = sc
    for part in name.split('.'):
        obj = getattr(obj, part)
    return obj


def draws(sc: Scenario, n: int, seed: int, band: float = 0.2, rig_band: float = 0.5
          ) -> list[tuple[str, ...]]:
    """n draws of the plant as overrides: the nominal first, then each of the model's
    parameters (:data:`MODEL_PARAMS`) times U(1 - band, 1 + band) and each rig effect that is
    on (:data:`RIG_PARAMS`, nonzero) times U(1 - rig_band, 1 + rig_band), one seeded
    generator, row by row. Coulomb friction and its breakaway level move together (the same
    factor), so the breakaway stays above it."""
    if n < 1:
        raise ConfigError('draws', f'needs at least 1, got {n}')
    for name, b in (('band', band), ('rig_band', rig_band)):
        if not 0.0 <= b < 1.0:
            raise ConfigError(name, f'must be in [0, 1), got {b}')
    model = [p for p in MODEL_PARAMS.get(sc.plant.model, ()) if value_of(sc, p)]
    rig = [p for p in RIG_PARAMS if _on(sc, p)]
    rng = np.random.default_rng(seed)
    out: list[tuple[str, ...]] = [()]
    for _ in range(n - 1):
        fm = rng.uniform(1.0 - band, 1.0 + band, len(model))
        fr = rng.uniform(1.0 - rig_band, 1.0 + rig_band, len(rig))
        ov = [f'{p}={float(value_of(sc, p) * f)!r}' for p, f in zip(model, fm)]
        for p, f in zip(rig, fr):
            if p == 'plant.friction.static':
                continue
            ov.append(f'{p}={float(value_of(sc, p) * f)!r}')
            if p == 'plant.friction.coulomb' and _on(sc, 'plant.friction.static'):
                ov.append(f'plant.friction.static={float(sc.plant.friction.static * f)!r}')
        out.append(tuple(ov))
    return out


def _on(sc: Scenario, name: str) -> bool:
    try:
        v = value_of(sc, name)
    except AttributeError:             # plant.physical of a linear plant
        return False
    return bool(v)


def run_cost(m: dict[str, Any], duration: float, tv_weight: float,
             max_saturation: float = MAX_SATURATION) -> float:
    """The cost of one run's metrics (module docstring); ``max_saturation`` > 1 admits any
    time saturated (:func:`pam_control.compare.tune_pid` on the paper's cases)."""
    rms = m.get('rms_error')
    finite = rms is not None and math.isfinite(rms)
    if not (m.get('bounded') and finite) or m.get('saturation_fraction', 1.0) >= max_saturation \
            or m.get('limit_cycle') or (m.get('longest_pinned_s') or 0.0) >= LATCH_S:
        return INFEASIBLE + (rms if finite else INFEASIBLE)
    return float(rms) + tv_weight * float(m['total_variation_u']) / duration


def statistic(costs: Sequence[float], kind: str) -> float:
    """The cost of a candidate from its draws' (``costs[0]`` the nominal plant's): ``worst``
    the largest; ``p90`` the draw at rank ceil(0.9 n) of the sorted costs (no interpolation:
    a cost some draw had); ``nominal`` the nominal plant's where every draw is feasible, else
    the worst (robust feasibility, nominal performance)."""
    c = sorted(costs)
    if kind == 'worst':
        return c[-1]
    if kind == 'p90':
        return c[max(math.ceil(0.9 * len(c)) - 1, 0)]
    if kind == 'nominal':
        return c[-1] if c[-1] >= INFEASIBLE else costs[0]
    raise ConfigError('statistic', f'{kind!r}: expected one of {", ".join(STATISTICS)}')


@dataclass(frozen=True)
class Problem:
    """What is tuned: the scenario and its overrides (a params file's, --set), which
    controller (``law`` or ``pid``), its knobs, the draws, the cost's weight and statistic,
    the feasibility bound on the time saturated, and a constraint on the knobs' values checked
    before any run: ``constraint(values)`` > 0 says by how much (relative) they break it, and
    the candidate costs 2 INFEASIBLE plus that, unrun (compare's noise budget)."""

    scenario: str
    overrides: tuple[str, ...]
    controller: str
    knobs: tuple[Knob, ...]
    plant_draws: tuple[tuple[str, ...], ...]
    tv_weight: float = 4e-5
    statistic: str = DEFAULT_STATISTIC
    duration: float = 20.0
    b0: float = 1.0
    max_saturation: float = MAX_SATURATION
    constraint: Callable[[dict[str, float]], float] | None = None

    def broken(self, x: np.ndarray) -> float:
        """How far candidate x breaks :attr:`constraint` (0: it keeps it, or there is none)."""
        return 0.0 if self.constraint is None else max(self.constraint(self.values(x)), 0.0)

    def tasks(self, x: np.ndarray) -> list[Task]:
        """The runs of candidate x (the knobs' logarithms): one a draw."""
        vals = list(self.values(x).values())
        if self.controller == 'pid':
            pid = pid_from_normalised(*vals, self.b0)
            return [(self.scenario, self.overrides + d, asdict(pid)) for d in self.plant_draws]
        own = tuple(f'{k.name}={v!r}' for k, v in zip(self.knobs, vals))
        return [(self.scenario, self.overrides + d + own, None) for d in self.plant_draws]

    def values(self, x: np.ndarray) -> dict[str, float]:
        """The knobs' values of candidate x, to 6 significant digits: what the runs use is
        what the params file says, to the bit."""
        return {k.name: float(f'{math.exp(v):.6g}') for k, v in zip(self.knobs, x)}


def default_knobs(sc: Scenario, controller: str) -> tuple[Knob, ...]:
    """The PID's :data:`PID_KNOBS`; the law's :data:`LAW_KNOBS` around scenario ``sc``'s
    values, where the start is > 0 and the knob means something: the observer's only where
    it is on, its disturbance level only where the Kalman filter has that state, the boundary
    layer only with a smooth D term."""
    if controller == 'pid':
        return PID_KNOBS
    c = sc.controller
    off = {'controller.observer.accel_noise': c.observer.kind == 'none',
           'controller.observer.disturbance_noise': c.observer.kind != 'kalman',
           'controller.robust.boundary_layer': c.robust.d_term == 'sign'}
    return tuple(Knob(name, lo * value_of(sc, name), hi * value_of(sc, name))
                 for name, lo, hi in LAW_KNOBS
                 if not off.get(name, False) and value_of(sc, name) > 0.0)


def problem(scenario: str, overrides: Sequence[str] = (), controller: str = 'law',
            n_draws: int = 8, seed: int = 1, band: float = 0.2, rig_band: float = 0.5,
            tv_weight: float = 4e-5, stat: str = DEFAULT_STATISTIC,
            knobs: Sequence[Knob] | None = None, max_saturation: float = MAX_SATURATION,
            constraint: Callable[[dict[str, float]], float] | None = None
            ) -> tuple[Problem, np.ndarray]:
    """The problem of tuning ``controller`` on ``scenario`` (with ``overrides``: a params
    file's, --set) and the start (the knobs' logarithms at the scenario's values, or, for the
    PID, the middle of its bounds); ``knobs`` None: :func:`default_knobs`; ``max_saturation``
    and ``constraint``: :class:`Problem`'s."""
    if controller not in ('law', 'pid'):
        raise ConfigError('controller', f'{controller!r}: expected law or pid')
    if stat not in STATISTICS:
        raise ConfigError('statistic', f'{stat!r}: expected one of {", ".join(STATISTICS)}')
    if not (tv_weight >= 0.0 and math.isfinite(tv_weight)):
        raise ConfigError('tv_weight', f'must be finite and >= 0, got {tv_weight}')
    if not max_saturation > 0.0:
        raise ConfigError('max_saturation', f'must be > 0, got {max_saturation}')
    sc = load_scenario(scenario, list(overrides))
    knobs = default_knobs(sc, controller) if knobs is None else tuple(knobs)
    if controller == 'pid':
        if [k.name for k in knobs] != [k.name for k in PID_KNOBS]:
            raise ConfigError('knobs', 'the PID is tuned on Kp, inv_Ti and Td')
        x0 = np.array([0.5 * (math.log(k.low) + math.log(k.high)) for k in knobs])
    else:
        start = []
        for k in knobs:
            try:
                v = value_of(sc, k.name)
            except AttributeError:
                raise ConfigError(f'knob {k.name}', 'no such parameter of the scenario') from None
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f'knob {k.name}', f'is not a number ({v!r})')
            start.append(math.log(min(max(float(v), k.low), k.high)))
        x0 = np.array(start)
    d = tuple(draws(sc, n_draws, seed, band, rig_band))
    return Problem(scenario, tuple(overrides), controller, knobs, d, tv_weight, stat,
                   sc.sim.duration, resolve_b0(sc), max_saturation, constraint), x0


@dataclass
class Result:
    """The best candidate (its values and cost), every evaluation (values' logarithms, cost),
    whether Ctrl-C ended the search, and the simulations run (a candidate that breaks the
    problem's constraint runs none)."""

    values: dict[str, float]
    cost: float
    evaluations: int
    generations: int
    interrupted: bool
    runs: int = 0
    best_runs: list[dict[str, Any]] = field(default_factory=list, repr=False)
    history: list[tuple[tuple[float, ...], float]] = field(default_factory=list, repr=False)


def tune(pr: Problem, x0: np.ndarray, budget: int, seed: int,
         executor: Executor | None = None, workers: int | None = None,
         progress: Callable[[int, int, float], None] | None = None,
         popsize: int = 5) -> Result:
    """Search ``pr``'s knobs with at most ``budget`` candidates (module docstring), seeded.
    ``progress(generation, generations, best cost)`` after each generation. Without an
    executor, one process pool of ``workers`` serves the whole search (a pool a generation
    made compare.tune_pid take about 3x as long: 12.0 s against 3.7-4.5)."""
    if executor is None:
        with ProcessPoolExecutor(max_workers=workers or os.cpu_count()) as pool:
            return tune(pr, x0, budget, seed, pool, None, progress, popsize)
    from scipy.optimize import differential_evolution
    D = len(pr.knobs)
    if D == 0:
        raise ConfigError('knobs', 'nothing to tune')
    pop = popsize * D
    if budget < 2 * pop:
        raise ConfigError('budget', f'needs at least two generations of {pop} candidates '
                                    f'({popsize} a knob), got {budget}')
    maxiter = budget // pop - 1
    bounds = [(math.log(k.low), math.log(k.high)) for k in pr.knobs]
    best: dict[str, Any] = {'cost': math.inf, 'x': x0, 'runs': []}
    history: list[tuple[tuple[float, ...], float]] = []
    gen, n_runs = [0], [0]

    def evaluate(f: Any, xs: Any) -> list[float]:
        xs = [np.asarray(x, dtype=float) for x in xs]
        broken = [pr.broken(x) for x in xs]
        tasks = [t for x, b in zip(xs, broken) if not b for t in pr.tasks(x)]
        runs = iter(run_all(tasks, executor, workers, progress=False, desc='pam-tune'))
        n_runs[0] += len(tasks)
        n = len(pr.plant_draws)
        out = []
        for x, b in zip(xs, broken):
            mine = [next(runs) for _ in range(n)] if not b else []
            c = 2.0 * INFEASIBLE + b if b else statistic(
                [run_cost(m, pr.duration, pr.tv_weight, pr.max_saturation) for m in mine],
                pr.statistic)
            history.append((tuple(float(v) for v in x), c))
            if c < best['cost']:
                best.update(cost=c, x=x, runs=mine)
            out.append(c)
        if progress is not None:
            progress(gen[0], maxiter + 1, best['cost'])
        gen[0] += 1
        return out

    interrupted = False
    try:
        differential_evolution(_unused, bounds, maxiter=maxiter, popsize=popsize,
                               polish=False, updating='deferred',
                               # a map-like callable: it gets a whole generation at once
                               workers=lambda f, xs: evaluate(f, list(xs)),
                               x0=np.clip(x0, [b[0] for b in bounds], [b[1] for b in bounds]),
                               tol=0.0, atol=0.0, **_seeded(differential_evolution, seed))
    except KeyboardInterrupt:
        interrupted = True
    return Result(pr.values(best['x']), best['cost'], len(history), gen[0], interrupted,
                  n_runs[0], best['runs'], history)


def _unused(x: Any) -> float:
    raise AssertionError('the generations go through tune.evaluate')


def _seeded(fn: Any, seed: int) -> dict[str, int]:
    """scipy >= 1.15 takes ``rng``, older ones (Ubuntu 24.04's 1.11) ``seed``: the same seed
    gives the same search within one scipy, not across the two."""
    import inspect
    return {'rng' if 'rng' in inspect.signature(fn).parameters else 'seed': seed}



