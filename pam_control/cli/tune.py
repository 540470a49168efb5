"""pam-tune: the controller's gains tuned for a scenario, or for a rig from its identified
params file, over draws of its uncertainty (pam_control.tune says how), into a params file that
every node and CLI loads.

    pam-tune rig_sin --params-file identified.yaml --out tuned.yaml
    pam-sim rig_sin --params-file tuned.yaml --out results/tuned      (or pam-run, ros2 launch)
    pam-tune rig_sin --params-file identified.yaml --controller pid --out pid.yaml

The cost of a candidate: the worst (or 90th-percentile) over its draws of the RMS error over
t >= metrics.t_start plus --tv-weight times TV(u) per second; a draw that saturates 5 % of the
time or more, holds a limit cycle, latches or leaves its bounds makes it infeasible. Ctrl-C
stops the search and writes the best candidate so far (exit 130).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import yaml

from pam_control import compare
from pam_control import tune as T
from pam_control.cli import add_params_file, add_set, add_sweep, interruptible
from pam_control.core.config.scenario import load_scenario, params_file_overrides


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='pam-tune', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('scenario', help='scenario name or YAML file: the plant tuned for')
    add_params_file(ap, "the controller's starting parameters (what pam-identify writes); "
                        'the tuned file holds them with the tuned gains')
    add_set(ap)
    ap.add_argument('--out', type=Path, required=True, help='the params file to write')
    ap.add_argument('--controller', choices=('law', 'pid'), default='law',
                    help="law: the paper's (default); pid: the PID baseline, the same cost, "
                         'draws and budget')
    ap.add_argument('--budget', type=int, default=400,
                    help='candidates evaluated, at most (default 400)')
    ap.add_argument('--draws', type=int, default=8,
                    help='plants each candidate runs on: the nominal and draws (default 8)')
    ap.add_argument('--band', type=float, default=None,
                    help="the model's parameters each times U(1 - band, 1 + band) (default: "
                         "the params file's, from pam-identify's spread; else 0.2)")
    ap.add_argument('--rig-band', type=float, default=None,
                    help="the rig's effects' sizes each times U(1 - b, 1 + b) (default: the "
                         "params file's; else 0.5)")
    ap.add_argument('--statistic', choices=T.STATISTICS, default=T.DEFAULT_STATISTIC,
                    help="over the draws: nominal (default: the nominal plant's cost where "
                         'every draw is feasible, else the worst), worst, or p90')
    ap.add_argument('--tv-weight', type=float, default=4e-5,
                    help="rad per (V/s) of TV(u): the weight of the command's roughness "
                         '(default 4e-5: 25 V/s costs 1 mrad)')
    ap.add_argument('--knob', action='append', default=[], metavar='NAME=LOW:HIGH',
                    help='search this parameter too (or instead of the default bounds), in '
                         'log scale, e.g. controller.adaptation.tau_d1=0.2:20 (repeatable); '
                         'default: c1, c2, the boundary layer (tanh, psi_sgn) and the '
                         "observer's accel_noise (when on), 0.2-5x / 0.1-10x the start")
    ap.add_argument('--seed', type=int, default=1, help="the search's and the draws' seed")
    add_sweep(ap)
    return ap


def _header(a: argparse.Namespace, pr: T.Problem, r: T.Result, budget: int,
            nominal: dict[str, Any]) -> list[str]:
    knobs = ', '.join(f'{k.name} in [{k.low:.4g}, {k.high:.4g}]' for k in pr.knobs)
    files = ' + '.join(str(f) for f in a.params_files) or 'its own parameters'
    other = [o for o in a.overrides if not o.startswith('controller.')]
    return [
        f'{"the PID" if pr.controller == "pid" else "adaptive_controller"} tuned by pam-tune '
        f'for {a.scenario} from {files}',
        f'on {time.strftime("%Y-%m-%d %H:%M:%S")}; how: pam_control/tune.py, docs/tuning.md.',
        (f"cost: the nominal plant's RMS(e, t >= t_start) + {pr.tv_weight:g} TV(u)/s, "
         f'where each of {len(pr.plant_draws)} draws is feasible'
         if pr.statistic == 'nominal' else
         f'cost: the {pr.statistic} over {len(pr.plant_draws)} draws of RMS(e, t >= t_start) + '
         f'{pr.tv_weight:g} TV(u)/s') + '; infeasible: saturated >= 5 %, a limit cycle, a latch, '
        'unbounded',
        f'best cost {r.cost:.6g}'
        + (f'; on the nominal plant RMS {nominal["rms_error"]:.5g} rad, TV(u) '
           f'{nominal["total_variation_u"]:.5g} V, saturated '
           f'{100 * nominal["saturation_fraction"]:.1f} %' if nominal else ''),
        f'budget {budget} candidates, {r.evaluations} evaluated in {r.generations} '
        f'generations' + (' (INTERRUPTED: the best so far)' if r.interrupted else '')
        + f'; seed {a.seed}',
        f"draws: the model x U(1 -+ {a.band:g}), the rig's effects x U(1 -+ {a.rig_band:g}), "
        f'seed {a.seed} ({a.bands_from}); knobs: {knobs}',
        *([f'tuned with --set {" ".join(other)}'] if other else []),
    ]


def write(path: Path, pr: T.Problem, values: dict[str, float], base: list[str],
          header: list[str]) -> None:
    """The tuned file: the law's, the starting parameters with the tuned ones (a ROS params
    file); the PID's, its PIDConfig under ``pid``."""
    if pr.controller == 'pid':
        from pam_control.compare import pid_from_normalised
        pid = pid_from_normalised(values['Kp'], values['inv_Ti'], values['Td'], pr.b0)
        body = yaml.safe_dump({'pid': asdict(pid)}, sort_keys=False)
    else:
        params: dict[str, Any] = {}
        for o in base:
            k, _, v = o.partition('=')
            if k.startswith('controller.'):     # the node's; the plant's and sim's: header
                params[k] = yaml.safe_load(v)
        params.update(values)           # as the runs had them (tune.Problem.values)
        body = yaml.safe_dump({'/**/adaptive_controller': {'ros__parameters': params}},
                              sort_keys=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(''.join(f'# {h}\n' for h in header) + body)


#: the draws' bands without a params file that gives them
DEFAULT_BANDS = {'band': 0.2, 'rig_band': 0.5}


def _bands(a: argparse.Namespace) -> str:
    """--band and --rig-band where not given: a params file's pam_tune section (pam-identify's
    spread), else :data:`DEFAULT_BANDS`. Returns where they came from."""
    given: dict[str, float] = {}
    for f in a.params_files:
        for o in params_file_overrides(f, node='pam_tune'):
            k, _, v = o.partition('=')
            if k in DEFAULT_BANDS:
                given[k] = float(v)
    src = []
    for k, default in DEFAULT_BANDS.items():
        if getattr(a, k) is None:
            setattr(a, k, given.get(k, default))
            src.append(f'{k} {"from the params file" if k in given else "default"}')
        else:
            src.append(f'{k} given')
    return ', '.join(src)


@interruptible('pam-tune')
def main(argv: list[str] | None = None) -> int:
    """Entry point of pam-tune."""
    ap = _parser()
    a = ap.parse_args(argv)
    for name in ('budget', 'draws'):
        if getattr(a, name) < 1:
            ap.error(f'--{name} must be at least 1')
    if a.workers is not None and a.workers < 1:
        ap.error('--workers must be at least 1')
    if not (a.tv_weight >= 0.0 and math.isfinite(a.tv_weight)):
        ap.error('--tv-weight must be finite and >= 0')
    base = [o for f in a.params_files for o in params_file_overrides(f)
            if o.startswith('controller.')]
    a.bands_from = _bands(a)
    knobs = None
    if a.knob:
        extra = []
        for spec in a.knob:
            name, _, rng = spec.partition('=')
            lo, _, hi = rng.partition(':')
            try:
                extra.append(T.Knob(name.strip(), float(lo), float(hi)))
            except ValueError:
                ap.error(f'--knob {spec!r}: expected NAME=LOW:HIGH')
        names = {k.name for k in extra}
        default = T.default_knobs(load_scenario(a.scenario, base + a.overrides), a.controller)
        knobs = [k for k in default if k.name not in names] + extra
    pr, x0 = T.problem(a.scenario, base + a.overrides, a.controller, a.draws, a.seed, a.band,
                       a.rig_band, a.tv_weight, a.statistic, knobs)
    bar = None
    if compare.show_progress(a.progress):
        from tqdm import tqdm
        bar = tqdm(desc='pam-tune', unit='gen')      # its total: the first generation's

    def progress(g: int, n: int, best: float) -> None:
        if bar is not None:
            bar.total = n
            bar.set_postfix_str(f'best {best:.5g}')
            bar.update(1)
    t0 = time.monotonic()
    with compare.executor(a.scheduler, a.workers) as ex:
        r = T.tune(pr, x0, a.budget, a.seed, ex, progress=progress)
    if bar is not None:
        bar.close()
    if not r.evaluations:
        print('pam-tune: interrupted before a candidate was scored: nothing written',
              file=sys.stderr)
        return 130
    nominal = r.best_runs[0] if r.best_runs else {}
    write(a.out, pr, r.values, base + a.overrides, _header(a, pr, r, a.budget, nominal))
    for h in _header(a, pr, r, a.budget, nominal)[2:]:
        print(h)
    print('tuned: ' + ', '.join(f'{k} = {v:.4g}' for k, v in r.values.items()))
    print(f'pam-tune: wrote {a.out} ({time.monotonic() - t0:.0f} s)')
    if r.interrupted:
        print('pam-tune: interrupted: the file holds the best candidate so far',
              file=sys.stderr)
        return 130
    return 0


if __name__ == '__main__':
    sys.exit(main())
