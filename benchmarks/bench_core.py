"""Speed of the core: one controller step, and 20 s of closed loop at 1 kHz (one RK4 substep).

    python benchmarks/bench_core.py

Prints the best of several repeats (the least disturbed by other load on the machine).
"""

from __future__ import annotations

import platform
import time
import timeit

from pam_control.core.control.controller import AdaptiveBacksteppingController, ControllerConfig
from pam_control.core.config.scenario import load_scenario
from pam_control.core.sim.simulator import simulate


def bench_step(n: int = 200_000, repeat: int = 7) -> float:
    """Microseconds per controller step (plain floats, steady state)."""
    c = AdaptiveBacksteppingController(ControllerConfig(), 2.0)
    c.step(0.5, 0.1, 0.0, 1.0, 0.0, None, 1e-3)
    step = c.step
    t = timeit.repeat(lambda: step(0.5, 0.1, 0.01, 0.99, -0.01, 0.3, 1e-3), number=n,
                      repeat=repeat)
    return min(t) / n * 1e6


def bench_loop(name: str = 'case1_sin', repeat: int = 5) -> float:
    """Seconds for 20 s of closed loop at 1 kHz with one RK4 substep."""
    sc = load_scenario(name, ['sim.duration=20.0', 'sim.control_rate=1000.0', 'sim.substeps=1'])
    best = float('inf')
    for _ in range(repeat):
        t0 = time.perf_counter()
        simulate(sc)
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    """Print the figures."""
    print(f'machine: {platform.processor() or platform.machine()}, Python '
          f'{platform.python_version()}')
    print(f'controller step: {bench_step():.2f} us/call (target <= 2 us)')
    for name in ('case1_sin', 'physical_sin'):
        print(f'{name}: 20 s at 1 kHz, 1 RK4 substep: {bench_loop(name):.3f} s '
              f'(target <= 0.2 s)')


if __name__ == '__main__':
    main()
