"""pam-check-driver against the reference drivers and against drivers that each break one rule:
how often each verdict comes, and the figures the thresholds are set from (docs/protocol.md).

    python benchmarks/check_driver.py                       # 20 runs of each driver, ~25 min
    python benchmarks/check_driver.py --runs 5 --busy       # with one core kept busy
    python benchmarks/check_driver.py --drivers plant_sim,valve_driver

Each run starts the driver afresh on a domain of its own, runs ``pam-check-driver
--max-voltage 0.5 --settle 10`` with the default thresholds, and stops it. The drivers:

- ``plant_sim`` (case1_sin, 1 kHz) and ``valve_driver`` with ``pam-fake-device`` (rig_step, 1 kHz):
  the reference drivers, which must pass;
- ``no_age_check`` (plant_sim with ``node.max_command_age`` 10 s), ``slow_watchdog``
  (plant_sim with ``node.watchdog_timeout`` 2 s, over the checker's 1 s), ``no_applied``
  (test/helpers/broken_driver.py with the age and order checks and a watchdog, and no
  valve_applied) and ``broken`` (the same fixture with none of them): each must fail, naming
  the checks in ``EXPECT``.

``--busy``: a process spins on one core for the whole run (the issue's "one core kept busy").
Prints, per driver, the count of each verdict and whether each run failed exactly the expected
checks; then, over the reference drivers' runs, p50/p99/max across runs of each check's figure
against its limit.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

from quiet import LoadWatch

from pam_control.cli.run import TEST_DOMAINS, child_env, start_node, stop_all

ROOT = Path(__file__).resolve().parents[1]
BROKEN = ROOT / 'test' / 'helpers' / 'broken_driver.py'
#: the checks each driver must fail (a SKIP, not judged for a failed one, is listed apart)
EXPECT = {
    'plant_sim': set(), 'valve_driver': set(),
    'no_age_check': {'old command'},
    'slow_watchdog': {'watchdog'},
    'no_applied': {'applied'},
    'broken': {'applied'},
}


def start(driver: str, tmp: Path, env: dict[str, str]) -> dict[str, subprocess.Popen]:
    """The driver's processes, started (and given a moment to come up)."""
    plant = {'scenario': 'case1_sin'}
    if driver == 'no_age_check':
        plant['node.max_command_age'] = 10.0     # the range's top: 50 times the checker's age
    elif driver == 'slow_watchdog':
        plant['node.watchdog_timeout'] = 2.0
    procs: dict[str, subprocess.Popen] = {}
    if driver in ('no_applied', 'broken'):
        extra = ['--max-age', '0.005', '--watchdog', '0.5'] if driver == 'no_applied' else []
        procs[driver] = subprocess.Popen(
            [sys.executable, str(BROKEN), '--rate', '1000', *extra], stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, env=env, start_new_session=True, text=True)
        procs[driver].stdout.readline()
        return procs
    params = tmp / 'params.yaml'
    if driver == 'valve_driver':
        link = str(tmp / 'valve')
        dev = subprocess.Popen([sys.executable, '-m', 'pam_control.cli.fake_device', 'rig_step',
                                '--link', link], stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True, env=env,
                               start_new_session=True)
        dev.stdout.readline()
        procs['pam-fake-device'] = dev
        params.write_text(yaml.safe_dump({'valve_driver': {'ros__parameters': {
            'scenario': 'rig_step', 'node.port': link}}}))
        procs['valve_driver'] = start_node('valve_driver', params, tmp / 'driver.log', env)
    else:
        params.write_text(yaml.safe_dump({'plant_sim': {'ros__parameters': plant}}))
        procs['plant_sim'] = start_node('plant_sim', params, tmp / 'driver.log', env)
    return procs


def run_once(driver: str, i: int) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix=f'pam_check_{driver}_'))
    env = child_env(TEST_DOMAINS[i % len(TEST_DOMAINS)])
    procs = start(driver, tmp, env)
    try:
        r = subprocess.run([sys.executable, '-m', 'pam_control.cli.check_driver',
                            '--max-voltage', '0.5', '--settle', '10', '--timeout', '60',
                            '--json', str(tmp / 'check.json')], env=env, capture_output=True,
                           text=True, timeout=300)
    finally:
        stop_all(procs)
    try:
        rep = json.loads((tmp / 'check.json').read_text())
    except (OSError, ValueError):
        rep = {'verdict': f'exit {r.returncode}', 'checks': []}
    rep['exit'] = r.returncode
    rep['output'] = r.stdout[-3000:] + r.stderr[-2000:]
    return rep


