"""Instructions per control step, counted by callgrind: deterministic where wall-clock speed on a
shared machine is not (it moves 2-3x with the load). Compares two builds exactly.

    python benchmarks/instructions.py [--tree PATH] [--scenario NAME]

Needs valgrind (Debian: apt-get install valgrind). One process under callgrind dumps its counters
at os.getppid() markers around simulate(0.5 s) and simulate(2.5 s) of ``--scenario`` at 1 kHz
(one RK4 substep), with the garbage collector off; the difference over 2000 steps is the cost of
one offline step. The same for 1000 and 5000 controller steps (bench_core's call). ``--tree``: the
source tree to import pam_control from (default: this checkout), e.g. a ``git worktree`` of
another commit.
"""

from __future__ import annotations

import argparse
import glob
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = """
import gc, os, sys
sys.path.insert(0, {tree!r})
from pam_control.core.control.controller import AdaptiveBacksteppingController, ControllerConfig
from pam_control.core.config.scenario import load_scenario
from pam_control.core.sim.simulator import simulate
s = [load_scenario({name!r}, ['sim.duration=%s' % d, 'sim.control_rate=1000.0',
                              'sim.substeps=1']) for d in (0.5, 2.5)]
c = AdaptiveBacksteppingController(ControllerConfig(), 2.0)
c.step(0.5, 0.1, 0.0, 1.0, 0.0, None, 1e-3)
def steps(n):
    for _ in range(n):
        c.step(0.5, 0.1, 0.01, 0.99, -0.01, 0.3, 1e-3)
simulate(s[0]); simulate(s[1]); steps(1000)
gc.collect(); gc.disable()
os.getppid(); simulate(s[0]); os.getppid(); simulate(s[1]); os.getppid()
steps(1000); os.getppid(); steps(5000); os.getppid()
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--tree', default=str(Path(__file__).resolve().parent.parent))
    ap.add_argument('--scenario', default='case1_sin')
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        out = os.path.join(d, 'cg.out.%p')
        r = subprocess.run(['valgrind', '--tool=callgrind', '--trace-children=yes',
                            '--dump-before=os_getppid', f'--callgrind-out-file={out}',
                            sys.executable, '-c', CHILD.format(tree=a.tree, name=a.scenario)],
                           cwd=d, capture_output=True, text=True,
                           env={**os.environ, 'PYTHONHASHSEED': '0'})
        if r.returncode != 0:
            print(r.stderr[-2000:], file=sys.stderr)
            return 1
        parts: dict[int, int] = {}
        for f in glob.glob(os.path.join(d, 'cg.out.*')):
            txt = Path(f).read_text()
            part = re.search(r'^part:\s+(\d+)', txt, re.M)
            total = re.search(r'^summary:\s+(\d+)', txt, re.M)
            if part and total:
                parts[int(part.group(1))] = int(total.group(1))
    # parts: 2 = simulate(0.5), 3 = simulate(2.5), 4 = 1000 steps, 5 = 5000 steps
    sim = (parts[3] - parts[2]) / 2000
    step = (parts[5] - parts[4]) / 4000
    print(f'tree {a.tree}: {a.scenario} offline, {sim:.0f} instructions per 1 ms step; '
          f'controller step (default configuration) {step:.0f}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
