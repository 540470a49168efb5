"""Controller comparison: the paper's controller against its own variants and a tuned PID.

ROS-free; ``benchmarks/report.py`` turns it into ``docs/benchmarks.md``.

Controllers (:data:`CONTROLLERS`):

- ``paper_sign``: the paper's law with sign(z2) D_hat, as printed in (26);
- ``paper_tanh``: the same with tanh(z2 / boundary_layer) D_hat (the smooth variant);
- ``no_aux``: ``paper_sign`` without the auxiliary system, r1 = r2 = 0 (what (14) buys);
- ``pid``: :class:`~pam_control.core.control.baselines.PIDController`, back-calculation
  anti-windup, tuned by :func:`tune_pid`.

PID tuning (:func:`tune_pid`), the same for every plant and reproducible: pam-tune's search
(:func:`pam_control.tune.tune`, scipy's differential evolution, seeded, :data:`PID_BUDGET`
candidates) on the plant's nominal sin scenario, in units normalised by the controller's b0
(kp = Kp / b0, ki = Kp / (b0 Ti), kd = Kp Td / b0; bounds :data:`PID_KP_LOW`,
:data:`PID_INV_TI`, :data:`PID_TD`), subject to a noise budget (:data:`NOISE_BUDGET`: the
command noise that the sensor noise of the noise cases would cause stays within 10 % of u_M;
it is also Kp's upper bound). The cost is this module's, not pam-tune's default: the RMS error
over t >= metrics.t_start alone, one draw (the nominal plant), saturation admitted (on Case
2 the paper's law itself saturates 16-23 % of the time, docs/benchmarks.md); a run that leaves its
bounds, holds a limit cycle or latches is never chosen. The tuned PID then runs, unchanged,
on every scenario of that plant (so on the perturbed ones it is as untuned as the paper's
controller). ``pam-tune --controller pid`` tunes it with pam-tune's own cost instead (TV(u)
weight, draws, saturation < 5 %): docs/baselines.md compares the two controllers so.

Monte Carlo (:func:`monte_carlo`): d1 and d2 each drawn uniformly in +-50 %, the plant's b0 in
+-20 % (the controller keeps the nominal b0), u_M in +-30 % and the initial state shifted
uniformly by +-0.5 rad and +-0.5 rad/s, from one seeded generator; every controller sees the
same draws. Runs go through any :class:`concurrent.futures.Executor` (a process pool by default;
a Dask or Ray executor can be passed in unchanged): tasks are plain tuples, results plain dicts.
"""

from __future__ import annotations

import functools
import logging
import math
import os
import sys
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from pam_control.core.control.baselines import PIDConfig, PIDController
from pam_control.core.errors import ConfigError
from pam_control.core.plant.model import disturbance_bound
from pam_control.core.params import build
from pam_control.core.control.recoverable import margin, region
from pam_control.core.plant.reference import make_reference
from pam_control.core.config.scenario import Scenario, load_scenario, resolve_b0
from pam_control.core.sim import compiled
from pam_control.core.sim.simulator import simulate

CONTROLLERS: tuple[str, ...] = ('paper_sign', 'paper_remedy', 'paper_tanh', 'no_aux', 'pid')
LABELS: dict[str, str] = {'paper_sign': 'paper, sign(z2)',
                          'paper_remedy': 'paper + remedy (safety filter)',
                          'paper_tanh': 'paper, tanh (smooth)',
                          'no_aux': 'no auxiliary (r1 = r2 = 0)',
                          'pid': 'PID + back-calculation'}
_OVERRIDES: dict[str, tuple[str, ...]] = {
    'paper_sign': ('controller.robust.d_term=sign',),
    'paper_remedy': ('controller.robust.d_term=sign', 'controller.saturation.remedy=filter'),
    'paper_tanh': ('controller.robust.d_term=tanh',),
    'no_aux': ('controller.auxiliary=disabled', 'controller.robust.d_term=sign'),
    'pid': (),
}
METRIC_KEYS: tuple[str, ...] = ('rms_error', 'max_abs_error', 'settling_time',
                                'total_variation_u', 'saturation_fraction', 'bounded',
                                't_unbounded', 'reason', 'limit_cycle', 'longest_pinned_s')

