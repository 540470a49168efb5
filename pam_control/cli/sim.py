"""pam-sim: run a scenario offline and write its series, figures and metrics.

    pam-sim case1_sin --out results/case1_sin
    pam-sim my_scenario.yaml --set controller.robust.d_term=tanh --out results/smooth
    pam-sim --list
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from pam_control.cli import interruptible
from pam_control.core.errors import ConfigError
from pam_control.core.scenario import (VARIANTS, load_scenario, scenario_names,
                                       variant_overrides)
from pam_control.core.simulator import simulate


def write_outputs(data: dict[str, np.ndarray], metrics: dict[str, Any], out: Path,
                  fmt: str = 'csv', plots: bool = True, title: str = '') -> list[Path]:
    """Write the series (CSV or NPZ), metrics.json and the figures of a run into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    names = list(data)
    files = []
    if fmt == 'npz':
        path = out / 'timeseries.npz'
        np.savez_compressed(path, **data)
    else:
        path = out / 'timeseries.csv'
        arr = np.column_stack([data[n] for n in names]) if names else np.empty((0, 0))
        np.savetxt(path, arr, delimiter=',', header=','.join(names), comments='', fmt='%.10g')
    files.append(path)
    mpath = out / 'metrics.json'
    mpath.write_text(json.dumps(metrics, indent=2, sort_keys=False) + '\n')
    files.append(mpath)
    if plots and len(data.get('t', ())) > 1:
        from pam_control.plots import write_figures
        files += write_figures(data, out, title)
    return files


@interruptible('pam-sim')
def main(argv: list[str] | None = None) -> int:
    """Entry point of pam-sim."""
    ap = argparse.ArgumentParser(prog='pam-sim', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('scenario', nargs='?', help='scenario name or YAML file')
    ap.add_argument('--set', dest='overrides', action='append', default=[], metavar='KEY=VALUE',
                    help='override a parameter, e.g. controller.gains.c1=2.0 (repeatable)')
    ap.add_argument('--variant', action='append', default=[], choices=sorted(VARIANTS),
                    help='a named reading of the paper, applied before --set: ' + '; '.join(
                        f'{k}: {v[0]}' for k, v in VARIANTS.items()))
    ap.add_argument('--out', type=Path, help='output directory')
    ap.add_argument('--format', choices=('csv', 'npz'), default='csv')
    ap.add_argument('--no-plots', action='store_true', help='skip the PNG figures')
    ap.add_argument('--list', action='store_true', help='list the shipped scenarios')
    args = ap.parse_args(argv)
    if args.list:
        for name in scenario_names():
            print(f'{name:16s} {load_scenario(name).description}')
        return 0
    if args.scenario is None or args.out is None:
        ap.error('a scenario and --out are required (or --list)')
    try:
        sc = load_scenario(args.scenario, variant_overrides(args.variant) + args.overrides)
    except ConfigError as exc:
        print(f'pam-sim: configuration error: {exc}', file=sys.stderr)
        return 2
    res = simulate(sc)
    write_outputs(res.data, res.metrics, args.out, args.format, not args.no_plots, title=sc.name)
    m = res.metrics
    state = ('bounded' if m['bounded']
             else f'DIVERGED at t = {m["t_unbounded"]:.3f} s ({m["reason"]})')
    rms = 'n/a' if m['rms_error'] is None else f'{m["rms_error"]:.4g}'
    print(f'{sc.name}: {state}; rms_error(t >= {sc.metrics.t_start:g} s) = {rms} rad; '
          f'saturation {100 * m["saturation_fraction"]:.1f} %; outputs in {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
