"""Is the machine quiet? The load and the CPU that other processes used during a benchmark.

A benchmark wraps its measured part in :class:`LoadWatch`. Other processes' CPU is counted from
/proc: every process that is not the benchmark or one of its descendants, its utime + stime at
the end minus at the start (0 for one started meanwhile). Figures taken while others used more
than ``LIMIT`` of a core are marked as taken under load.

Not from ``/proc/stat`` (the machine's busy time minus the benchmark's): it is sampled at the
kernel's ticks, and on this VM, during a 1 kHz loop, it was off by up to 60 % of a core either
way against the scheduler's exact per-task times (``/proc/PID/schedstat``, which the processes'
utime + stime matched; one-off samples with a throwaway script reading /proc): 105-109 % busy
with the loop's processes at 61-65 % and nothing else running, and once 2 % busy with the loop
at 28 %. The earlier version counted that error as other processes' load and marked quiet runs
"under load".
"""

from __future__ import annotations

import os
import time

LIMIT = 0.10       # of one core


def _process_times() -> dict[int, tuple[int, float]]:
    """pid -> (parent pid, utime + stime [s]) of every process, from /proc."""
    hz = os.sysconf('SC_CLK_TCK')
    out = {}
    for name in os.listdir('/proc'):
        if name.isdigit():
            try:
                f = open(f'/proc/{name}/stat').read().rsplit(')', 1)[1].split()
            except OSError:         # gone meanwhile
                continue
            out[int(name)] = (int(f[1]), (int(f[11]) + int(f[12])) / hz)
    return out


def _others(before: dict[int, tuple[int, float]], after: dict[int, tuple[int, float]]) -> float:
    """CPU seconds of the processes that are neither this one nor its descendants."""
    me = os.getpid()

    def ours(pid: int) -> bool:
        seen = 0
        while pid > 1 and seen < 64:
            if pid == me:
                return True
            pid = after.get(pid, before.get(pid, (0, 0.0)))[0]
            seen += 1
        return False
    return sum(t - (before[p][1] if p in before else 0.0)
               for p, (_, t) in after.items() if not ours(p))


def _loadavg() -> float:
    return float(open('/proc/loadavg').read().split()[0])


class LoadWatch:
    """Measure around a benchmark: ``with LoadWatch() as w: ...`` then ``w.result``. Every
    child process must have been waited for before the block ends."""

    def __enter__(self) -> LoadWatch:
        self.load_before = _loadavg()
        self._procs = _process_times()
        self._t = time.monotonic()
        return self

    def __exit__(self, *exc: object) -> None:
        wall = time.monotonic() - self._t
        others = _others(self._procs, _process_times())
        self.result = {'load_before': self.load_before, 'load_after': _loadavg(),
                       'others_cpu_cores': max(0.0, others) / max(wall, 1e-9),
                       'wall_s': wall}
        self.result['under_load'] = self.result['others_cpu_cores'] > LIMIT

    def line(self) -> str:
        """One line for the benchmark's output; loud when others used the CPU."""
        r = self.result
        text = (f'machine: load {r["load_before"]:.2f} before, {r["load_after"]:.2f} after; '
                f'other processes used {100 * r["others_cpu_cores"]:.1f} % of a core')
        if r['under_load']:
            text += (f'\n*** WARNING: taken UNDER LOAD (others > {100 * LIMIT:.0f} % of a core): '
                     'these figures do not measure the package; rerun on a quiet machine ***')
        return text
