"""Process-wide signal state, changed only for as long as a command runs, and restored after.

Library code must leave the process as it found it: a CLI main or a node's spin loop called
in-process (a notebook, a test) gives Ctrl-C back afterwards. What a program needs at its very
end, while the interpreter shuts down, is set at interpreter exit (atexit), never before.
"""

from __future__ import annotations

import atexit
import functools
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

#: the exit code of a command whose reader went away (``--help | head``): 128 + SIGPIPE, as a
#: program that the signal ended
EXIT_BROKEN_PIPE = 128 + 13


def pipe_safe(main: Callable[..., int]) -> Callable[..., int]:
    """A command's entry point whose output's reader closed the pipe (``plant_sim --help |
    head -2``) ends quietly with :data:`EXIT_BROKEN_PIPE`, not a BrokenPipeError traceback:
    standard output is pointed at /dev/null first, so the interpreter's last flush of what is
    still buffered cannot raise again (the Python documentation's recipe, signal module)."""
    @functools.wraps(main)
    def run(*args: object, **kwargs: object) -> int:
        try:
            return main(*args, **kwargs)
        except BrokenPipeError:
            return broken_pipe()
    return run


def broken_pipe() -> int:
    """Standard output to /dev/null (its reader is gone); :data:`EXIT_BROKEN_PIPE`."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):       # no real file behind stdout (a test's capture)
        pass
    finally:
        os.close(devnull)
    return EXIT_BROKEN_PIPE


def ignore_sigint_at_exit() -> None:
    """Ignore SIGINT once the interpreter is exiting (from the main thread; idempotent).

    A terminal's Ctrl-C reaches a node together with the one ``ros2 launch`` forwards, and a
    SIGINT that arrives after Python has reset its handlers (late in finalization, while DDS
    tears down) would kill the process with -2 although its work is done. CPython keeps an
    ignored signal ignored through finalization, so a handler set here covers all of it.
    """
    if threading.current_thread() is threading.main_thread():
        # moved to the end of the list each time: exit handlers run last-in first, so this one
        # runs before those registered since (rclpy's), leaving no time for a late SIGINT
        atexit.unregister(_ignore_sigint)
        atexit.register(_ignore_sigint)


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def restore_after(signum: int, previous: Any, grace: float) -> None:
    """Give ``signum`` back its ``previous`` handler, but ignore it for ``grace`` seconds first.

    For a stop that a signal asked for: the same signal again (a second Ctrl-C, the one
    ``ros2 launch`` forwards) belongs to that stop and must not interrupt the shutdown; once the
    grace is over, the first one puts ``previous`` back and is handled by it, so the process
    ends up as it was (Ctrl-C works again in an interpreter that called a node's main).
    """
    deadline = time.monotonic() + grace

    def handler(sig: int, frame: Any) -> None:
        if time.monotonic() < deadline:
            return
        signal.signal(sig, previous)
        if callable(previous):
            previous(sig, frame)
        elif previous == signal.SIG_DFL:
            signal.raise_signal(sig)
    signal.signal(signum, handler)
