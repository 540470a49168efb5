"""pam-tune (pam_control.tune): the cost's rules, the draws, a search that finds an optimum
computed here by brute force, its determinism under a seed, and Ctrl-C keeping the best."""

from __future__ import annotations

import math
from concurrent.futures import Executor, Future

import numpy as np
import pytest
import yaml

from pam_control import tune as T
from pam_control.compare import run_all
from pam_control.core.config.scenario import load_scenario, params_file_overrides
from pam_control.core.errors import ConfigError


class Inline(Executor):
    """An executor of one worker that runs each submission at once; ``stop_after``
    submissions, the next one raises KeyboardInterrupt (a Ctrl-C in the middle of a
    generation)."""

    _max_workers = 1

    def __init__(self, stop_after: int | None = None):
        self.calls = 0
        self.stop_after = stop_after

    def submit(self, fn, tasks):
        if self.stop_after is not None and self.calls >= self.stop_after:
            raise KeyboardInterrupt
        self.calls += 1
        f = Future()
        f.set_result(fn(tasks))
        return f


def _metrics(**kw):
    m = {'rms_error': 0.01, 'bounded': True, 'saturation_fraction': 0.0, 'limit_cycle': False,
         'longest_pinned_s': 0.0, 'total_variation_u': 100.0}
    m.update(kw)
    return m


def test_a_run_costs_its_rms_and_roughness_and_an_infeasible_one_costs_more_than_any():
    assert T.run_cost(_metrics(), 20.0, 4e-5) == pytest.approx(0.01 + 4e-5 * 5.0)
    feasible_worst = T.run_cost(_metrics(rms_error=0.9, total_variation_u=1e5), 20.0, 4e-5)
    for bad in (dict(saturation_fraction=0.05), dict(limit_cycle=True),
                dict(longest_pinned_s=T.LATCH_S), dict(bounded=False), dict(rms_error=None),
                dict(rms_error=math.nan)):
        c = T.run_cost(_metrics(**bad), 20.0, 4e-5)
        assert c > T.INFEASIBLE > feasible_worst, bad
    # a joint still for a moment at a reversal under a saturated command has not latched
    assert T.run_cost(_metrics(longest_pinned_s=0.07), 20.0, 0.0) == 0.01
    # compare.tune_pid admits saturation (the paper's cases cannot track without it)
    assert T.run_cost(_metrics(saturation_fraction=0.3), 20.0, 0.0, math.inf) == 0.01
    # among infeasible ones, the smaller error ranks first (the search moves towards it)
    assert T.run_cost(_metrics(limit_cycle=True, rms_error=0.01), 20.0, 0.0) < \
        T.run_cost(_metrics(limit_cycle=True, rms_error=0.02), 20.0, 0.0)
    assert T.statistic([3.0, 1.0, 2.0], 'worst') == 3.0
    # nominal: the first draw's (the nominal plant), unless a draw is infeasible
    assert T.statistic([2.0, 1.0, 3.0], 'nominal') == 2.0
    assert T.statistic([2.0, T.INFEASIBLE + 0.5, 3.0], 'nominal') == T.INFEASIBLE + 0.5
    costs = list(range(1, 21))              # 20 draws: rank ceil(18) = the 18th
    assert T.statistic(costs, 'p90') == 18
    assert T.statistic([5.0], 'p90') == 5.0
    with pytest.raises(ConfigError, match='statistic'):
        T.statistic([1.0], 'mean')


def test_the_draws_start_with_the_nominal_plant_and_perturb_only_what_is_on():
    sc = load_scenario('rig_sin')
    d = T.draws(sc, 5, seed=4, band=0.2, rig_band=0.5)
    assert d[0] == () and len(d) == 5 and d == T.draws(sc, 5, seed=4, band=0.2, rig_band=0.5)
    names = [o.split('=')[0] for o in d[1]]
    assert names[:3] == list(T.MODEL_PARAMS['physical'])
    assert 'plant.valve.tau' in names and 'plant.physical.hysteresis' in names
    for ov in d[1:]:
        kv = {k: float(v) for k, v in (o.split('=') for o in ov)}
        assert 0.8 <= kv['plant.physical.J'] / sc.plant.physical.J <= 1.2
        assert 0.5 <= kv['plant.valve.tau'] / sc.plant.valve.tau <= 1.5
        # friction and breakaway by the same factor: the breakaway stays above
        assert kv['plant.friction.static'] / kv['plant.friction.coulomb'] == pytest.approx(
            sc.plant.friction.static / sc.plant.friction.coulomb)
        load_scenario('rig_sin', list(ov))          # each a valid scenario
    lin = T.draws(load_scenario('case1_sin'), 3, seed=1)
    assert all(o.split('=')[0] in T.MODEL_PARAMS['linear'] for o in lin[1])   # no rig: none
    with pytest.raises(ConfigError, match='band'):
        T.draws(sc, 3, 1, band=1.0)


