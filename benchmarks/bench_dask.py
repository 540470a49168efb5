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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--n', type=int, default=1000)
    ap.add_argument('--case', default='case1_exp')
    ap.add_argument('--controller', default='paper_remedy', choices=compare.CONTROLLERS)
    ap.add_argument('--seed', type=int, default=2026)
    args = ap.parse_args()
    case = next(c for c in compare.CASES if c.label == args.case)
    out = {}
    for name, kw in (('process pool, every core', {}), ('Dask LocalCluster, 2 workers',
                                                         {'workers': 2})):
        with LoadWatch() as watch:
            t0 = time.perf_counter()
            with compare.executor(**kw) as ex:
                t1 = time.perf_counter()
                res = compare.monte_carlo(case, [args.controller], args.n, args.seed, {}, ex,
                                          progress=False)
                t2 = time.perf_counter()
            t3 = time.perf_counter()
        out[name] = (res, t1 - t0, t2 - t1, t3 - t2, watch)
    (pool, *_), (dask, *_) = out.values()
    print(f'N = {args.n} draws of {args.case}, {args.controller}; identical results draw for '
          f'draw: {pool == dask}')
    print('| executor | start [s] | sweep [s] | stop [s] | runs/s |')
    print('|---|---|---|---|---|')
    for name, (_, start, sweep, stop, _w) in out.items():
        print(f'| {name} | {start:.2f} | {sweep:.1f} | {stop:.2f} | {args.n / sweep:.1f} |')
    for name, v in out.items():
        print(f'{name}: {v[4].line()}')
    sweeps = [v[2] for v in out.values()]
    print(f'overhead ratio (Dask sweep / pool sweep): {sweeps[1] / sweeps[0]:.3f}')


if __name__ == '__main__':
    main()
