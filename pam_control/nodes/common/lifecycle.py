"""The life of a node process: main(), the spin loop, stop on a signal, close in order."""

from __future__ import annotations

import gc
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from pam_control.bag_io import BagError
from pam_control.core.errors import ConfigError
from pam_control.process import broken_pipe, ignore_sigint_at_exit, restore_after


def split_ros_args(args: list[str] | None) -> tuple[list[str], list[str]]:
    """A command line (``sys.argv[1:]`` when None) as (the executable's own arguments,
    ``--ros-args`` and what follows it, or [])."""
    argv = sys.argv[1:] if args is None else list(args)
    i = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    return argv[:i], argv[i:]


def wants_help(args: list[str] | None) -> bool:
    """-h or --help before any --ros-args."""
    own, _ = split_ros_args(args)
    return '-h' in own or '--help' in own


def spin(node_factory: Callable[[], Node], args: list[str] | None = None,
         help_text: Callable[[], str] | None = None) -> int:
    """main() of every node executable: :func:`spin_nodes` with one node."""
    return spin_nodes([node_factory], args, help_text)


def spin_nodes(factories: list[Callable[[], Node]], args: list[str] | None = None,
               help_text: Callable[[], str] | None = None,
               composed: Callable[[list[Node]], Callable[[], None] | None] | None = None
               ) -> int:
    """Init, make the nodes, spin them all on one events executor, shut down cleanly.

    One node is a node executable; several are a composed process (``loop``): the same node
    classes, the same graph, one executor, one thread (ros2/examples' manual composition).

    SIGINT and SIGTERM are handled here, not by rclpy: they set the stop event that the spin
    loop checks, as does a node that is done (``node.stop_event.set()``, the plant at the end of
    its duration). Then each node's ``close()`` (if any) runs in the order given, the nodes are
    destroyed and rclpy shut down. Letting rclpy's handler shut the context down under a running
    EventsExecutor can leave the process spinning at 100 % CPU, deaf to further signals (seen
    with Jazzy's wheels); so can EventsExecutor.spin(), hence spin_once in a loop.

    ``help_text`` answers ``--help`` (printed, exit 0, no ROS started). ``composed`` is called
    with the nodes once they all exist, before spinning; what it returns (if callable) runs
    after every node has closed, before they are destroyed.

    Returns:
        0 after a normal end, a signal or --help, 2 on a configuration error, 1 when a
        callback raised (logged with its traceback; the other nodes are closed all the same).
    """
    if help_text is not None and wants_help(args):
        try:
            print(help_text(), flush=True)
        except BrokenPipeError:         # `ros2 run pam_control plant_sim --help | head -2`
            return broken_pipe()
        return 0
    stop = install_stop_handlers()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    run = _Run()
    code = 0
    try:
        _spin(run, factories, stop, composed)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ConfigError, ParameterException, BagError) as exc:
        # a bad params file: one clear line, no traceback, exit 2
        text = _key_reason(exc) if isinstance(exc, ParameterException) else str(exc)
        print(f'configuration error: {text}', file=sys.stderr, flush=True)
        code = 2
    except Exception:       # noqa: BLE001 - a callback raised: say it, close everything
        import traceback
        print(f'error, stopping every node:\n{traceback.format_exc()}', file=sys.stderr,
              flush=True)
        code = 1
    finally:
        _exit_if_teardown_hangs()
        _teardown(run)
        # the handlers go back only once no rclpy object is left: a KeyboardInterrupt raised
        # inside one's C++ destructor aborts the process
        run = None
        gc.collect()
        stop.restore()
    return code


class _Run:
    """What a spin made: the nodes, in order, the executor, and the composed process's
    ``after``."""

    def __init__(self) -> None:
        self.nodes: list[Node] = []
        self.executor: Any = None
        self.after: Any = None


