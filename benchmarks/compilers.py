"""The sweeps' loop compiled three ways from the same source: numba (what pam_control ships),
Cython in pure-Python mode, and the interpreter, on the same arguments.

    python benchmarks/compilers.py [--scenario NAME]

The kernel functions (pam_control.core.sim.compiled.KERNELS) and the loop's entry points are
gathered, source for source, into one module; Cython compiles it as it is (its annotations: a
``float`` is a C double), numba as pam_control does. Needs Cython (pip install cython) and a C
compiler. Prints each one's steps a second for 20 s at 1 kHz, its build time, and whether its
series equal the full simulator's.
"""

from __future__ import annotations

import argparse
import importlib.util
import inspect
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pam_control.core.config.scenario import load_scenario
from pam_control.core.sim import compiled, sweep
from pam_control.core.sim.simulator import _run_sampled

HEADER = """
from __future__ import annotations
import math
from math import cos, exp, sin, tanh
from typing import Any
import numpy as np
_INF = math.inf
_PLANE = ('plane', 0.0, 0.0, _INF, 0.0)
_UNSUPPORTED = ('unsupported', 0.0, 0.0, _INF, 0.0)
OK, CONTROLLER_NON_FINITE, LEFT_BOUNDS, PLANT_NON_FINITE = 0, 1, 2, 3
Triple = tuple
"""


def module_source() -> str:
    """The kernel functions and the entry points as one module's source."""
    parts = [HEADER]
    for fn in (*compiled.KERNELS, sweep.run_linear, sweep.run_physical):
        parts.append(inspect.getsource(fn))
    parts.append('region_margin = margin\n')
    return '\n\n'.join(parts)


def load(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def timed(entry, sc, repeat: int = 5) -> tuple[float, np.ndarray]:
    """Best seconds of the loop alone (its arguments built apart) and its series."""
    best = float('inf')
    out = None
    for _ in range(repeat):
        _, args = sweep.arguments(sc)
        t0 = time.perf_counter()
        count, _ = entry(*args)
        best = min(best, time.perf_counter() - t0)
        out = args[-1][:, :count]
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--scenario', default='case1_sin')
    a = ap.parse_args()
    sc = load_scenario(a.scenario, ['sim.duration=20.0', 'sim.control_rate=1000.0',
                                    'sim.substeps=1'])
    steps = 20001
    full = np.array(_run_sampled(sc)[0]).T
    pick = 0 if sc.plant.model == 'linear' else 1
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / 'pam_kernels.py'
        src.write_text(module_source())
        rows = []
        t0 = time.perf_counter()
        interp = load(src, 'pam_kernels')
        rows.append(('interpreter', time.perf_counter() - t0,
                     (interp.run_linear, interp.run_physical)[pick]))
        t0 = time.perf_counter()
        entry, how = compiled.runners()
        if entry is not None:
            timed(entry[pick], sc, 1)        # compiles, or loads the cache
            rows.append(('numba (' + how.split('(')[1].split(',')[0] + ')',
                         time.perf_counter() - t0, entry[pick]))
        cy = Path(tmp) / 'pam_kernels_cy.py'
        cy.write_text(module_source())
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, '-m', 'Cython.Build.Cythonize', '-i', '-3', '-q',
                            str(cy)], capture_output=True, text=True, cwd=tmp)
        if r.returncode == 0:
            so = next(Path(tmp).glob('pam_kernels_cy*.so'))
            mod = load(so, 'pam_kernels_cy')
            rows.append(('Cython (pure-Python mode)', time.perf_counter() - t0,
                         (mod.run_linear, mod.run_physical)[pick]))
        else:
            print(f'Cython: not built ({r.stderr.strip().splitlines()[-1:]})')
        print(f'{a.scenario}, 20 s at 1 kHz (the loop alone):')
        for name, build, fn in rows:
            sec, out = timed(fn, sc)
            same = out.shape == full.shape and np.allclose(out, full, rtol=1e-12, atol=1e-12)
            print(f'  {name:28s} {sec:8.4f} s  {steps / sec / 1e6:6.3f} M steps/s  '
                  f'build {build:5.1f} s  equal to the full simulator to 1e-12: {same}')


if __name__ == '__main__':
    main()
