"""pam-sim: run a scenario offline and write its series, figures and metrics.

    pam-sim case1_sin --out results/case1_sin
    pam-sim my_scenario.yaml --set controller.robust.d_term=tanh --out results/smooth
    pam-sim --list
    pam-sim dmsp10_sin --excite --out results/excite          (bring-up, offline: then
    pam-identify results/excite --out identified.yaml          pam-identify the run, and
    pam-sim dmsp10_sin --params-file identified.yaml --out results/first    close the loop)
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from pam_control.cli import add_out, add_params_file, add_set, interruptible
from pam_control.core.errors import ConfigError
from pam_control.core.bringup.excitation import Excitation
from pam_control.core.config.scenario import (VARIANTS, limit_warning, load_scenario,
                                              params_file_overrides, scenario_names,
                                              variant_overrides)
from pam_control.core.sim.compiled import excursion_scan
from pam_control.core.sim.simulator import ENGINES, engine_for, simulate


def write_outputs(data: dict[str, np.ndarray], metrics: dict[str, Any], out: Path,
                  fmt: str = 'csv', plots: bool = True, title: str = '') -> list[Path]:
    """Write the series (CSV or NPZ), metrics.json and the figures of a run into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    names = list(data)
    files = []
    if fmt == 'npz':
        path = out / 'timeseries.npz'
        # uncompressed: zlib took 2 of a 202 s run's 2.6 s and saved 17 % (40.4 -> 33.6 MB)
        np.savez(path, **data)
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
    add_set(ap)
    ap.add_argument('--variant', action='append', default=[], choices=sorted(VARIANTS),
                    help='a named reading of the paper, applied before --set: ' + '; '.join(
                        f'{k}: {v[0]}' for k, v in VARIANTS.items()))
    add_out(ap, required=False)
    ap.add_argument('--format', choices=('csv', 'npz'), default='csv')
    ap.add_argument('--no-plots', action='store_true', help='skip the PNG figures')
    ap.add_argument('--list', action='store_true', help='list the shipped scenarios')
    add_params_file(ap, "the controller's parameters from a ROS params file (its "
                         'adaptive_controller or /** section, e.g. what pam-identify writes), '
                         'applied before --set; node.* settings are for the ROS node only')
    ap.add_argument('--excite', action='store_true',
                    help='run the excitation experiment (excitation.*) instead of the '
                         'controller, for sim.duration = excitation.duration unless --set')
    ap.add_argument('--engine', choices=ENGINES, default='auto',
                    help='auto (default): the compiled loop (numba, pam_control[fast]) where it '
                         'runs the scenario, else the full simulator; pure: the full '
                         'simulator; compiled: the compiled loop or an error. The output and '
                         "metrics.json's engine say which ran")
    args = ap.parse_args(argv)
    if args.list:
        for name in scenario_names():
            print(f'{name:16s} {load_scenario(name).description}')
        return 0
    if args.scenario is None or args.out is None:
        ap.error('a scenario and --out are required (or --list)')
    try:
        from_files = [o for f in args.params_files for o in params_file_overrides(f)
                      if o.startswith('controller.')]
        overrides = variant_overrides(args.variant) + from_files + args.overrides
        sc = load_scenario(args.scenario, overrides)
        if args.excite and not any(o.startswith('sim.duration=') for o in args.overrides):
            sc = load_scenario(args.scenario, overrides +
                               [f'sim.duration={sc.excitation.duration}'])
    except ConfigError as exc:
        print(f'pam-sim: configuration error: {exc}', file=sys.stderr)
        return 2
    exc_run = Excitation(sc.excitation) if args.excite else None
    try:
        # a run the compiled path takes scans its reference against the limits compiled too
        compiled_run = engine_for(sc, exc_run, args.engine)[0] is not None
        warn = None if args.excite else limit_warning(
            sc, scan=excursion_scan() if compiled_run else None)
        if warn is not None:
            print(f'pam-sim: warning: {sc.name}: {warn}', file=sys.stderr)
        res = simulate(sc, exc_run, engine=args.engine)
    except ConfigError as exc:
        print(f'pam-sim: configuration error: {exc}', file=sys.stderr)
        return 2
    print(f'{sc.name}: engine {res.metrics["engine"]["path"]}: {res.metrics["engine"]["why"]}')
    write_outputs(res.data, res.metrics, args.out, args.format, not args.no_plots, title=sc.name)
    m = res.metrics
    if exc_run is not None:
        end = (f'stopped at t = {exc_run.t:.3f} s: {exc_run.stopped}' if exc_run.stopped
               else 'complete')
        print(f'{sc.name}: excitation {sc.excitation.form} {end}; max |x1| '
              f'{np.max(np.abs(res.data["x1"])):.3g} rad; outputs in {args.out}')
        return 0
    state = ('bounded' if m['bounded']
             else f'DIVERGED at t = {m["t_unbounded"]:.3f} s ({m["reason"]})')
    rms = 'n/a' if m['rms_error'] is None else f'{m["rms_error"]:.4g}'
    cycle = (f'; LIMIT CYCLE at {m["oscillation_hz"]:.3g} Hz, '
             f'{1e3 * m["oscillation_rms"]:.3g} mrad RMS' if m.get('limit_cycle') else '')
    print(f'{sc.name}: {state}; rms_error(t >= {sc.metrics.t_start:g} s) = {rms} rad; '
          f'saturation {100 * m["saturation_fraction"]:.1f} %{cycle}; outputs in {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