def _spin(run: _Run, factories: list[Callable[[], Node]], stop: Any,
          composed: Callable[[list[Node]], Callable[[], None] | None] | None) -> None:
    """Make the nodes and spin them until the stop event (a signal, a node that is done)."""
    for factory in factories:
        node = factory()
        node.stop_event = stop
        run.nodes.append(node)
    if composed is not None:
        run.after = composed(run.nodes)
    run.executor = executor = make_executor()
    for node in run.nodes:
        executor.add_node(node)
    prof = _profiler(run.nodes[0])
    ctx = run.nodes[0].context
    # spin_until_future_complete runs event after event in C++ until the stop future is
    # done (a callback set it) or 0.1 s pass (then a signal handler can run); not
    # executor.spin(), which never returns once the context is shut down (Jazzy)
    while not stop.is_set() and rclpy.ok(context=ctx):
        executor.spin_until_future_complete(stop.future, timeout_sec=0.1)
    if prof is not None:
        prof()


def _teardown(run: _Run) -> None:
    """The loop's nodes close first, in order (the plant stops stepping, the controller
    publishes its last partial batch); then a node that must not lose what is queued (the
    recorder, with idle_for) drains what has arrived, until 0.1 s of quiet, at most 0.5 s (a
    loop still running at 1 kHz is never quiet, and a recorder must close its bag promptly on
    SIGINT), and closes last. Then the composed process's ``after``, the nodes destroyed, rclpy
    shut down."""
    nodes, executor = run.nodes, run.executor
    keepers = [n for n in nodes if hasattr(n, 'idle_for')]
    for node in [n for n in nodes if n not in keepers]:
        _close(node)
    end = time.monotonic() + 0.5
    while keepers and executor is not None and rclpy.ok(context=nodes[0].context) \
            and time.monotonic() < end and min(n.idle_for() for n in keepers) < 0.1:
        try:
            executor.spin_once(timeout_sec=0.05)
        except Exception:       # noqa: BLE001 - a shut-down context: nothing more comes
            break
    for node in keepers:
        _close(node)
    if callable(run.after):
        run.after()
    for node in nodes:
        node.destroy_node()
    rclpy.try_shutdown()
    nodes.clear()
    run.executor = run.after = None


#: the longest the end of a node process may take, from the end of its spin to its exit
TEARDOWN_LIMIT = 30.0


def _exit_if_teardown_hangs() -> None:
    """Seen once (a clean-clone suite, 2026-12-20): a recorder closed its bag on SIGINT and
    its process then did not exit in 60 s, somewhere in the teardown of the nodes, rclpy or
    DDS. Such a hang ends at TEARDOWN_LIMIT: every thread's stack is written to stderr (the
    node's log) and the process exits with 1, whatever was saved stays saved. Armed from here
    on, never cancelled: a normal exit comes long before."""
    import faulthandler
    try:
        faulthandler.dump_traceback_later(TEARDOWN_LIMIT, exit=True)
    except (RuntimeError, ValueError, OSError):    # no usable stderr: nothing to dump into
        pass


def _close(node: Node) -> None:
    close = getattr(node, 'close', None)
    if close is not None:
        try:
            close()
        except Exception as exc:  # noqa: BLE001 - the next node must close too
            print(f'{node.get_name()}: close failed: {exc}', file=sys.stderr)


def _key_reason(exc: ParameterException) -> str:
    """rclpy's "<message>: <name>" as "<name>: <reason>", the form of every other error here."""
    import re
    m = re.fullmatch(r"Trying to set parameter '(.+?)' to '(.*)' of type '(\w+)', expecting "
                     r"type '(?:Type\.)?(\w+)': .*", str(exc), re.S)
    if m:
        name, value, got, want = m.groups()
        want = want.lower()
        return f'{name}: expected {"an" if want[0] in "aeiou" else "a"} {want}, got {value!r} ' \
               f'({got.lower()})'
    msg, _, name = str(exc).rpartition(': ')
    return f'{name}: {msg}' if msg else str(exc)


def _profiler(node: Node) -> Callable[[], None] | None:
    """PAM_PROFILE=DIR (for developers): profile the spin loop, dump DIR/<node>.prof at the end."""
    out = os.environ.get('PAM_PROFILE')
    if not out:
        return None
    import cProfile
    prof = cProfile.Profile(time.process_time)
    prof.enable()

    def done() -> None:
        prof.disable()
        prof.dump_stats(os.path.join(out, f'{node.get_name()}.prof'))
    return done


