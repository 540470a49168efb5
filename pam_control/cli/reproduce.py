"""pam-reproduce: run the paper's Section V cases and the physical joint, write every run's
outputs under --out, and print (and save) the Markdown table of their metrics.

    pam-reproduce --out results/paper
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from pam_control.cli import add_out, add_set, interruptible
from pam_control.cli.sim import write_outputs
from pam_control.core.config.scenario import (VARIANTS, load_scenario, scenario_names,
                                              variant_overrides)
from pam_control.core.sim.simulator import simulate


def _fmt(x: Any, spec: str = '.3g') -> str:
    return 'n/a' if x is None else format(x, spec)


def table(rows: list[tuple[str, dict[str, Any]]]) -> str:
    """Markdown table of the headline metrics."""
    out = ['| scenario | bounded | rms e (t >= 10 s) [rad] | max abs e [rad] | settling [s] '
           '| saturated | TV(u) [V] |',
           '|---|---|---|---|---|---|---|']
    for name, m in rows:
        bounded = 'yes' if m['bounded'] else f'**no**, left bounds at t = {m["t_unbounded"]:.2f} s'
        out.append(f'| {name} | {bounded} | {_fmt(m["rms_error"])} | '
                   f'{_fmt(m["max_abs_error"])} | {_fmt(m["settling_time"], ".2f")} | '
                   f'{100 * m["saturation_fraction"]:.1f} % | {m["total_variation_u"]:.3g} |')
    return '\n'.join(out) + '\n'


@interruptible('pam-reproduce')
def main(argv: list[str] | None = None) -> int:
    """Entry point of pam-reproduce."""
    ap = argparse.ArgumentParser(prog='pam-reproduce', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_out(ap)
    add_set(ap, 'override applied to every scenario')
    ap.add_argument('--variant', action='append', default=[], choices=sorted(VARIANTS),
                    help='a named reading of the paper, applied before --set: ' + '; '.join(
                        f'{k}: {v[0]}' for k, v in VARIANTS.items()))
    ap.add_argument('--no-plots', action='store_true')
    ap.add_argument('scenarios', nargs='*', help='default: every shipped scenario')
    args = ap.parse_args(argv)
    rows = []
    for name in args.scenarios or scenario_names():
        res = simulate(load_scenario(name, variant_overrides(args.variant) + args.overrides))
        write_outputs(res.data, res.metrics, args.out / name, plots=not args.no_plots, title=name)
        rows.append((name, res.metrics))
    text = table(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / 'summary.md').write_text(text)
    print(text, end='')
    print(f'outputs in {args.out}/<scenario>/, table in {args.out / "summary.md"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
