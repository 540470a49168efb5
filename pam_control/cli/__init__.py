"""Console scripts: pam-sim, pam-reproduce, pam-run, pam-report."""

from __future__ import annotations

import functools
import signal
import sys
from collections.abc import Callable


def interruptible(prog: str) -> Callable[[Callable[..., int]], Callable[..., int]]:
    """Ctrl-C (SIGINT) ends a batch command with one line and exit code 130, not a traceback.
    Once the work is done, a late SIGINT no longer interrupts the exit (the outputs are
    written: exit 0)."""
    def wrap(main: Callable[..., int]) -> Callable[..., int]:
        @functools.wraps(main)
        def run(*args: object, **kwargs: object) -> int:
            try:
                code = main(*args, **kwargs)
            except KeyboardInterrupt:
                code = 130
                print(f'{prog}: interrupted', file=sys.stderr)
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            return code
        return run
    return wrap