#: after a stop by a signal, further SIGINTs are ignored this long [s]: they belong to that stop
SIGINT_GRACE = 2.0


class StopEvent(threading.Event):
    """A threading.Event that also completes a Future, so that a spinning executor returns
    at once when a node (the plant at the end of its duration) sets it."""

    def __init__(self) -> None:
        super().__init__()
        from rclpy.task import Future
        self.future = Future()
        self.signalled = False
        self._previous: dict[int, Any] = {}

    def set(self) -> None:
        super().set()
        if not self.future.done():
            self.future.set_result(True)

    def restore(self) -> None:
        """Put back the SIGINT and SIGTERM handlers that were there before; after a stop by a
        signal, SIGINT only once the shutdown is surely over (:func:`restore_after`)."""
        for sig, handler in self._previous.items():
            if sig == signal.SIGINT and self.signalled:
                restore_after(sig, handler, SIGINT_GRACE)
            else:
                signal.signal(sig, handler)
        self._previous = {}


def install_stop_handlers() -> StopEvent:
    """SIGINT and SIGTERM set the returned event instead of raising or killing, until its
    ``restore()``; at the interpreter's exit SIGINT is ignored (a second Ctrl-C, or the one
    ``ros2 launch`` forwards, must not kill a node that is shutting down)."""
    stop = StopEvent()

    def handler(signum: int, frame: Any) -> None:
        # a burst of signals interrupts this handler with itself: only the first one sets the
        # event (Event.set takes a lock the interrupted frame may hold)
        if not stop.signalled:
            stop.signalled = True
            stop.set()
    for sig in (signal.SIGINT, signal.SIGTERM):
        stop._previous[sig] = signal.signal(sig, handler)
    ignore_sigint_at_exit()
    return stop


def make_executor() -> Any:
    """EventsExecutor (about a third of the default executor's CPU at 1 kHz), unless
    PAM_EXECUTOR=single asks for the default one."""
    if os.environ.get('PAM_EXECUTOR') == 'single':
        return rclpy.executors.SingleThreadedExecutor()
    from rclpy.experimental import EventsExecutor
    return EventsExecutor()


def guard_change_state(node: Any) -> None:
    """A transition that does not exist from the current state (``ros2 lifecycle set`` of an
    unknown or impossible one) is refused (success false, a WARN), not raised: rclpy's
    change_state service lets rcl's error escape its callback, which ends the executor's spin
    and so the node (Jazzy 7.1.6)."""
    srv = getattr(node, '_service_change_state', None)
    if srv is None:
        return
    inner = srv.callback

    def guarded(request: Any, response: Any) -> Any:
        try:
            return inner(request, response)
        except RuntimeError as exc:       # rclpy's RCLError is a RuntimeError
            t = request.transition
            node.get_logger().warn(
                f'transition {t.label or t.id} refused from state '
                f'{node._state_machine.current_state[1]}: {exc}')
            response.success = False
            return response

    srv.callback = guarded


def start_managed(node: Any, autostart: bool) -> None:
    """A managed node's ``node.autostart``: configure and activate it now (a ConfigError when
    either transition fails), or leave it unconfigured and say how to arm it."""
    name = node.get_name()
    if autostart:
        for step in (node.trigger_configure, node.trigger_activate):
            if step() != TransitionCallbackReturn.SUCCESS:
                raise ConfigError('node.autostart', f'{name} did not configure and activate '
                                                    '(see the log)')
    else:
        node.get_logger().info(f'node.autostart is false: unconfigured; arm with ros2 lifecycle '
                               f'set /{name} configure, then activate')


def destroy_entities(node: Any, entities: list[Any]) -> None:
    """Destroy the publishers, subscriptions and timers a managed node made at configure."""
    destroy = {'Publisher': node.destroy_publisher, 'Subscription': node.destroy_subscription,
               'Timer': node.destroy_timer}
    for e in entities:
        destroy[type(e).__name__](e)