#: The PID tuning's search (:func:`tune_pid`): candidates, seed, and the normalised gains'
#: bounds (Kp's top is the noise budget's, below)
PID_BUDGET, PID_SEED = 240, 1
PID_KP_LOW, PID_INV_TI, PID_TD = 0.5, (0.01, 50.0), (1e-4, 1.0)
#: The tuning's noise budget: gains whose command noise under the sensor noise of the noise
#: cases (SIGMA_X1 rad, SIGMA_X2 rad/s), sqrt((kp SIGMA_X1)^2 + (kd SIGMA_X2)^2), exceeds
#: NOISE_BUDGET u_M are not allowed. Without a bound the best PID on a noise-free, delay-free
#: 1 kHz loop is a relay: the search drives the gains up without end.
SIGMA_X1, SIGMA_X2, NOISE_BUDGET = 0.002, 0.02, 0.1


@dataclass(frozen=True)
class Case:
    """One row group of the table: a scenario, what is added to it, and its plant family."""

    label: str
    scenario: str
    overrides: tuple[str, ...] = ()
    family: str = 'case1'          # whose tuned PID it uses: case1, case2 or physical
    paper: bool = False            # one of the paper's four cases


FAMILY_TUNING: dict[str, str] = {'case1': 'case1_sin', 'case2': 'case2_sin',
                                 'physical': 'physical_sin'}

CASES: tuple[Case, ...] = (
    Case('case1_sin', 'case1_sin', paper=True),
    Case('case1_exp', 'case1_exp', paper=True),
    Case('case2_sin', 'case2_sin', family='case2', paper=True),
    Case('case2_exp', 'case2_exp', family='case2', paper=True),
    Case('physical_sin', 'physical_sin', family='physical'),
    Case('physical_step', 'physical_step', family='physical'),
    Case('case1_sin + sensor noise (2 mrad, 20 mrad/s)', 'case1_sin',
         ('sim.noise_x1=0.002', 'sim.noise_x2=0.02', 'sim.noise_seed=1')),
    Case('physical_sin + sensor noise (2 mrad, 20 mrad/s)', 'physical_sin',
         ('sim.noise_x1=0.002', 'sim.noise_x2=0.02', 'sim.noise_seed=1'), family='physical'),
    Case('case1_sin + 1 ms measurement delay', 'case1_sin', ('sim.measurement_delay=0.001',)),
    Case('case1_sin + 5 ms measurement delay', 'case1_sin', ('sim.measurement_delay=0.005',)),
    Case('physical_sin + 5 ms measurement delay', 'physical_sin',
         ('sim.measurement_delay=0.005',), family='physical'),
    Case('case1_sin, at 10 s: b0 x0.8', 'case1_sin',
         ('sim.change_at=10.0', 'sim.change=plant.linear.b0=1.6')),
    Case('case1_sin, at 10 s: d2 x1.5, b0 x0.8', 'case1_sin',
         ('sim.change_at=10.0', 'sim.change=plant.linear.d2=0.975 plant.linear.b0=1.6')),
    Case('physical_sin, at 10 s: inertia J x2', 'physical_sin',
         ('sim.change_at=10.0', 'sim.change=plant.physical.J=0.1'), family='physical'),
)

#: A task for :func:`run_task`: (scenario, overrides, PID gains as a dict or None).
Task = tuple[str, tuple[str, ...], 'dict[str, Any] | None']


def run_task(task: Task) -> dict[str, Any]:
    """Run one simulation; picklable in and out, so any executor can run it. A sweep's: the
    compiled loop is loaded once a worker (where numba is; the pure path where it is not),
    and ``engine`` says which path ran."""
    scenario, overrides, pid = task
    sc = load_scenario(scenario, list(overrides))
    ctrl = PIDController(build(PIDConfig, pid, 'pid')) if pid is not None else None
    compiled.runners()      # once a worker: the law and the PID run compiled alike
    m = simulate(sc, ctrl).metrics
    return {**{k: m[k] for k in METRIC_KEYS}, 'engine': m['engine']['path']}


def task_for(case: Case, kind: str, pid: PIDConfig | None,
             extra: Sequence[str] = ()) -> Task:
    """The task of one controller on one case (``pid`` is needed for kind ``pid``)."""
    if kind not in CONTROLLERS:
        raise ConfigError('controller', f'{kind!r}: expected one of {", ".join(CONTROLLERS)}')
    if kind == 'pid' and pid is None:
        raise ConfigError('controller', 'the PID needs its gains (tune_pid)')
    ov = tuple(case.overrides) + _OVERRIDES[kind] + tuple(extra)
    return (case.scenario, ov, asdict(pid) if kind == 'pid' and pid is not None else None)


