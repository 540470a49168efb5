"""How late does this machine wake a process that sleeps 1 ms at a time? No ROS, nothing else.

    python benchmarks/bench_wakeup.py [--duration 40]

A 1 kHz loop with best-effort QoS, keep last 5, loses samples whenever a reader is held off for
more than 5 ms; this measures how often the machine alone does that (a VM's host can deschedule
a virtual CPU for tens of milliseconds). Prints the wake-ups, the late ones (more than 5 ms
after the previous one) and the worst ten.
"""

from __future__ import annotations

import argparse
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--duration', type=float, default=40.0)
    args = ap.parse_args()
    end = time.monotonic() + args.duration
    late: list[float] = []
    n = 0
    prev = time.monotonic()
    while time.monotonic() < end:
        time.sleep(0.001)
        now = time.monotonic()
        if now - prev > 0.006:
            late.append(now - prev)
        prev = now
        n += 1
    worst = ', '.join(f'{1e3 * d:.1f}' for d in sorted(late)[-10:])
    print(f'{n} wake-ups of a 1 ms sleep in {args.duration:g} s; {len(late)} came more than 5 ms '
          f'late (worst, ms: {worst or "none"})')


if __name__ == '__main__':
    main()
