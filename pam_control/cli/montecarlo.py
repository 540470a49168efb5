"""pam-montecarlo: the seeded Monte Carlo of the paper's cases, judged against what any
controller could do (pam_control.compare): for every draw, whether its initial state lies in the
recoverable region of (48) and whether its reference is feasible under |u| <= u_M; per
controller, the share of draws bounded among the feasible ones and, apart, among the infeasible.

    pam-montecarlo --out results/mc                       # 4 paper cases, N = 100, process pool
    pam-montecarlo case1_exp --n 1000 --workers 2 --out /tmp/mc     # a 2-worker Dask LocalCluster
    pam-montecarlo --scheduler tcp://host:8786 --out /tmp/mc        # a running Dask cluster

Writes OUT/montecarlo.json (every draw: factors, feasibility, metrics per controller),
OUT/summary.md (the table) and OUT/fig_montecarlo_<case>.png. A progress bar shows on a
terminal, never in CI.
"""

from __future__ import annotations

import argparse
import json
import math
from collections import Counter
from dataclasses import asdict
from typing import Any

from pam_control import compare
from pam_control.cli import add_out, add_sweep, interruptible

PAPER_CASES = tuple(c.label for c in compare.CASES if c.paper)


def _plain(x: Any) -> Any:
    """JSON without NaN: NaN and inf become null."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    return x


@interruptible('pam-montecarlo')
def main(argv: list[str] | None = None) -> int:
    """Entry point of pam-montecarlo."""
    ap = argparse.ArgumentParser(prog='pam-montecarlo', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('cases', nargs='*', metavar='CASE',
                    help=f'paper cases (default: all four: {", ".join(PAPER_CASES)})')
    ap.add_argument('--n', type=int, default=100, help='draws per case (default 100)')
    ap.add_argument('--seed', type=int, default=2026)
    ap.add_argument('--controllers', default='paper_sign,paper_remedy,no_aux,pid',
                    help='comma-separated, of: ' + ', '.join(compare.CONTROLLERS))
    add_out(ap)
    add_sweep(ap)
    ap.add_argument('--no-plots', action='store_true')
    args = ap.parse_args(argv)
    kinds = [k.strip() for k in args.controllers.split(',') if k.strip()]
    bad = [k for k in kinds if k not in compare.CONTROLLERS]
    if bad or not kinds:
        ap.error(f'--controllers: {", ".join(bad) or "none given"}; expected some of '
                 f'{", ".join(compare.CONTROLLERS)}')
    unknown = [c for c in args.cases if c not in PAPER_CASES]
    if unknown:
        ap.error(f'{", ".join(unknown)}: not a paper case ({", ".join(PAPER_CASES)})')
    if args.n < 1:
        ap.error('--n must be at least 1')
    if args.workers is not None and args.workers < 1:
        ap.error('--workers must be at least 1')
    cases = [c for c in compare.CASES if c.label in (args.cases or PAPER_CASES)]
    with compare.executor(args.scheduler, args.workers) as ex:
        pids = {}
        if 'pid' in kinds:
            for fam in sorted({c.family for c in cases}):
                pids[fam], _ = compare.tune_pid(compare.FAMILY_TUNING[fam], ex)
        res = compare.run_monte_carlo(cases, kinds, args.n, args.seed, pids, ex,
                                      progress=args.progress)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / 'montecarlo.json').write_text(json.dumps(_plain(
        {'n': args.n, 'seed': args.seed, 'controllers': kinds,
         'pid': {f: asdict(p) for f, p in pids.items()},
         'cases': res}), indent=1))
    text = '\n'.join(compare.monte_carlo_table(res)) + '\n'
    (args.out / 'summary.md').write_text(text)
    if not args.no_plots:
        from pam_control.plots import monte_carlo_figure
        for label, r in res.items():
            monte_carlo_figure(label, r['feasibility'], r['runs'],
                               args.out / f'fig_montecarlo_{label}.png')
    print(text, end='')
    paths = Counter(m.get('engine', 'pure') for r in res.values() for runs in r['runs'].values()
                    for m in runs)
    print('engine: ' + ', '.join(f'{n} runs {p}' for p, n in sorted(paths.items()))
          + ('' if 'pure' not in paths else ' (the pure path: a baseline controller object, or '
             'where numba is absent; metrics.json of pam-sim says why)'))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
