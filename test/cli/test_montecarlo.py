"""The Monte Carlo on a process pool and on a Dask LocalCluster, draw for draw, and its CLI."""

import json
import os
import subprocess
import sys
from concurrent.futures import Executor, Future

import pytest

from pam_control import compare

SHORT = compare.Case('case1_exp, 3 s', 'case1_exp', ('sim.duration=3.0', 'metrics.t_start=1.0'),
                     paper=True)
KINDS = ('paper_sign', 'paper_remedy')


def test_dask_local_cluster_equals_the_process_pool_draw_for_draw():
    # the Monte Carlo, and pam-tune's search (the same executors: pam-tune --scheduler/--workers)
    pytest.importorskip('distributed')
    from pam_control import tune as T
    pr, x0 = T.problem('physical_sin', ['sim.duration=3.0', 'metrics.t_start=1.0'], n_draws=2,
                       knobs=[T.Knob('controller.gains.c1', 1.0, 100.0)])
    with compare.executor() as ex:
        pool = compare.run_monte_carlo([SHORT], KINDS, 6, 11, {}, ex, progress=False)
        tuned_pool = T.tune(pr, x0, 10, seed=5, executor=ex)
    with compare.executor(workers=2) as ex:
        assert type(ex).__module__.startswith('distributed')
        dask = compare.run_monte_carlo([SHORT], KINDS, 6, 11, {}, ex, progress=False)
        tuned_dask = T.tune(pr, x0, 10, seed=5, executor=ex)
        # the workers run without Dask's MALLOC_TRIM_THRESHOLD_ (1.65x the time of a run)
        env = ex._client.run(lambda: os.environ.get('MALLOC_TRIM_THRESHOLD_'))
        assert len(env) == 2 and set(env.values()) == {None}, env
    assert dask == pool
    assert tuned_dask.history == tuned_pool.history and tuned_dask.values == tuned_pool.values
    assert len(tuned_pool.history) == 10
    runs = pool[SHORT.label]['runs']
    assert all(len(runs[k]) == 6 for k in KINDS)
    # the draws differ from each other (a sweep that ran one draw six times would pass above)
    assert len({r['rms_error'] for r in runs['paper_remedy']}) > 1


class Inline(Executor):
    """An executor of one worker that runs each submission at once, and counts them."""

    _max_workers = 1

    def __init__(self):
        self.sizes = []

    def submit(self, fn, tasks):
        self.sizes.append(len(tasks))
        f = Future()
        f.set_result(fn(tasks))
        return f


def test_runs_are_submitted_in_batches_and_come_back_in_order(monkeypatch):
    # one submission a run while there are few (8 a worker at most), then up to 16 a submission
    monkeypatch.setattr(compare, 'run_task', lambda t: {'task': t})
    for n, sizes in ((8, [1] * 8), (17, [2] * 8 + [1]), (1000, [16] * 62 + [8]), (0, [])):
        ex = Inline()
        tasks = [('case1_sin', (f'sim.duration={i}',), None) for i in range(n)]
        assert compare.run_all(tasks, ex, progress=False) == [{'task': t} for t in tasks]
        assert ex.sizes == sizes, (n, ex.sizes)
    assert compare.batch_size(1000, 2) == 16 and compare.batch_size(100, 2) == 6


def run_cli(*args, env=None):
    return subprocess.run([sys.executable, '-m', 'pam_control.cli.montecarlo', *args],
                          capture_output=True, text=True, timeout=600, env=env)


def test_cli_writes_table_json_and_figure_and_is_quiet_in_ci(tmp_path):
    import os
    env = {**os.environ, 'CI': 'true'}
    r = run_cli('case1_exp', '--n', '4', '--controllers', 'paper_sign,paper_remedy',
                '--out', str(tmp_path), env=env)
    assert r.returncode == 0, r.stderr
    assert 'bounded of feasible' in r.stdout and 'paper + remedy' in r.stdout
    assert 'run/s' not in r.stderr and '%|' not in r.stderr        # no progress bar in CI
    data = json.loads((tmp_path / 'montecarlo.json').read_text())
    case = data['cases']['case1_exp']
    assert len(case['feasibility']) == 4 and set(case['runs']) == set(KINDS)
    assert (tmp_path / 'fig_montecarlo_case1_exp.png').stat().st_size > 10_000
    r = run_cli('case1_exp', '--n', '2', '--controllers', 'paper_remedy', '--progress',
                '--no-plots', '--out', str(tmp_path / 'p'), env=env)
    assert r.returncode == 0 and 'run' in r.stderr and '%' in r.stderr, r.stderr


@pytest.mark.parametrize('args,message', [
    (['--controllers', 'paper,pid'], 'paper'),
    (['case3_sin'], 'not a paper case'),
    (['--n', '0'], '--n'),
    (['--workers', '0'], '--workers'),
])
def test_cli_refuses_bad_arguments(tmp_path, args, message):
    r = run_cli(*args, '--out', str(tmp_path))
    assert r.returncode == 2 and message in r.stderr and 'Traceback' not in r.stderr, r.stderr


def test_a_seeded_subset_on_the_compiled_path_equals_the_pure_path(monkeypatch):
    # the sweep's own tasks, run here: compiled where numba is, then the pure path asked for
    case = compare.Case('case1_sin, 8 s', 'case1_sin', ('sim.duration=8.0', 'metrics.t_start=2.0'),
                        paper=True)
    from pam_control.core.config.scenario import load_scenario
    ds = compare.draws(load_scenario(case.scenario, list(case.overrides)), 8, 5)
    tasks = [compare.task_for(case, k, None, d) for k in ('paper_sign', 'no_aux') for d in ds]
    fast = [compare.run_task(t) for t in tasks]
    monkeypatch.setenv('PAM_CONTROL_ENGINE', 'pure')
    pure = [compare.run_task(t) for t in tasks]
    assert {r['engine'] for r in pure} == {'pure'}
    try:
        import numba  # noqa: F401
        assert {r['engine'] for r in fast} == {'compiled'}
    except ImportError:
        pass
    for a, b in zip(fast, pure):
        assert a.keys() == b.keys()
        for k in compare.METRIC_KEYS:
            if isinstance(a[k], float) and isinstance(b[k], float):
                assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-12), (k, a[k], b[k])
            else:
                assert a[k] == b[k], k
    assert len({r['rms_error'] for r in pure}) > 4      # the draws differ
