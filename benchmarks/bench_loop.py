"""Speed of the DDS loop: plant_sim, adaptive_controller and reference as separate processes.

    python benchmarks/bench_loop.py --rate 1000 --duration 60      # wall-clock mode
    python benchmarks/bench_loop.py --lockstep --duration 10        # lockstep real-time factor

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

from pam_control.cli.run import child_env, node_params, start_node, stop_all


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process [s]."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def main() -> None:
    """Run one loop and print its figures."""
    ap = argparse.ArgumentParser()
    ap.add_argument('--rate', type=float, default=1000.0)
    ap.add_argument('--duration', type=float, default=60.0)
    ap.add_argument('--lockstep', action='store_true')
    ap.add_argument('--scenario', default='physical_sin')
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix='pam_bench_'))
    stats = tmp / 'stats.json'
    mode = 'lockstep' if args.lockstep else 'wall'
    extra = {'plant_sim': {'node.physics_rate': args.rate, 'node.publish_rate': args.rate,
                           'node.control_rate': args.rate, 'node.stats_file': str(stats)}}
    params = tmp / 'params.yaml'
    params.write_text(yaml.safe_dump(node_params(args.scenario, mode, args.duration, [], extra)))
    env = child_env(150 + os.getpid() % 50)
    procs = {}
    try:
        for name in ('adaptive_controller', 'reference', 'plant_sim'):
            procs[name] = start_node(name, params, tmp / f'{name}.log', env)
        t_start = time.monotonic()
        time.sleep(min(5.0, 0.2 * args.duration))
        c0 = {n: cpu_seconds(p.pid) for n, p in procs.items()}
        w0 = time.monotonic()
        procs['plant_sim'].wait(timeout=120 + 3 * args.duration)
        w1 = time.monotonic()
        wall = w1 - t_start
    finally:
        c1 = {}
        for n, p in procs.items():
            try:
                c1[n] = cpu_seconds(p.pid)
            except (FileNotFoundError, ProcessLookupError):
                c1[n] = None
        stop_all(procs)
    s = json.loads(stats.read_text())
    print(f'mode {mode}, {args.rate:g} Hz, {args.duration:g} s simulated, scenario '
          f'{args.scenario}; machine {os.cpu_count()} cores, Python {sys.version.split()[0]}')
    print(f'  joint_states published: {s["joint_states_published"]}')
    print(f'  commands received: {s["commands_received"]}, lost: {s["commands_lost"]}, '
          f'ignored: {s["ignored_commands"]}, lockstep timeouts: {s["lockstep_timeouts"]}')
    print(f'  JointState -> command latency: p50 {s["latency_p50_ms"]:.3f} ms, '
          f'p99 {s["latency_p99_ms"]:.3f} ms, max {s["latency_max_ms"]:.3f} ms')
    if args.lockstep:
        print(f'  real-time factor: {s["sim_time_s"] / s["loop_wall_s"]:.2f} (sim '
              f'{s["sim_time_s"]:.2f} s in {s["loop_wall_s"]:.2f} s of loop; '
              f'{wall:.2f} s with process start-up and discovery)')
    for n in procs:
        if c1.get(n) is not None:
            print(f'  CPU {n}: {100 * (c1[n] - c0[n]) / (w1 - w0):.1f} % of one core')
        elif n == 'plant_sim':
            print(f'  CPU {n}: {100 * s["cpu_fraction"]:.1f} % of one core (its own count)')


if __name__ == '__main__':
    main()