#: physical_sin for 4 s with white noise on x2: TV(u) grows with c1 (the noise through c1 c2),
#: the error falls: the cost has one interior optimum (c1 about 60, measured)
SMOOTH = ['sim.duration=4.0', 'metrics.t_start=1.0', 'sim.noise_x2=0.05', 'sim.noise_seed=3']
C1 = T.Knob('controller.gains.c1', 1.0, 100.0)


def _problem():
    return T.problem('physical_sin', SMOOTH, n_draws=1, seed=1, tv_weight=1e-4, knobs=[C1])


def test_the_default_knobs_are_those_the_scenario_has():
    def names(sets):
        return [k.name for k in T.default_knobs(load_scenario('rig_sin', sets), 'law')]
    base = ['controller.gains.c1', 'controller.gains.c2', 'controller.robust.boundary_layer',
            'controller.robust.delta_c']
    assert names([]) == base
    assert names(['controller.robust.d_term=sign']) == [base[0], base[1], base[3]]
    # the adaptation's time constants where the start has them (pam-identify writes them)
    assert names(['controller.adaptation.tau_d1=2.0', 'controller.adaptation.tau_d2=2.0']) == \
        base + ['controller.adaptation.tau_d1', 'controller.adaptation.tau_d2']
    assert names(['controller.robust.delta_c=0.0']) == base[:3]     # 0: no log scale
    kal = ['controller.observer.kind=kalman']
    assert names(kal) == base + ['controller.observer.accel_noise']
    assert names(kal + ['controller.observer.disturbance_noise=1000.0']) == base + [
        'controller.observer.accel_noise', 'controller.observer.disturbance_noise']
    # alpha-beta has no disturbance state: its level is no knob there
    assert names(['controller.observer.kind=alpha_beta',
                  'controller.observer.disturbance_noise=1000.0']) == base + [
        'controller.observer.accel_noise']
    k = T.default_knobs(load_scenario('rig_sin', kal + [
        'controller.observer.disturbance_noise=1000.0']), 'law')[-1]
    assert (k.low, k.high) == pytest.approx((100.0, 1e4))
    assert [k.name for k in T.default_knobs(load_scenario('rig_sin'), 'pid')] == [
        'Kp', 'inv_Ti', 'Td']


def test_a_small_budget_finds_the_optimum_a_brute_force_grid_computes():
    pr, x0 = _problem()
    ex = Inline()
    grid = np.linspace(math.log(C1.low), math.log(C1.high), 41)
    costs = [T.run_cost(run_all(pr.tasks(np.array([x])), ex, progress=False)[0],
                        pr.duration, pr.tv_weight) for x in grid]
    k = int(np.argmin(costs))
    assert 0 < k < len(grid) - 1            # interior: not a bound (measured: c1 = 63.1)
    r = T.tune(pr, x0, 40, seed=0, executor=ex)
    # measured: 0.010512 against the grid's 0.010523 (between its points), c1 59.6
    assert r.evaluations == 40 and not r.interrupted
    assert r.cost <= costs[k] * 1.01, (r, costs[k])
    assert abs(math.log(r.values[C1.name]) - grid[k]) < math.log(1.25)
    assert r.cost == min(c for _, c in r.history)
    # what a run reports carries every rule of the cost (a limit cycle was once dropped)
    assert {'limit_cycle', 'longest_pinned_s', 'saturation_fraction', 'bounded',
            'total_variation_u', 'rms_error'} <= set(r.best_runs[0])


