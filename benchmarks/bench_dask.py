"""The same Monte Carlo on the process pool and on a 2-worker Dask LocalCluster: wall time of
each, the overhead ratio, and that both give the same result draw for draw.

    python benchmarks/bench_dask.py [--n 1000] [--case case1_exp] [--controller paper_remedy]

Run it on a quiet machine (benchmarks/quiet.py's check is printed beside the figures).
"""

from __future__ import annotations

import argparse
import time

from quiet import LoadWatch

from pam_control import compare


def compare_executors(n: int, case_label: str, controller: str, seed: int) -> dict:
    """Time the same Monte Carlo on the process pool and on a 2-worker LocalCluster."""
    case = next(c for c in compare.CASES if c.label == case_label)
    out, results = {}, []
    for name, kw in (('process pool, every core', {}),
                     ('Dask LocalCluster, 2 workers', {'workers': 2})):
        with LoadWatch() as watch:
            t0 = time.perf_counter()
            with compare.executor(**kw) as ex:
                t1 = time.perf_counter()
                res = compare.monte_carlo(case, [controller], n, seed, {}, ex, progress=False)
                t2 = time.perf_counter()
            t3 = time.perf_counter()
        results.append(res)
        out[name] = {'start_s': t1 - t0, 'sweep_s': t2 - t1, 'stop_s': t3 - t2,
                     'line': watch.line(), **watch.result}
    sweeps = [v['sweep_s'] for v in out.values()]
    return {'identical': results[0] == results[1], 'executors': out,
            'overhead_ratio': sweeps[1] / sweeps[0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--n', type=int, default=1000)
    ap.add_argument('--case', default='case1_exp')
    ap.add_argument('--controller', default='paper_remedy', choices=compare.CONTROLLERS)
    ap.add_argument('--seed', type=int, default=2026)
    args = ap.parse_args()
    r = compare_executors(args.n, args.case, args.controller, args.seed)
    print(f'N = {args.n} draws of {args.case}, {args.controller}; identical results draw for '
          f'draw: {r["identical"]}')
    print('| executor | start [s] | sweep [s] | stop [s] | runs/s |')
    print('|---|---|---|---|---|')
    for name, v in r['executors'].items():
        print(f'| {name} | {v["start_s"]:.2f} | {v["sweep_s"]:.1f} | {v["stop_s"]:.2f} | '
              f'{args.n / v["sweep_s"]:.1f} |')
    for name, v in r['executors'].items():
        print(f'{name}: {v["line"]}')
    print(f'overhead ratio (Dask sweep / pool sweep): {r["overhead_ratio"]:.3f}')


if __name__ == '__main__':
    main()