def figures(rep: dict) -> dict[str, float]:
    """Each check's figure the thresholds judge, from one report."""
    c = {x['name']: x.get('figures', {}) for x in rep['checks']}
    out = {}
    if 'jitter_periods' in c.get('rate', {}):
        out['rate: jitter p99 [periods]'] = c['rate']['jitter_periods']['p99']
    if 'answered_fraction' in c.get('applied', {}):
        out['applied: answered'] = c['applied']['answered_fraction']
    if 'driver_s' in c.get('delay', {}):
        out['delay: driver p99 [periods]'] = (c['delay']['driver_s']['p99']
                                             / c['delay']['period_s'])
    if 'time_s' in c.get('watchdog', {}):
        out['watchdog [s]'] = c['watchdog']['time_s']
    if 'lag_s' in c.get('checker', {}):
        out['checker: lag p99 [ms]'] = 1e3 * c['checker']['lag_s']['p99']
    return out


def spread(xs: list[float]) -> str:
    d = sorted(xs)
    return (f'p50 {d[len(d) // 2]:.3f}, p99 {d[min(len(d) - 1, int(0.99 * len(d)))]:.3f}, '
            f'min {d[0]:.3f}, max {d[-1]:.3f}')


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--runs', type=int, default=20)
    ap.add_argument('--drivers', default=','.join(EXPECT))
    ap.add_argument('--busy', action='store_true', help='keep one core busy throughout')
    ap.add_argument('--json', type=Path, help='write every report here')
    args = ap.parse_args()
    drivers = args.drivers.split(',')
    # SIGTERM ends it as Ctrl-C does: through the finally that stops the busy process and the
    # drivers (a killed run left its spinner behind, and the next run measured two busy cores)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    busy = (subprocess.Popen([sys.executable, '-c', 'while True: pass'])
            if args.busy else None)
    reports: dict[str, list[dict]] = {d: [] for d in drivers}
    try:
        with LoadWatch() as watch:
            for d in drivers:
                for i in range(args.runs):
                    rep = run_once(d, i)
                    reports[d].append(rep)
                    failed = {c['name'] for c in rep['checks'] if c['verdict'] == 'FAIL'}
                    print(f'{d} run {i + 1}: {rep["verdict"]} (exit {rep["exit"]})'
                          + (f'; failed: {", ".join(sorted(failed))}' if failed else ''),
                          flush=True)
                    if rep['verdict'] != ('PASS' if not EXPECT[d] else 'FAIL') or \
                            failed != EXPECT[d]:
                        print(rep['output'], flush=True)
    finally:
        if busy is not None:
            busy.kill()
            busy.wait()
    print(f'\n{watch.line()}')
    print('| driver | runs | PASS | FAIL | INCONCLUSIVE | failed exactly the expected checks |')
    print('|---|---|---|---|---|---|')
    for d, reps in reports.items():
        n = {v: sum(r['verdict'] == v for r in reps) for v in ('PASS', 'FAIL', 'INCONCLUSIVE')}
        exact = sum({c['name'] for c in r['checks'] if c['verdict'] == 'FAIL'} == EXPECT[d]
                    and r['verdict'] == ('PASS' if not EXPECT[d] else 'FAIL') for r in reps)
        print(f'| {d} | {len(reps)} | {n["PASS"]} | {n["FAIL"]} | {n["INCONCLUSIVE"]} | '
              f'{exact} of {len(reps)} |')
    for d in ('plant_sim', 'valve_driver'):
        if not reports.get(d):
            continue
        print(f'\n{d}: each figure across its runs')
        per: dict[str, list[float]] = {}
        for r in reports[d]:
            for k, v in figures(r).items():
                per.setdefault(k, []).append(v)
        for k, xs in per.items():
            print(f'  {k}: {spread(xs)}')
    if args.json:
        args.json.write_text(json.dumps(reports, indent=1, default=str))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
