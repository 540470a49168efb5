"""Console scripts: pam-sim, pam-reproduce, pam-run, pam-report, pam-montecarlo, pam-identify."""

from __future__ import annotations

import _thread
import functools
import sys
import time
from collections.abc import Callable

from pam_control.core.errors import ConfigError
from pam_control.process import ignore_sigint_at_exit


def interruptible(prog: str) -> Callable[[Callable[..., int]], Callable[..., int]]:
    """Ctrl-C (SIGINT) ends a batch command with one line and exit code 130, not a traceback;
    a :class:`ConfigError` from anywhere in it, with one line and exit code 2.
    A Ctrl-C that lands inside a finalizer (a weakref callback of matplotlib, say) is not
    swallowed with an "Exception ignored" report: it is delivered again to the main flow. The
    command leaves the process as it found it (SIGINT handler, unraisable hook): called
    in-process, Ctrl-C works afterwards; a SIGINT during the interpreter's exit is ignored (the
    outputs are written: exit 0), see :func:`pam_control.process.ignore_sigint_at_exit`."""
    def wrap(main: Callable[..., int]) -> Callable[..., int]:
        @functools.wraps(main)
        def run(*args: object, **kwargs: object) -> int:
            hook = sys.unraisablehook
            sys.unraisablehook = _redeliver_interrupt
            ignore_sigint_at_exit()
            try:
                return main(*args, **kwargs)
            except ConfigError as exc:
                # wherever it is raised (an option, a file, a missing optional dependency):
                # one line and exit 2, never a traceback
                print(f'{prog}: configuration error: {exc}', file=sys.stderr)
                return 2
            except KeyboardInterrupt:
                print(f'{prog}: interrupted', file=sys.stderr)
                return 130
            except Exception as exc:
                # a Ctrl-C during an import comes out as another exception caused by the
                # KeyboardInterrupt: "ImportError: initialization failed" (an extension module,
                # scipy's), "RuntimeError: Error calling __set_name__" (matplotlib's classes);
                # seconds of imports on a loaded machine. It is the same interrupt
                if not _caused_by_interrupt(exc):
                    raise
                print(f'{prog}: interrupted', file=sys.stderr)
                return 130
            finally:
                sys.unraisablehook = hook
        return run
    return wrap


def _caused_by_interrupt(exc: BaseException) -> bool:
    seen: set[int] = set()
    cur: BaseException | None = exc
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, KeyboardInterrupt):
            return True
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return False


def _redeliver_interrupt(unraisable: object) -> None:
    if getattr(unraisable, 'exc_type', None) is KeyboardInterrupt:
        # from another thread, a moment later, so that it is raised in the main flow once this
        # finalizer has returned (raised from here, it would be swallowed again); a bare
        # thread, because threading waits for its thread to start, here, in the finalizer
        _thread.start_new_thread(_interrupt_soon, ())
        return
    sys.__unraisablehook__(unraisable)   # type: ignore[arg-type]


def _interrupt_soon() -> None:
    time.sleep(0.005)
    _thread.interrupt_main()
