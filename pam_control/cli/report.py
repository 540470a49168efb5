"""pam-report: turn a bag of the loop into the figures and metrics.json that pam-sim writes.

    pam-report bags/run1 --out results/run1_report

The same code as pam-sim (core.sim.metrics.compute_metrics, plots.write_figures), the same keys.
The metric settings (t_start, settle_band) and the parameters come from the scenario stored in
the bag's custom_data by pam-run --record; --scenario or --set override them.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pam_control.cli import add_out, add_set, interruptible
from pam_control.bag_io import BagError, describe, loop_series, read_bag, recorded_span
from pam_control.cli.sim import write_outputs
from pam_control.core.errors import ConfigError
from pam_control.core.control.latch import longest_pinned
from pam_control.core.sim.metrics import compute_metrics
from pam_control.core.config.scenario import load_scenario, params_file_overrides
from pam_control.core.sim.simulator import resolved_parameters


@interruptible('pam-report')
def main(argv: list[str] | None = None) -> int:
    """Entry point of pam-report."""
    ap = argparse.ArgumentParser(prog='pam-report', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('bag', type=Path)
    add_out(ap)
    ap.add_argument('--scenario', help='scenario for metric settings and parameters '
                                       '(default: the one stored in the bag)')
    add_set(ap, "a metric setting or parameter, after the bag's own (repeatable)")
    ap.add_argument('--format', choices=('csv', 'npz'), default='csv')
    ap.add_argument('--no-plots', action='store_true')
    args = ap.parse_args(argv)
    try:
        info, messages = read_bag(args.bag)
        data = loop_series(messages)
        name = args.scenario or info.custom_data.get('scenario', 'case1_sin')
        # the run's params files (pam-run --params-file, e.g. an identified controller) come
        # before its --set overrides, as in the run; a file that is gone is skipped
        files = [f for f in json.loads(info.custom_data.get('params_files', '[]'))
                 if Path(f).exists()]
        overrides = ([o for f in files for o in params_file_overrides(f)]
                     + json.loads(info.custom_data.get('overrides', '[]')) + args.overrides)
        sc = load_scenario(name, [o for o in overrides if o.split('.')[0] in
                                  ('plant', 'controller', 'reference', 'metrics', 'sim')])
    except (BagError, ConfigError) as exc:
        print(f'pam-report: {exc}', file=sys.stderr)
        return 2
    if info.recovered:
        print(f'pam-report: warning: {info.recovered}', file=sys.stderr)
    first, last = recorded_span(data)
    if last == 0:
        print('pam-report: the bag has no step with both joint_states and the reference '
              'recorded: nothing to report', file=sys.stderr)
        return 2
    if (first, last) != (0, len(data['t'])):
        t0 = data['t'][0]
        print(f'pam-report: warning: the joint states or the reference were recorded from '
              f'{data["t"][first] - t0:.3f} s to {data["t"][last - 1] - t0:.3f} s of the '
              f"controller's steps only (a recorder that matched them late): the report "
              f'covers that span, {first + len(data["t"]) - last} steps left out',
              file=sys.stderr)
        data = {k: v[first:last] for k, v in data.items()}
    t = data['t'] - data['t'][0]
    data['t'] = t
    m = compute_metrics(t, data['e'], data['u_applied'], data['v_cmd'],
                        t_start=sc.metrics.t_start, settle_band=sc.metrics.settle_band)
    # the end-stop latch of core.control.latch, as the offline simulator reports it
    m['longest_pinned_s'] = longest_pinned(t, data['x2'], data['e'], data['v_cmd'],
                                           data['u_applied'], sc.controller.v_limit)
    m['parameters'] = resolved_parameters(sc)
    m['bag'] = {'path': str(args.bag), 'topics': info.counts, 'recovered': info.recovered}
    write_outputs(data, m, args.out, args.format, not args.no_plots, title=f'{sc.name} (bag)')
    print(describe(info))
    rms = 'n/a' if m['rms_error'] is None else f'{m["rms_error"]:.4g}'
    print(f'pam-report: {len(t)} steps; rms_error(t >= {sc.metrics.t_start:g} s) = {rms} rad; '
          f'outputs in {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