def show_progress(progress: bool | None = None) -> bool:
    """Whether to draw progress bars: ``progress`` if given, else only on a terminal and never
    in CI (the ``CI`` environment variable)."""
    if progress is not None:
        return progress
    return sys.stderr.isatty() and not os.environ.get('CI')


def run_all(tasks: Iterable[Task], executor: Executor | None = None,
            workers: int | None = None, progress: bool | None = None,
            desc: str = 'runs') -> list[dict[str, Any]]:
    """Run tasks through ``executor`` (default: a process pool of ``workers``), results in
    task order; a tqdm progress bar per :func:`show_progress`."""
    tasks = list(tasks)
    if executor is None:
        with ProcessPoolExecutor(max_workers=workers or os.cpu_count()) as ex:
            return run_all(tasks, ex, progress=progress, desc=desc)
    size = batch_size(len(tasks), _workers_of(executor))
    batches = [tasks[i:i + size] for i in range(0, len(tasks), size)]
    futures: dict[Any, int] = {}
    try:
        for b in batches:
            futures[executor.submit(run_batch, b)] = len(b)
        if show_progress(progress) and futures:
            from tqdm import tqdm
            with tqdm(total=len(tasks), desc=desc, unit='run', leave=False) as bar:
                for f in as_completed(futures):
                    bar.update(futures[f])
        return [m for f in futures for m in f.result()]
    except KeyboardInterrupt:
        # Ctrl-C: what has not started is dropped, so that the executor's shutdown does not
        # run it first (a caller that keeps what it has, pam-tune, stops at once)
        for f in futures:
            f.cancel()
        raise


def run_batch(tasks: Sequence[Task]) -> list[dict[str, Any]]:
    """:func:`run_task` of each task, in order: one submission to an executor."""
    return [run_task(t) for t in tasks]


