"""The paper's law tuned against the PID tuned (docs/baselines.md): pam-tune's search, the same
budget, draws and cost for both, on every scenario; the paper's gains as they ship beside them.

    python benchmarks/tuned_vs_tuned.py [--budget N] [--draws N] [--statistic S] [--only NAME ...]

For each scenario it tunes the law (pam_control.tune, its default knobs from the scenario's
gains) and the PID (Kp, 1/Ti, Td, b0-normalised), then runs each tuned controller and the
shipped law on the nominal plant and prints one row: RMS (t >= metrics.t_start), TV(u),
saturation and a limit cycle for each, the tuned cost, and who wins on RMS by how much where both
are feasible on the nominal plant (bounded, no limit cycle, saturated < 5 %). The cost is RMS +
4e-5 TV(u)/s, infeasible at >= 5 % saturation, a limit cycle or a latch, taken over the draws
by pam-tune's statistic (default: the nominal plant's where every draw is feasible;
docs/tuning.md).
"""

from __future__ import annotations

import argparse
import time

#: the scenarios of the table: the paper's, the physical joints, the rig and each effect alone
ALONE = {'lag': 'plant.valve.tau=0', 'delay': 'plant.valve.delay=0',
         'deadband': 'plant.valve.deadband=0', 'hysteresis': 'plant.physical.hysteresis=0',
         'coulomb': 'plant.friction.coulomb=0', 'static': 'plant.friction.static=0',
         'encoder': 'plant.sensor.counts_per_rev=0'}
EFFECTS = {'valve lag': ('lag',), 'valve delay': ('delay',), 'deadband': ('deadband',),
           'hysteresis': ('hysteresis',), 'friction': ('coulomb', 'static'),
           'encoder': ('encoder',)}
SCENARIOS: dict[str, tuple[str, list[str]]] = {
    **{n: (n, []) for n in ('case1_sin', 'case1_exp', 'case2_sin', 'case2_exp', 'physical_sin',
                            'physical_step', 'dmsp10_sin', 'dmsp10_step', 'rig_sin',
                            'rig_step')},
    **{f'rig_sin, {e} alone': ('rig_sin', [v for k, v in ALONE.items() if k not in keep])
       for e, keep in EFFECTS.items()},
}


def _cell(m: dict) -> str:
    lc = ' **cycle**' if m.get('limit_cycle') else ''
    if not m.get('bounded'):
        return f'unbounded{lc} | | '
    return (f'{m["rms_error"]:.4f} | {m["total_variation_u"]:.0f} | '
            f'{100 * m["saturation_fraction"]:.1f} %{lc}')


def _cost(c: float) -> str:
    """The tuned cost (the statistic's over the draws): infeasible ones as such."""
    from pam_control import tune as T
    return f'{c:.4f}' if c < T.INFEASIBLE else f'infeasible ({c - T.INFEASIBLE:.3g})'


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--budget', type=int, default=200)
    ap.add_argument('--draws', type=int, default=4)
    ap.add_argument('--seed', type=int, default=1)
    ap.add_argument('--only', nargs='*', default=None)
    from pam_control import compare
    from pam_control import tune as T
    from pam_control.compare import run_all
    ap.add_argument('--statistic', choices=T.STATISTICS, default=T.DEFAULT_STATISTIC)
    a = ap.parse_args()
    print(f'pam-tune, budget {a.budget} candidates, {a.draws} draws, seed {a.seed}, statistic '
          f'{a.statistic}\n')
    print('| scenario | shipped law: RMS [rad] | TV(u) [V] | sat. | law tuned: RMS | TV(u) | '
          'sat. | cost | PID tuned: RMS | TV(u) | sat. | cost | on RMS |')
    print('|---|---|---|---|---|---|---|---|---|---|---|---|---|')
    t0 = time.monotonic()
    with compare.executor() as ex:
        for label, (name, sets) in SCENARIOS.items():
            if a.only and not any(label.startswith(o) for o in a.only):
                continue
            res, cost = {}, {}
            for kind in ('law', 'pid'):
                pr, x0 = T.problem(name, sets, kind, a.draws, a.seed, stat=a.statistic)
                r = T.tune(pr, x0, a.budget, a.seed, ex)
                res[kind], cost[kind] = r.best_runs[0], _cost(r.cost)
            shipped = run_all([(name, tuple(sets), None)], ex, progress=False)[0]
            law, pid = res['law'], res['pid']

            def ok(m: dict) -> bool:
                return bool(m.get('bounded')) and not m.get('limit_cycle') \
                    and m['saturation_fraction'] < T.MAX_SATURATION
            if ok(law) and ok(pid):
                a_, b_ = law['rms_error'], pid['rms_error']
                if min(a_, b_) < 1e-5:             # a step's integral action: exact
                    who = 'law' if a_ < b_ else 'PID'
                    who += ' (its RMS below 1e-5 rad)'
                else:
                    who = f'law {b_ / a_:.2f}x' if b_ >= a_ else f'PID {a_ / b_:.2f}x'
            else:
                who = 'law' if ok(law) else ('PID' if ok(pid) else 'neither')
                who += ' (the other infeasible on the nominal plant)'
            print(f'| {label} | {_cell(shipped)} | {_cell(law)} | {cost["law"]} | '
                  f'{_cell(pid)} | {cost["pid"]} | {who} |', flush=True)
    print(f'\n{time.monotonic() - t0:.0f} s')


if __name__ == '__main__':
    main()
