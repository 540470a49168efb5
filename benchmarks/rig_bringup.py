"""The bring-up from data on the real rig (docs/rig.md), offline: excite -> pam-identify
--valve --friction --hysteresis -> the closed loop from the identified file alone, on rig_sin
and rig_step, for rig_sin's effects as shipped and with each effect doubled.

    python benchmarks/rig_bringup.py [--only NAME ...] [--keep DIR] [--jobs N]
    python benchmarks/rig_bringup.py --only alone          (each effect alone)

For each rig it prints the identified valve against the true one, then the loop on rig_sin
and rig_step: RMS (t >= 10 s), saturation, TV(u), the oscillation above 2 Hz and whether it
is a limit cycle (core.sim.metrics.oscillation), and the end-stop latch. The alternatives on the
same rig: the shipped gains (the paper's law as rig_sin ships it, tanh); the identified file
without its observer (pam-identify writes one where the position is an encoder's; off: the law
takes the driver's filtered difference of the counts), without the valve lead (pam-identify
--valve-lead 1: c bounded by 1 / (tau + delay) instead), without the hysteresis compensation,
and without the friction compensation; on the rig as shipped and each effect alone also the
paper as printed (sign), the remedy, and a PID tuned on rig_sin as docs/benchmarks.md tunes its
PIDs. A refusal of pam-identify is printed as such: the chain then writes no gains, which is
what it must do for a rig it cannot describe.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

VALVE_ALONE = ['plant.physical.hysteresis=0', 'plant.friction.coulomb=0',
               'plant.friction.static=0', 'plant.valve.deadband=0',
               'plant.sensor.counts_per_rev=0', 'excitation.amplitude=1.0']
RIGS = {
    'rig_sin as shipped': [],
    'valve alone (tau 40 ms, delay 7.5 ms)': VALVE_ALONE,
    'valve alone, doubled (80 ms, 15 ms)': [*VALVE_ALONE, 'plant.valve.tau=0.08',
                                            'plant.valve.delay=0.015'],
    'valve tau doubled (80 ms)': ['plant.valve.tau=0.08'],
    'valve delay doubled (15 ms)': ['plant.valve.delay=0.015'],
    'deadband doubled (0.1 V)': ['plant.valve.deadband=0.1'],
    'hysteresis doubled (14 %)': ['plant.physical.hysteresis=0.14'],
    'friction doubled (0.9 / 1.2 N m)': ['plant.friction.coulomb=0.9',
                                         'plant.friction.static=1.2'],
    'encoder halved (2048 counts)': ['plant.sensor.counts_per_rev=2048'],
    # beyond doubled: where the chain must not write gains that cycle, and refuses at last
    'valve delay x4 (30 ms)': ['plant.valve.delay=0.03'],
    'valve delay x6 (45 ms)': ['plant.valve.delay=0.045'],
    'valve delay beyond the search (80 ms)': ['plant.valve.delay=0.08'],
}
#: each effect alone, at rig.yaml's size, on the default muscle (rig_sin with the others off)
_OFF = {'lag': 'plant.valve.tau=0', 'delay': 'plant.valve.delay=0',
        'deadband': 'plant.valve.deadband=0', 'hysteresis': 'plant.physical.hysteresis=0',
        'coulomb': 'plant.friction.coulomb=0', 'static': 'plant.friction.static=0',
        'encoder': 'plant.sensor.counts_per_rev=0'}


_NO_HYSTERESIS = ['controller.compensation.hysteresis_thresholds=[0.0]',
                  'controller.compensation.hysteresis_weights=[0.0]']


def _alone(*keep: str) -> list[str]:
    return [v for k, v in _OFF.items() if k not in keep]


RIGS.update({
    'alone: valve lag (40 ms)': _alone('lag'),
    'alone: valve delay (7.5 ms)': _alone('delay'),
    'alone: deadband (0.05 V)': _alone('deadband'),
    'alone: hysteresis (7 %)': _alone('hysteresis'),
    'alone: friction (0.45 / 0.6 N m)': _alone('coulomb', 'static'),
    'alone: encoder (4096 counts)': _alone('encoder'),
})


def _cli(module: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', f'pam_control.cli.{module}', *args],
                          capture_output=True, text=True, timeout=1200)


def _sets(sets: list[str]) -> list[str]:
    return [a for s in sets for a in ('--set', s)]


def _loop(scenario: str, out: Path, sets: list[str], params: Path | None) -> dict:
    args = [scenario, '--no-plots', '--out', str(out), *_sets(sets)]
    if params is not None:
        args += ['--params-file', str(params)]
    r = _cli('sim', *args)
    if r.returncode != 0:
        return {'error': (r.stderr or r.stdout).strip().splitlines()[-1]}
    return json.loads((out / 'metrics.json').read_text())


def _pid_loop(scenario: str, pid: object, sets: list[str]) -> dict:
    from pam_control.core.control.baselines import PIDController
    from pam_control.core.config.scenario import load_scenario
    from pam_control.core.sim.simulator import simulate
    return simulate(load_scenario(scenario, sets), PIDController(pid)).metrics


def _row(label: str, m: dict) -> str:
    if 'error' in m:
        return f'| {label} | failed: {m["error"]} ||||||'
    osc = m.get('oscillation_rms')
    osc_text = '—' if osc is None else f'{1e3 * osc:.2f} mrad at {m["oscillation_hz"]:.2g} Hz'
    cycle = '**yes**' if m.get('limit_cycle') else 'no'
    return (f'| {label} | {m["rms_error"]:.4f} | {100 * m["saturation_fraction"]:.1f} % | '
            f'{m["total_variation_u"]:.0f} | {osc_text} | {cycle} | '
            f'{m.get("longest_pinned_s") or 0.0:.1f} s |')


def _section(label: str, sets: list[str], base: Path, pid: object, pid_text: str) -> str:
    """One rig's chain (excite, pam-identify twice, the loops), as the text it prints."""
    out: list[str] = []
    d = base / label.split(' (')[0].replace(' ', '_').replace(',', '').replace(':', '')
    d.mkdir(parents=True, exist_ok=True)
    out.append(f'\n### {label}\n')
    r = _cli('sim', 'rig_sin', '--excite', '--no-plots', '--out', str(d / 'excite'),
             *_sets(sets))
    if r.returncode != 0:
        out.append(f'excitation failed: {r.stderr.strip()}')
        return '\n'.join(out)
    ident = d / 'identified.yaml'
    r = _cli('identify', str(d / 'excite'), '--valve', '--friction', '--hysteresis',
             '--out', str(ident), '--report', str(d / 'report'))
    if r.returncode != 0:
        out.append(f'pam-identify refused (exit {r.returncode}): {r.stderr.strip()}')
        return '\n'.join(out)
    no_lead = d / 'identified_no_lead.yaml'
    _cli('identify', str(d / 'excite'), '--valve', '--friction', '--hysteresis',
         '--valve-lead', '1', '--out', str(no_lead))
    fit = json.loads((d / 'report' / 'fit.json').read_text())['fit']
    fc = 'none' if fit['fc'] is None else f"{fit['fc']:.2f} rad/s^2"
    out.append(f"identified: tau {1e3 * fit['tau']:.1f} ± {1e3 * fit['se']['tau']:.1f} ms, "
               f"delay {1e3 * fit['valve_delay']:.2f} ± {1e3 * fit['se']['valve_delay']:.2f} "
               f"ms, b0 {fit['b0']:.1f}, f_c {fc}, held-out fit "
               f"{fit['validation_fit']:.1f} %\n")
    out.append('| loop | RMS [rad] | saturation | TV(u) [V] | oscillation > 2 Hz | limit cycle '
               '| longest pinned |')
    out.append('|---|---|---|---|---|---|---|')
    for sc in ('rig_sin', 'rig_step'):
        out.append(_row(f'{sc}, identified file', _loop(sc, d / f'{sc}_id', sets, ident)))
        out.append(_row(f"{sc}, identified, no observer (the driver's x2)",
                        _loop(sc, d / f'{sc}_noobs', [*sets, 'controller.observer.kind=none'],
                              ident)))
        out.append(_row(f'{sc}, identified, no valve lead',
                        _loop(sc, d / f'{sc}_nolead', sets, no_lead)))
        out.append(_row(f'{sc}, identified, no hysteresis compensation', _loop(
            sc, d / f'{sc}_nohys', [*sets, *_NO_HYSTERESIS], ident)))
        out.append(_row(f'{sc}, identified, no friction compensation',
                        _loop(sc, d / f'{sc}_nocomp',
                              [*sets, 'controller.compensation.coulomb=0'], ident)))
        out.append(_row(f'{sc}, shipped gains (tanh)',
                        _loop(sc, d / f'{sc}_shipped', sets, None)))
        if not sets or label.startswith('alone'):   # the other controllers, same rig
            out.append(_row(f'{sc}, the paper as printed (sign)', _loop(
                sc, d / f'{sc}_sign', [*sets, 'controller.robust.d_term=sign'], None)))
            out.append(_row(f'{sc}, shipped + remedy', _loop(
                sc, d / f'{sc}_remedy', [*sets, 'controller.saturation.remedy=filter'],
                None)))
            out.append(_row(f'{sc}, PID tuned on rig_sin ({pid_text})',
                            _pid_loop(sc, pid, sets)))
    return '\n'.join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--only', nargs='*', default=None, help='rigs whose label starts so')
    ap.add_argument('--keep', type=Path, default=None, help='keep the runs in this directory')
    ap.add_argument('--jobs', type=int, default=os.cpu_count() or 1,
                    help='rigs run at once, each its own chain of processes (default: one a '
                         'core); the output is printed in order all the same')
    a = ap.parse_args()
    if a.jobs < 1:
        ap.error('--jobs must be at least 1')
    base = a.keep or Path(tempfile.mkdtemp(prefix='rig_bringup_'))
    pid, pid_text = None, ''
    if not a.only or any(('rig_sin as shipped'.startswith(o) or 'alone:'.startswith(o)
                          or o.startswith('alone')) for o in a.only):
        # the PID of docs/benchmarks.md's comparison, tuned the same way (compare.tune_pid:
        # the grid, the refinement and the noise budget) on this rig
        from pam_control.compare import tune_pid
        pid, rec = tune_pid('rig_sin')
        pid_text = f'kp {pid.kp:.3g}, ki {pid.ki:.3g}, kd {pid.kd:.3g}'
        print(f'PID tuned on rig_sin in {rec["runs"]} runs: {pid_text}', flush=True)
    rigs = [(label, sets) for label, sets in RIGS.items()
            if not a.only or any(label.startswith(o) for o in a.only)]
    # threads: each rig's work is its CLI processes (a PID's loop runs in this process)
    with ThreadPoolExecutor(a.jobs) as pool:
        for text in pool.map(lambda r: _section(*r, base, pid, pid_text), rigs):
            print(text, flush=True)
    print(f'\nruns in {base}')


if __name__ == '__main__':
    main()