def batch_size(n: int, workers: int) -> int:
    """How many tasks a submission carries: n // (8 workers), from 1 to 16, so that each worker
    gets at least 8 submissions while there are enough. A compiled run takes ~10 ms, what Dask
    spends on a task (its scheduler on the same cores): one a submission made a 1000-draw Monte
    Carlo 2.1 times slower on a 2-worker LocalCluster than on the process pool (13.1 s against
    6.3). At most 16 keeps the last batches short (a pure run takes ~0.2 s) and a progress bar
    moving."""
    return max(1, min(16, n // (8 * max(workers, 1))))


def _workers_of(executor: Executor) -> int:
    """The executor's workers where it tells (a process pool's; a Dask client's threads),
    else this machine's cores."""
    n = getattr(executor, '_max_workers', None)
    client = getattr(executor, '_client', None)
    if client is not None:
        try:
            n = sum(client.nthreads().values())
        except Exception:           # a client that cannot say: the cores here
            n = None
    return int(n) if n else (os.cpu_count() or 1)


@contextmanager
def executor(scheduler: str | None = None, workers: int | None = None) -> Iterator[Executor]:
    """The executor of a sweep: a ``dask.distributed`` cluster at ``scheduler`` (an address,
    e.g. tcp://host:8786), else a ``LocalCluster`` of ``workers`` processes when ``workers`` is
    given, else a process pool on every core. Dask's executor is a ``concurrent.futures``
    one, so every function here runs on it unchanged."""
    if scheduler is None and workers is None:
        with ProcessPoolExecutor(max_workers=os.cpu_count()) as ex:
            yield ex
        return
    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError as exc:
        raise ConfigError('scheduler', 'a Dask cluster needs dask.distributed: pip install '
                                       '"pam_control[dask]"') from exc
    if scheduler is not None:
        with Client(scheduler) as client:
            yield client.get_executor()
        return
    if workers < 1:
        raise ConfigError('workers', f'needs at least 1 worker, got {workers}')
    # silence_logs: a closing LocalCluster's workers may log a heartbeat to the scheduler that
    # has just closed as an ERROR with a traceback (dask/distributed#9032, #7192); a task's
    # own error still reaches the caller through its future
    with dask.config.set({'distributed.nanny.pre-spawn-environ': _worker_environ()}), \
            LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                         dashboard_address=None, silence_logs=logging.CRITICAL) as cluster, \
            Client(cluster) as client:
        yield client.get_executor()


def _worker_environ() -> dict[str, Any]:
    """What Dask's nannies set in a worker's environment, less ``MALLOC_TRIM_THRESHOLD_``:
    set at all, it turns off glibc's adaptive mmap threshold, and each run's arrays were
    mapped and unmapped afresh: a compiled run took 1.65 times as long (0.26 s for 16 runs
    against 0.155 in a pool worker; the same in a pool worker given the variable). Read after
    ``import distributed``, which fills the defaults in (dask/distributed#8143)."""
    import dask
    env = dict(dask.config.get('distributed.nanny.pre-spawn-environ', {}) or {})
    env.pop('MALLOC_TRIM_THRESHOLD_', None)
    return env


def pid_from_normalised(Kp: float, inv_Ti: float, Td: float, b0: float) -> PIDConfig:
    """PID gains from the b0-normalised ones (see the module docstring)."""
    return PIDConfig(kp=Kp / b0, ki=Kp * inv_Ti / b0, kd=Kp * Td / b0)


def tune_pid(scenario: str, executor: Executor | None = None, workers: int | None = None,
             budget: int = PID_BUDGET, seed: int = PID_SEED
             ) -> tuple[PIDConfig, dict[str, Any]]:
    """The PID of the comparison, tuned on one scenario by pam-tune's search
    (:func:`pam_control.tune.tune`) with this module's cost (module docstring).

    Returns:
        The best gains and a record of the search: normalised gains, RMS, runs.

    Raises:
        ConfigError: no candidate kept the scenario bounded within the noise budget.
    """
    from pam_control import tune        # pam_control.tune builds on this module's runs
    sc = load_scenario(scenario)
    b0 = resolve_b0(sc)
    allowed = NOISE_BUDGET * sc.plant.u_M

    def noise(v: dict[str, float]) -> float:      # the budget's excess, relative
        p = pid_from_normalised(v['Kp'], v['inv_Ti'], v['Td'], b0)
        return math.hypot(p.kp * SIGMA_X1, p.kd * SIGMA_X2) / allowed - 1.0

    knobs = (tune.Knob('Kp', PID_KP_LOW, allowed * b0 / SIGMA_X1),   # Td = 0 at the top
             tune.Knob('inv_Ti', *PID_INV_TI), tune.Knob('Td', *PID_TD))
    pr, x0 = tune.problem(scenario, controller='pid', n_draws=1, tv_weight=0.0, knobs=knobs,
                          max_saturation=math.inf, constraint=noise)
    res = tune.tune(pr, x0, budget, seed, executor, workers)
    if res.cost >= tune.INFEASIBLE:
        raise ConfigError('pid', f'no PID of the search keeps {scenario} bounded without a '
                                 'limit cycle within the noise budget')
    v = res.values
    return pid_from_normalised(v['Kp'], v['inv_Ti'], v['Td'], b0), {
        'scenario': scenario, 'b0': b0, **v, 'rms_error': res.cost,
        'runs': res.runs, 'candidates': res.evaluations, 'budget': budget, 'seed': seed}


#: The Monte Carlo's draws: factors of d1, d2, the plant's b0 and u_M, then offsets of x0
#: [rad, rad/s], each uniform in [low, high] (:func:`draw_factors`).
DRAW_COLUMNS: tuple[str, ...] = ('d1', 'd2', 'b0', 'u_M', 'x0_1', 'x0_2')
DRAW_LOW: tuple[float, ...] = (0.5, 0.5, 0.8, 0.7, -0.5, -0.5)
DRAW_HIGH: tuple[float, ...] = (1.5, 1.5, 1.2, 1.3, 0.5, 0.5)


def draw_factors(n: int, seed: int) -> np.ndarray:
    """The n x 6 seeded draws (:data:`DRAW_COLUMNS`), one generator, row by row."""
    rng = np.random.default_rng(seed)
    return np.array([rng.uniform(DRAW_LOW, DRAW_HIGH) for _ in range(n)]).reshape(n, 6)


def draws(sc: Scenario, n: int, seed: int) -> list[tuple[str, ...]]:
    """n seeded parameter draws for a linear-plant scenario, as overrides (module docstring).
    The controller keeps its nominal b0 (and whatever else it was told: saturation.*)."""
    if sc.plant.model != 'linear' or sc.plant.linear is None:
        raise ConfigError('plant.model', 'the Monte Carlo draws perturb the linear model (48)')
    lin = sc.plant.linear
    b0_nominal = resolve_b0(sc)
    out = []
    for f in draw_factors(n, seed).tolist():
        out.append((f'plant.linear.d1={lin.d1 * f[0]!r}', f'plant.linear.d2={lin.d2 * f[1]!r}',
                    f'plant.linear.b0={lin.b0 * f[2]!r}', f'plant.u_M={sc.plant.u_M * f[3]!r}',
                    f'plant.x0=[{sc.plant.x0[0] + f[4]!r}, {sc.plant.x0[1] + f[5]!r}]',
                    f'controller.b0={b0_nominal!r}'))
    return out


@functools.lru_cache(maxsize=16)
def _reference_samples(cfg: Any, n: int, rate: float) -> np.ndarray:
    """y_r, y_r_dot, y_r_ddot at the n + 1 control samples (the same for every draw of a
    sweep: computed once)."""
    ref = make_reference(cfg)
    return np.array([ref(k / rate) for k in range(n + 1)], dtype=float).reshape(-1, 3).T


def feasibility(sc: Scenario) -> dict[str, Any]:
    """What any controller could do on this scenario's true plant, (48) with |u| <= u_M.

    - the initial state: inside the recoverable region shrunk by the disturbance bound
      (``x0_margin`` > 0, :func:`pam_control.core.control.recoverable.margin`);
    - the reference: ``reference_need`` = max over the run's control samples of
      |y_r_ddot - d1 y_r - d2 y_r_dot| + the disturbance bound, at most ``authority`` = b0 u_M
      (the input that holds the plant on y_r against the worst disturbance stays admissible).

    ``verdict``: 'feasible' (both hold), 'infeasible' (one fails: ``why``), 'unknown' (a region
    this module does not compute, or an unbounded disturbance).
    """
    if sc.plant.model != 'linear' or sc.plant.linear is None:
        raise ConfigError('plant.model', 'feasibility is computed for the linear model (48)')
    lin, u_M = sc.plant.linear, sc.plant.u_M
    eta = disturbance_bound(sc.plant.disturbance)
    authority = lin.b0 * u_M
    n = int(round(sc.sim.duration * sc.sim.control_rate))
    y, yd, ydd = _reference_samples(sc.reference, n, sc.sim.control_rate)
    need = max(0.0, float(np.max(np.abs(ydd - lin.d1 * y - lin.d2 * yd)))) + eta
    out: dict[str, Any] = {'reference_need': need, 'authority': authority, 'eta_max': eta}
    if not math.isfinite(eta):
        return {**out, 'region': 'unknown', 'x0_margin': None, 'verdict': 'unknown',
                'why': 'unbounded disturbance (noise)'}
    r = region(lin.d1, lin.d2, lin.b0, u_M, eta)
    m = margin(r, *sc.plant.x0)
    out.update(region=r.kind, x0_margin=m if math.isfinite(m) else None)
    if r.kind == 'unsupported':
        return {**out, 'verdict': 'unknown', 'why': 'two unstable modes: region not computed'}
    why = [w for w, bad in (('x0 outside the recoverable region', not m > 0.0),
                            ('reference needs more than b0 u_M', need > authority)) if bad]
    return {**out, 'verdict': 'infeasible' if why else 'feasible', 'why': '; '.join(why)}


def monte_carlo_feasibility(case: Case, n: int, seed: int) -> list[dict[str, Any]]:
    """:func:`feasibility` of each of the n draws of :func:`monte_carlo`, with its factors."""
    base = load_scenario(case.scenario, list(case.overrides))
    return [{**feasibility(load_scenario(case.scenario, list(case.overrides) + list(d))),
             **dict(zip(DRAW_COLUMNS, f))}
            for d, f in zip(draws(base, n, seed), draw_factors(n, seed).tolist())]


def monte_carlo(case: Case, kinds: Sequence[str], n: int, seed: int,
                pids: dict[str, PIDConfig], executor: Executor | None = None,
                workers: int | None = None, progress: bool | None = None
                ) -> dict[str, list[dict[str, Any]]]:
    """Every controller of ``kinds`` on the same n draws of ``case``; metrics per draw."""
    ds = draws(load_scenario(case.scenario, list(case.overrides)), n, seed)
    tasks = [task_for(case, k, pids.get(case.family), d) for k in kinds for d in ds]
    res = run_all(tasks, executor, workers, progress=progress,
                  desc=f'Monte Carlo {case.label}')
    return {k: res[i * n:(i + 1) * n] for i, k in enumerate(kinds)}


def summarise(runs: list[dict[str, Any]], feas: list[dict[str, Any]] | None = None
              ) -> dict[str, Any]:
    """Share bounded and the RMS error distribution over the bounded draws; with ``feas``
    (:func:`monte_carlo_feasibility`, same draws), the share bounded among the feasible draws
    and among the infeasible ones, each with its count."""
    rms = np.array([m['rms_error'] for m in runs if m['bounded'] and m['rms_error'] is not None])
    q = (lambda p: float(np.percentile(rms, p))) if rms.size else (lambda p: math.nan)
    out: dict[str, Any] = {
        'n': len(runs), 'bounded_share': sum(m['bounded'] for m in runs) / max(len(runs), 1),
        'rms_median': q(50), 'rms_p90': q(90), 'rms_max': q(100)}
    if feas is not None:
        if len(feas) != len(runs):
            raise ValueError(f'{len(feas)} feasibility records for {len(runs)} runs')
        for verdict in ('feasible', 'infeasible', 'unknown'):
            sel = [m['bounded'] for m, f in zip(runs, feas) if f['verdict'] == verdict]
            out[f'{verdict}_n'] = len(sel)
            out[f'bounded_share_{verdict}'] = sum(sel) / len(sel) if sel else math.nan
    return out


def solve_ivp_loop(sc: Scenario, duration: float) -> dict[str, np.ndarray]:
    """The sampled loop of the simulator with ``scipy.integrate.solve_ivp`` (RK45, its default
    tolerances) integrating the plant over each control period under a zero-order hold: the
    naive way to write it, for the speed comparison. Same controller, plant and saturation.

    Returns:
        t, x1, x2 at the samples.
    """
    from scipy.integrate import solve_ivp       # a benchmark-only dependency

    from pam_control.core.control.controller import AdaptiveBacksteppingController
    from pam_control.core.plant.model import make_plant, sat
    from pam_control.core.plant.reference import make_reference
    plant = make_plant(sc.plant)
    ref = make_reference(sc.reference)
    ctrl = AdaptiveBacksteppingController(sc.controller, resolve_b0(sc))
    Tc = 1.0 / sc.sim.control_rate
    n = int(round(duration * sc.sim.control_rate))
    x1, x2 = sc.plant.x0
    u_prev: float | None = None
    out = np.empty((n + 1, 3))
    for k in range(n + 1):
        t = k * Tc
        out[k] = t, x1, x2
        sig = ctrl.step(x1, x2, *ref(t), u_prev, Tc)
        u = sat(sig.v_cmd, plant.u_M)
        sol = solve_ivp(lambda tt, y, u=u: plant.deriv(tt, y[0], y[1], u), (t, t + Tc),
                        (x1, x2))
        x1, x2 = plant.constrain(float(sol.y[0, -1]), float(sol.y[1, -1]))
        u_prev = u
    return {'t': out[:, 0], 'x1': out[:, 1], 'x2': out[:, 2]}


def run_monte_carlo(cases: Sequence[Case], kinds: Sequence[str], n: int, seed: int,
                    pids: dict[str, PIDConfig], executor: Executor | None = None,
                    progress: bool | None = None) -> dict[str, dict[str, Any]]:
    """:func:`monte_carlo` and :func:`monte_carlo_feasibility` of each case, summarised.

    Returns:
        Per case label: 'feasibility' (per draw), 'runs' (per controller, per draw) and
        'summary' (per controller, :func:`summarise` with the feasibility).
    """
    out: dict[str, dict[str, Any]] = {}
    for c in cases:
        feas = monte_carlo_feasibility(c, n, seed)
        runs = monte_carlo(c, kinds, n, seed, pids, executor, progress=progress)
        out[c.label] = {'feasibility': feas, 'runs': runs,
                        'summary': {k: summarise(runs[k], feas) for k in kinds}}
    return out


def monte_carlo_table(results: dict[str, dict[str, Any]]) -> list[str]:
    """Markdown rows of :func:`run_monte_carlo`'s results: bounded among the feasible draws
    and, on their own, among the infeasible ones."""
    def pct(x: float) -> str:
        return '—' if x != x else f'{100 * x:.1f} %'

    def g(x: float) -> str:
        return '—' if x != x else f'{x:.3g}'

    md = ['| case | controller | feasible draws | bounded of feasible | infeasible draws | '
          'bounded of infeasible | bounded of all | RMS median [rad] | RMS p90 |',
          '|---|---|---|---|---|---|---|---|---|']
    for label, r in results.items():
        for k, s in r['summary'].items():
            md.append(f'| {label} | {LABELS[k]} | {s["feasible_n"]} | '
                      f'{pct(s["bounded_share_feasible"])} | {s["infeasible_n"]} | '
                      f'{pct(s["bounded_share_infeasible"])} | {pct(s["bounded_share"])} | '
                      f'{g(s["rms_median"])} | {g(s["rms_p90"])} |')
    return md
