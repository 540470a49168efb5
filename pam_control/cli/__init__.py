"""Console scripts: pam-sim, pam-reproduce, pam-run, pam-report, pam-montecarlo, pam-identify,
pam-fake-device, pam-check-driver."""

from __future__ import annotations

import _thread
import argparse
import functools
import os
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

# The batch commands' linear algebra on one thread, unless the user's environment says
# otherwise (read by OpenBLAS when numpy loads it, so before any import of numpy: a command's
# module imports this package first). Measured (2026-12-22, 2 cores): pam-identify's valve
# search, 326 least squares of 26000 x 10, took 3.8 s on OpenBLAS's two threads and 1.1 s on
# one, the whole command 9.2 s and 5.1 s, the same file written; one thread also makes its
# figures independent of the machine's core count. The sweeps parallelize over processes.
if not any(v in os.environ for v in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS')):
    os.environ['OPENBLAS_NUM_THREADS'] = '1'

from pam_control.core.errors import ConfigError  # noqa: E402
from pam_control.process import broken_pipe, ignore_sigint_at_exit  # noqa: E402


def add_set(ap: argparse.ArgumentParser,
            help: str = 'override a parameter, e.g. controller.gains.c1=2.0 (repeatable)') -> None:
    """``--set KEY=VALUE`` (repeatable), into ``overrides``: the same flag in every command."""
    ap.add_argument('--set', dest='overrides', action='append', default=[], metavar='KEY=VALUE',
                    help=help)


def add_params_file(ap: argparse.ArgumentParser, help: str) -> None:
    """``--params-file FILE`` (repeatable), into ``params_files``: a ROS params file."""
    ap.add_argument('--params-file', dest='params_files', action='append', default=[],
                    type=Path, metavar='FILE', help=help)


def add_sweep(ap: argparse.ArgumentParser) -> None:
    """A sweep's executor and progress bar: ``--scheduler``, ``--workers`` (into
    compare.executor), ``--progress`` / ``--no-progress`` (compare.show_progress)."""
    ap.add_argument('--scheduler', metavar='ADDRESS',
                    help='a running dask.distributed scheduler, e.g. tcp://host:8786')
    ap.add_argument('--workers', type=int, metavar='N',
                    help='without --scheduler: a Dask LocalCluster of N worker processes '
                         '(default: a process pool on every core)')
    bar = ap.add_mutually_exclusive_group()
    bar.add_argument('--progress', dest='progress', action='store_true', default=None,
                     help='progress bars even off a terminal')
    bar.add_argument('--no-progress', dest='progress', action='store_false')


def add_out(ap: argparse.ArgumentParser, help: str = 'output directory',
            required: bool = True) -> None:
    """``--out DIR`` (a path)."""
    ap.add_argument('--out', type=Path, required=required, help=help)


def interruptible(prog: str) -> Callable[[Callable[..., int]], Callable[..., int]]:
    """Ctrl-C (SIGINT) ends a batch command with one line and exit code 130, not a traceback;
    a :class:`ConfigError` from anywhere in it, with one line and exit code 2.
    Its output's reader gone (``--help | head``): quietly, exit 141.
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
                return _interrupted(prog, main)
            except BrokenPipeError:         # its reader went away: `pam-sim --help | head`
                return broken_pipe()
            except Exception as exc:
                # a Ctrl-C during an import comes out as another exception caused by the
                # KeyboardInterrupt: "ImportError: initialization failed" (an extension module,
                # scipy's), "RuntimeError: Error calling __set_name__" (matplotlib's classes);
                # seconds of imports on a loaded machine. It is the same interrupt
                if not _caused_by_interrupt(exc):
                    raise
                return _interrupted(prog, main)
            finally:
                sys.unraisablehook = hook
        return run
    return wrap


def _interrupted(prog: str, main: Callable[..., int]) -> int:
    """The interrupt's one line and exit code 130. When the process is this command (its console
    script, or ``python -m`` of its module) it ends here, without the interpreter's
    finalization: a Ctrl-C that landed inside an extension module's import or a finalizer can
    leave a state that aborts it ("Fatal Python error: PyThreadState_Get", exit -6, seen once on
    the CI host after pam-sim's "interrupted"). Its outputs are closed by then (the exception
    has unwound every ``with``). Called in-process (a test, a notebook), it returns 130."""
    print(f'{prog}: interrupted', file=sys.stderr)
    if _is_entry_point(prog, main):
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(130)
    return 130


def _is_entry_point(prog: str, main: Callable[..., int]) -> bool:
    """The process runs this command: argv[0] is its console script, or __main__ its module."""
    spec = getattr(sys.modules.get('__main__'), '__spec__', None)
    if not ((sys.argv and Path(sys.argv[0]).name == prog)
            or (spec is not None and spec.name == getattr(main, '__module__', None))):
        return False
    # work the normal exit would still wait for or clean up: a thread that is not a daemon, a
    # child process (multiprocessing terminates its children at exit)
    if any(not t.daemon for t in threading.enumerate() if t is not threading.main_thread()):
        return False
    mp = sys.modules.get('multiprocessing')
    return not (mp is not None and mp.active_children())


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