def test_a_constraint_keeps_the_search_inside_it_and_its_breakers_run_nothing():
    # the optimum above is c1 = 63; a bound c1 <= 30 (compare.tune_pid's noise budget is one)
    pr, x0 = T.problem('physical_sin', SMOOTH, n_draws=1, seed=1, tv_weight=1e-4, knobs=[C1],
                       constraint=lambda v: v[C1.name] / 30.0 - 1.0)
    r = T.tune(pr, x0, 40, seed=0, executor=Inline())
    kept = [x for x, _ in r.history if not pr.broken(np.array(x))]
    assert 0 < len(kept) < len(r.history) and r.runs == len(kept)
    assert 20.0 < r.values[C1.name] <= 30.0 and r.cost < T.INFEASIBLE, r
    assert all(c > 2 * T.INFEASIBLE for x, c in r.history if pr.broken(np.array(x)))


def test_the_search_is_deterministic_under_its_seed_on_any_executor():
    from concurrent.futures import ProcessPoolExecutor
    pr, x0 = _problem()
    a = T.tune(pr, x0, 20, seed=5, executor=Inline())
    with ProcessPoolExecutor(2) as pool:
        b = T.tune(pr, x0, 20, seed=5, executor=pool)
    assert a.history == b.history and a.values == b.values
    c = T.tune(pr, x0, 20, seed=6, executor=Inline())
    assert c.history != a.history


def test_ctrl_c_stops_the_search_and_keeps_the_best_so_far(tmp_path, monkeypatch):
    pr, x0 = _problem()
    r = T.tune(pr, x0, 40, seed=0, executor=Inline(stop_after=12))
    assert r.interrupted and r.evaluations == 10      # two generations of 5, then Ctrl-C
    assert r.cost == min(c for _, c in r.history) and math.isfinite(r.cost)
    # the command writes it, and says so (exit 130)
    from contextlib import contextmanager

    from pam_control.cli import tune as cli

    @contextmanager
    def interrupting(scheduler=None, workers=None):
        # c1, c2, the boundary layer, delta_c: generations of 20, in submissions of 2
        yield Inline(stop_after=20)
    monkeypatch.setattr(cli.compare, 'executor', interrupting)
    out = tmp_path / 'tuned.yaml'
    sets = [a for s in SMOOTH for a in ('--set', s)]
    rc = cli.main(['physical_sin', *sets, '--draws', '1', '--budget', '80', '--out', str(out),
                   '--no-progress', '--tv-weight', '1e-4'])
    assert rc == 130
    text = out.read_text()
    assert 'INTERRUPTED: the best so far' in text and '40 evaluated in 2 generations' in text
    ov = dict(o.split('=', 1) for o in params_file_overrides(out))
    assert float(ov['controller.gains.c1']) > 0 and 'controller.gains.c2' in ov


def test_pam_tune_writes_a_params_file_the_loop_loads_with_its_header(tmp_path, monkeypatch):
    from contextlib import contextmanager

    from pam_control.cli import tune as cli
    from pam_control.core.sim.simulator import simulate

    @contextmanager
    def inline(scheduler=None, workers=None):
        yield Inline()
    monkeypatch.setattr(cli.compare, 'executor', inline)
    start = tmp_path / 'start.yaml'
    start.write_text(yaml.safe_dump({'/**/adaptive_controller': {'ros__parameters': {
        'controller.gains.c1': 5.0, 'controller.robust.d_term': 'tanh'}}}))
    out = tmp_path / 'tuned.yaml'
    sets = [a for s in SMOOTH for a in ('--set', s)]
    assert cli.main(['physical_sin', '--params-file', str(start), *sets, '--draws', '2',
                     '--budget', '40', '--seed', '3', '--out', str(out), '--no-progress']) == 0
    text = out.read_text()
    for words in ('tuned by pam-tune for physical_sin', 'where each of 2 draws is feasible',
                  'budget 40 candidates, 40 evaluated', 'seed 3', 'controller.gains.c1 in'):
        assert words in text, text
    ov = params_file_overrides(out)
    kv = dict(o.split('=', 1) for o in ov)
    assert kv['controller.robust.d_term'] == 'tanh'          # the start's, kept
    assert set(kv) >= {'controller.gains.c1', 'controller.gains.c2',
                       'controller.robust.boundary_layer'}
    assert 'controller.observer.accel_noise' not in kv       # the observer is off here
    assert not any(o.startswith(('sim.', 'metrics.')) for o in ov)   # the node's only
    assert 'tuned with --set sim.duration=4.0' in text
    # the file alone, on the nominal plant, gives the header's figures: the runs had its values
    m = simulate(load_scenario('physical_sin', SMOOTH + ov)).metrics
    assert f'RMS {m["rms_error"]:.5g} rad, TV(u) {m["total_variation_u"]:.5g} V' in text
    # the PID, the same budget and cost: its gains under pid
    pid = tmp_path / 'pid.yaml'
    assert cli.main(['physical_sin', *sets, '--controller', 'pid', '--draws', '1',
                     '--budget', '30', '--out', str(pid), '--no-progress']) == 0
    g = yaml.safe_load(pid.read_text())['pid']
    assert g['kp'] > 0 and g['ki'] > 0 and g['kd'] > 0


