"""Speed of the core: one controller step, and 20 s of closed loop at 1 kHz (one RK4 substep) on
the pure path and on the compiled one (numba, pam_control[fast]), in steps a second on one
core; and what the compiled path's first run costs (a fresh process, an empty cache).

    python benchmarks/bench_core.py

Prints the best of several repeats (the least disturbed by other load on the machine).
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import tempfile
import time
import timeit

from pam_control.core.control.controller import AdaptiveBacksteppingController, ControllerConfig
from pam_control.core.config.scenario import load_scenario
from pam_control.core.sim import compiled, sweep
from pam_control.core.sim.simulator import simulate


def bench_step(n: int = 200_000, repeat: int = 7) -> float:
    """Microseconds per controller step (plain floats, steady state)."""
    c = AdaptiveBacksteppingController(ControllerConfig(), 2.0)
    c.step(0.5, 0.1, 0.0, 1.0, 0.0, None, 1e-3)
    step = c.step
    t = timeit.repeat(lambda: step(0.5, 0.1, 0.01, 0.99, -0.01, 0.3, 1e-3), number=n,
                      repeat=repeat)
    return min(t) / n * 1e6


def bench_loop(name: str = 'case1_sin', repeat: int = 5, engine: str = 'pure') -> float:
    """Seconds for 20 s of closed loop at 1 kHz with one RK4 substep."""
    sc = load_scenario(name, ['sim.duration=20.0', 'sim.control_rate=1000.0', 'sim.substeps=1'])
    simulate(sc, engine=engine)         # the compiled path: compiled (or loaded) before
    best = float('inf')
    for _ in range(repeat):
        t0 = time.perf_counter()
        simulate(sc, engine=engine)
        best = min(best, time.perf_counter() - t0)
    return best


def bench_rows(name: str, repeat: int = 5) -> float:
    """Seconds of the compiled simulation alone (sweep.simulate_series: its arguments, the loop,
    its rows) for 20 s at 1 kHz, without the metrics simulate() adds."""
    sc = load_scenario(name, ['sim.duration=20.0', 'sim.control_rate=1000.0', 'sim.substeps=1'])
    runners = compiled.runners()[0]
    sweep.simulate_series(sc, runners)
    best = float('inf')
    for _ in range(repeat):
        t0 = time.perf_counter()
        sweep.simulate_series(sc, runners)
        best = min(best, time.perf_counter() - t0)
    return best


FIRST = """
import time
t0 = time.perf_counter()
from pam_control.core.config.scenario import load_scenario
from pam_control.core.sim import compiled, sweep
from pam_control.core.sim.simulator import simulate
r = simulate(load_scenario({name!r}, ['sim.duration=0.1']), engine='compiled')
print(time.perf_counter() - t0)
"""


def first_run(name: str, cache: str) -> float:
    """Seconds of a fresh process's first compiled run of 0.1 s of ``name``, with ``cache`` as
    the compiled code's cache (import, compile or load, run)."""
    env = dict(os.environ, PAM_CONTROL_CACHE=cache)
    out = subprocess.run([sys.executable, '-c', FIRST.format(name=name)], env=env, text=True,
                         capture_output=True, check=True).stdout
    return float(out.split()[-1])


def main() -> None:
    """Print the figures."""
    print(f'machine: {platform.processor() or platform.machine()}, Python '
          f'{platform.python_version()}')
    print(f'controller step: {bench_step():.2f} us/call (target <= 2 us)')
    steps = 20001
    for name in ('case1_sin', 'physical_sin', 'rig_sin'):
        pure = bench_loop(name)
        line = (f'{name}: 20 s at 1 kHz, 1 RK4 substep, simulate(): pure {pure:.3f} s '
                f'({steps / pure / 1e6:.3f} M steps/s)')
        if sweep.unsupported(load_scenario(name)) is None and compiled.runners()[0]:
            fast = bench_loop(name, engine='compiled')
            loop = bench_rows(name)
            line += (f'; compiled {fast:.4f} s ({steps / fast / 1e6:.2f} M steps/s), of which '
                     f'the simulation {loop:.4f} s ({steps / loop / 1e6:.2f} M steps/s; the '
                     'rest: the metrics)')
        else:
            line += f'; compiled: not run ({sweep.unsupported(load_scenario(name)) or "no numba"})'
        print(line)
    if compiled.runners()[0]:
        with tempfile.TemporaryDirectory() as tmp:
            cold = first_run('case1_sin', tmp)
            warm = first_run('case1_sin', tmp)
        print(f'compiled path, a fresh process: first run {cold:.2f} s with an empty cache '
              f'(compiles), {warm:.2f} s with it (loads); cache: {compiled.cache_dir()}')


if __name__ == '__main__':
    main()
