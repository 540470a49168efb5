"""The recorder keeping pace with the 1 kHz loop: lost messages, CPU, bag growth.

    python benchmarks/bench_recorder.py --duration 60

Starts recorder, adaptive_controller and reference, then (3 s later, once discovered) plant_sim
in wall mode at 1 kHz, told to wait for its two joint_states subscribers before its first
sample; records every loop topic to MCAP. Prints, per topic, what plant_sim and
the controller published against what the bag holds, the recorder's CPU over the steady part,
and the bag's size per minute.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import yaml

from pam_control.bag_io import read_bag
from pam_control.cli.run import child_env, node_params, start_node, stop_all

from bench_loop import cpu_seconds  # noqa: I001  (benchmarks/ is the working directory)


def run_recorder(duration: float = 60.0, storage: str = 'mcap') -> dict:
    """Record the 1 kHz wall loop; what was published, what the bag holds, CPU, size."""
    tmp = Path(tempfile.mkdtemp(prefix='pam_rec_'))
    stats = tmp / 'stats.json'
    # the plant waits for its two subscribers (controller, recorder), so that every sample it
    # publishes can be counted against the bag
    extra = {'plant_sim': {'node.stats_file': str(stats), 'node.wall_wait_subscribers': 2},
             'recorder': {'output': str(tmp / 'bag'), 'storage': storage}}
    params = tmp / 'params.yaml'
    params.write_text(yaml.safe_dump(node_params('physical_sin', 'wall', duration, [], extra)))
    env = child_env(150 + os.getpid() % 50)
    procs = {}
    try:
        for name in ('recorder', 'adaptive_controller', 'reference'):
            procs[name] = start_node(name, params, tmp / f'{name}.log', env)
        time.sleep(3.0)
        procs['plant_sim'] = start_node('plant_sim', params, tmp / 'plant_sim.log', env)
        time.sleep(min(5.0, 0.2 * duration))
        c0, w0 = cpu_seconds(procs['recorder'].pid), time.monotonic()
        procs['plant_sim'].wait(timeout=120 + 3 * duration)
        c1, w1 = cpu_seconds(procs['recorder'].pid), time.monotonic()
        rec = procs.pop('recorder')
        stop_all(procs)
        time.sleep(0.5)
        stop_all({'recorder': rec}, grace=30.0)
    finally:
        stop_all(procs)
    s = json.loads(stats.read_text())
    info, _ = read_bag(tmp / 'bag')
    size = sum(f.stat().st_size for f in (tmp / 'bag').iterdir())
    return {'duration': duration, 'storage': storage, 'counts': dict(info.counts),
            'published': s['joint_states_published'], 'commands': s['commands_received'],
            'missing_joint_states': s['joint_states_published']
            - info.count('joint_states'),
            'messages_per_s': sum(info.counts.values()) / duration,
            'cpu': 100 * (c1 - c0) / (w1 - w0), 'mb': size / 1e6,
            'mb_per_min': size / 1e6 / (duration / 60)}


def main() -> None:
    """Run and print."""
    ap = argparse.ArgumentParser()
    ap.add_argument('--duration', type=float, default=60.0)
    ap.add_argument('--storage', default='mcap', choices=('mcap', 'sqlite3'))
    args = ap.parse_args()
    r = run_recorder(args.duration, args.storage)
    print(f'recorder, {args.storage}, wall loop at 1 kHz for {args.duration:g} s')
    print(f'  plant published {r["published"]} joint_states and valve_applied; '
          f'controller sent {r["commands"]} commands')
    for t in sorted(r['counts']):
        print(f'  bag {t}: {r["counts"][t]}')
    print(f'  joint_states not in the bag: {r["missing_joint_states"]} of {r["published"]}')
    print(f'  recorder CPU: {r["cpu"]:.1f} % of one core, {r["messages_per_s"]:.0f} messages/s')
    print(f'  bag size: {r["mb"]:.1f} MB, {r["mb_per_min"]:.1f} MB/min')


if __name__ == '__main__':
    main()
