"""Speed of the DDS loop: plant_sim, adaptive_controller and reference as separate processes,
or composed in one (``--composed``: the loop executable).

    python benchmarks/bench_loop.py --rate 1000 --duration 60      # wall-clock mode
    python benchmarks/bench_loop.py --lockstep --duration 10        # lockstep real-time factor
    python benchmarks/bench_loop.py --lockstep --composed --duration 20 --scenario case1_sin

Before and after, it records the machine's load and the CPU other processes used meanwhile
(quiet.LoadWatch), prints both, and warns loudly when others used more than 10 % of a core.

Wall mode prints: joint_states published, commands received and lost, JointState-to-command
latency p50/p99 (measured in plant_sim: publish of a sample -> receipt of the command), and the
CPU of each process over the steady part of the run (from /proc, % of one core).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import yaml

from quiet import LoadWatch

from pam_control.cli.run import child_env, node_params, start_node, stop_all


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process [s]."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def run_loop(rate: float = 1000.0, duration: float = 60.0, lockstep: bool = False,
             scenario: str = 'physical_sin', composed: bool = False,
             dds_delivery: bool = False, overrides: list[str] | None = None) -> dict:
    """Run one loop (separate processes, or one composed process, whose nodes deliver to each
    other intra-process unless ``dds_delivery``); its figures as a dict, with the machine's load
    during the run (``machine``)."""
    with LoadWatch() as watch:
        r = _run_loop(rate, duration, lockstep, scenario, composed, dds_delivery,
                      overrides or [])
    r['machine'] = watch.result
    r['machine_line'] = watch.line()
    return r


def _run_loop(rate: float, duration: float, lockstep: bool, scenario: str,
              composed: bool, dds_delivery: bool, overrides: list[str]) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix='pam_bench_'))
    stats = tmp / 'stats.json'
    mode = 'lockstep' if lockstep else 'wall'
    extra = {'plant_sim': {'node.physics_rate': rate, 'node.publish_rate': rate,
                           'node.control_rate': rate, 'node.stats_file': str(stats)}}
    params = tmp / 'params.yaml'
    params.write_text(yaml.safe_dump(node_params(scenario, mode, duration, overrides, extra)))
    env = child_env()
    procs = {}
    c0: dict = {}
    c1: dict = {}
    try:
        if composed:       # one process; its CPU is the loop's, under plant_sim's key
            procs['loop'] = start_node('loop', params, tmp / 'loop.log', env,
                                       args=['--dds-delivery'] if dds_delivery else [])
        else:
            for name in ('adaptive_controller', 'reference', 'plant_sim'):
                procs[name] = start_node(name, params, tmp / f'{name}.log', env)
        main = procs['loop' if composed else 'plant_sim']
        t_start = time.monotonic()
        time.sleep(min(5.0, 0.2 * duration))
        c0 = {n: cpu_seconds(p.pid) for n, p in procs.items()}
        w0 = time.monotonic()
        main.wait(timeout=120 + 3 * duration)
        w1 = time.monotonic()
        wall = w1 - t_start
    finally:
        for n, p in procs.items():
            try:
                c1[n] = cpu_seconds(p.pid)
            except (FileNotFoundError, ProcessLookupError):
                c1[n] = None
        stop_all(procs)
    s = json.loads(stats.read_text())
    cpu = {}
    for n in procs:
        if c1.get(n) is not None:
            cpu[n] = 100 * (c1[n] - c0[n]) / (w1 - w0)
        elif n in ('plant_sim', 'loop'):
            cpu[n] = 100 * s['cpu_fraction']        # its own count (the process has ended)
    return {'mode': mode, 'composed': composed, 'rate': rate, 'duration': duration,
            'scenario': scenario, 'delivery': s.get('delivery', 'dds'),
            'published': s['joint_states_published'], 'received': s['commands_received'],
            'lost': s['commands_lost'], 'ignored': s['ignored_commands'],
            'lockstep_timeouts': s['lockstep_timeouts'], 'p50_ms': s['latency_p50_ms'],
            'p99_ms': s['latency_p99_ms'], 'max_ms': s['latency_max_ms'],
            'command_rate_hz': s['commands_received'] / max(s['sim_time_s'], 1e-9)
            if not lockstep else None,
            'rtf': s['sim_time_s'] / s['loop_wall_s'] if lockstep else None,
            'loop_wall_s': s['loop_wall_s'], 'wall_with_startup_s': wall, 'cpu': cpu}


def main() -> None:
    """Run one loop and print its figures."""
    ap = argparse.ArgumentParser()
    ap.add_argument('--rate', type=float, default=1000.0)
    ap.add_argument('--duration', type=float, default=60.0)
    ap.add_argument('--lockstep', action='store_true')
    ap.add_argument('--scenario', default='physical_sin')
    ap.add_argument('--composed', action='store_true', help='the loop executable: one process')
    ap.add_argument('--dds-delivery', action='store_true',
                    help='composed: its nodes deliver through DDS, not intra-process')
    ap.add_argument('--set', dest='overrides', action='append', default=[], metavar='KEY=VALUE',
                    help='a parameter for every node, as pam-run --set')
    args = ap.parse_args()
    r = run_loop(args.rate, args.duration, args.lockstep, args.scenario, args.composed,
                 args.dds_delivery, args.overrides)
    how = f' composed (delivery {r["delivery"]})' if args.composed else ', separate processes'
    how += ''.join(f', {o}' for o in args.overrides)
    print(f'mode {r["mode"]}{how}, '
          f'{args.rate:g} Hz, {args.duration:g} s simulated, scenario {args.scenario}; machine '
          f'{os.cpu_count()} cores, Python {sys.version.split()[0]}')
    print(f'  {r["machine_line"]}')
    print(f'  joint_states published: {r["published"]}')
    print(f'  commands received: {r["received"]}, lost: {r["lost"]}, '
          f'ignored: {r["ignored"]}, lockstep timeouts: {r["lockstep_timeouts"]}')
    print(f'  JointState -> command latency: p50 {r["p50_ms"]:.3f} ms, '
          f'p99 {r["p99_ms"]:.3f} ms, max {r["max_ms"]:.3f} ms')
    if args.lockstep:
        print(f'  real-time factor: {r["rtf"]:.2f} (sim {args.duration:.2f} s in '
              f'{r["loop_wall_s"]:.2f} s of loop; {r["wall_with_startup_s"]:.2f} s with process '
              'start-up and discovery)')
    for n, c in r['cpu'].items():
        print(f'  CPU {n}: {c:.1f} % of one core')
    print(f'  CPU total: {sum(r["cpu"].values()):.1f} % of one core')


if __name__ == '__main__':
    main()