def test_bad_input_is_refused_with_a_clear_message(capsys):
    from pam_control.cli import tune as cli
    with pytest.raises(SystemExit):
        cli.main(['physical_sin', '--budget', '0', '--out', 'x.yaml'])
    assert '--budget must be at least 1' in capsys.readouterr().err
    assert cli.main(['physical_sin', '--budget', '5', '--out', 'x.yaml']) == 2
    assert 'needs at least two generations' in capsys.readouterr().err
    assert cli.main(['no_such_scenario', '--out', 'x.yaml']) == 2
    assert cli.main(['physical_sin', '--knob', 'controller.gains.nope=1:2', '--out',
                     'x.yaml']) == 2
    assert 'no such parameter' in capsys.readouterr().err
    assert cli.main(['physical_sin', '--knob', 'controller.robust.d_term=1:2', '--out',
                     'x.yaml']) == 2
    assert 'is not a number' in capsys.readouterr().err


@pytest.mark.slow
def test_the_chain_excite_identify_tune_closes_the_loop_on_rig_sin(tmp_path, monkeypatch):
    # excite -> pam-identify (its observer on: the encoder's counts) -> pam-tune on the
    # nominal plant (one draw: the start is in the first generation, so the tuned cost is at
    # most the identified file's) -> the closed loop on the tuned file alone
    import subprocess
    import sys
    from contextlib import contextmanager

    from pam_control.cli import tune as cli
    from pam_control.core.sim.simulator import simulate
    ex, ident, tuned = tmp_path / 'excite', tmp_path / 'identified.yaml', tmp_path / 'tuned.yaml'
    for args in (['pam_control.cli.sim', 'rig_sin', '--excite', '--no-plots', '--out', str(ex)],
                 ['pam_control.cli.identify', str(ex), '--valve', '--friction', '--hysteresis',
                  '--out', str(ident)]):
        r = subprocess.run([sys.executable, '-m', *args], capture_output=True, text=True,
                           timeout=600)
        assert r.returncode == 0, r.stderr
    assert 'pam-identify: observer kalman' in r.stdout

    @contextmanager
    def inline(scheduler=None, workers=None):
        yield Inline()
    monkeypatch.setattr(cli.compare, 'executor', inline)
    assert cli.main(['rig_sin', '--params-file', str(ident), '--draws', '1', '--budget', '80',
                     '--out', str(tuned), '--no-progress']) == 0

    # pam-identify's spread (its refits) wrote the bands, and pam-tune drew from them
    assert 'pam_tune' in yaml.safe_load(ident.read_text())
    assert 'band from the params file, rig_band from the params file' in tuned.read_text()

    def cost(path):
        m = simulate(load_scenario('rig_sin', params_file_overrides(path))).metrics
        return T.run_cost(m, 20.0, 4e-5), m
    c_id, m_id = cost(ident)
    c_tu, m_tu = cost(tuned)
    # measured 2026-12-25: identified 0.0041 rad, TV(u) 200 V; tuned at this budget below it
    # (the whole default search, 400 x 8 draws: 0.0022 rad at 315 V, docs/tuning.md)
    assert c_tu <= c_id + 1e-12, (m_tu, m_id)
    assert m_tu['rms_error'] <= 0.01 and not m_tu['limit_cycle'], m_tu
    assert m_tu['saturation_fraction'] < 0.05 and not m_tu['longest_pinned_s'], m_tu
