"""Is the machine quiet? The load and the CPU that other processes used during a benchmark.

A benchmark wraps its measured part in :class:`LoadWatch`; what the processes it started and it
itself used (``getrusage`` of the children it waited for, and of itself) is subtracted from the
CPU the whole machine used (``/proc/stat``), so what remains is everyone else's. Figures taken
while others used more than ``LIMIT`` of a core are marked as taken under load.
"""

from __future__ import annotations

import os
import resource
import time

LIMIT = 0.10       # of one core


def _busy_seconds() -> float:
    """CPU time the whole machine has been busy since boot [s] (all cores, /proc/stat)."""
    fields = [int(x) for x in open('/proc/stat').readline().split()[1:]]
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)       # idle + iowait
    return (sum(fields[:8]) - idle) / os.sysconf('SC_CLK_TCK')


def _ours() -> float:
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def _loadavg() -> float:
    return float(open('/proc/loadavg').read().split()[0])


class LoadWatch:
    """Measure around a benchmark: ``with LoadWatch() as w: ...`` then ``w.result``. Every
    child process must have been waited for before the block ends."""

    def __enter__(self) -> LoadWatch:
        self.load_before = _loadavg()
        self._t, self._busy, self._ours = time.monotonic(), _busy_seconds(), _ours()
        return self

    def __exit__(self, *exc: object) -> None:
        wall = time.monotonic() - self._t
        others = (_busy_seconds() - self._busy) - (_ours() - self._ours)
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
