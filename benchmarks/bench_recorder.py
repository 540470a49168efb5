"""The recorder keeping pace with the 1 kHz loop: lost messages, CPU, bag growth.

    python benchmarks/bench_recorder.py --duration 60

Starts recorder, adaptive_controller and reference, then (3 s later, once discovered) plant_sim
in wall mode at 1 kHz; records every loop topic to MCAP. Prints, per topic, what plant_sim and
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


def main() -> None:
    """Run and print."""
    ap = argparse.ArgumentParser()
    ap.add_argument('--duration', type=float, default=60.0)
    ap.add_argument('--storage', default='mcap', choices=('mcap', 'sqlite3'))
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix='pam_rec_'))
    stats = tmp / 'stats.json'
    extra = {'plant_sim': {'node.stats_file': str(stats)},
             'recorder': {'output': str(tmp / 'bag'), 'storage': args.storage}}
    params = tmp / 'params.yaml'
    params.write_text(yaml.safe_dump(node_params('physical_sin', 'wall', args.duration, [],
                                                 extra)))
    env = child_env(150 + os.getpid() % 50)
    procs = {}
    try:
        for name in ('recorder', 'adaptive_controller', 'reference'):
            procs[name] = start_node(name, params, tmp / f'{name}.log', env)
        time.sleep(3.0)
        procs['plant_sim'] = start_node('plant_sim', params, tmp / 'plant_sim.log', env)
        time.sleep(min(5.0, 0.2 * args.duration))
        c0, w0 = cpu_seconds(procs['recorder'].pid), time.monotonic()
        procs['plant_sim'].wait(timeout=120 + 3 * args.duration)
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
    print(f'recorder, {args.storage}, wall loop at 1 kHz for {args.duration:g} s')
    print(f'  plant published {s["joint_states_published"]} joint_states and valve_applied; '
          f'controller sent {s["commands_received"]} commands')
    for t in sorted(info.counts):
        print(f'  bag {t}: {info.counts[t]}')
    missing = s['joint_states_published'] - info.counts.get('joint_states', 0)
    # wall mode starts at once: some of these may precede discovery; the bag cannot tell
    print(f'  joint_states not in the bag: {missing} of {s["joint_states_published"]}')
    print(f'  recorder CPU: {100 * (c1 - c0) / (w1 - w0):.1f} % of one core')
    print(f'  bag size: {size / 1e6:.1f} MB, {size / 1e6 / (args.duration / 60):.1f} MB/min')


if __name__ == '__main__':
    main()
