"""What the three nodes share: parameters declared from the core records, QoS, time, main().

Parameters are never declared by hand: :func:`declare_record` walks a core record (its fields
carry description, unit, range and read_only) and declares one ROS parameter per scalar, named by
its dotted key (``controller.gains.c1``), with the record's value as default. :func:`rebuild`
turns the current parameter values back into a record through the core's strict
:func:`pam_control.core.params.build`, so a runtime change is validated by the very code that
validates a scenario file; an invalid change is rejected with that reason and the running loop
keeps its old record.
"""

from __future__ import annotations

import importlib
import math
import os
import signal
import sys
import threading
import time
import typing
from collections.abc import Callable
from typing import Any

import rclpy
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from pam_control.bag_io import BagError
from pam_control.core.errors import ConfigError
from pam_control.core.params import build, set_dotted, to_dict, walk
from pam_control.core.scenario import Scenario, load_scenario, yaml_load

#: The loop's topics: reliable, keep-last 1000. The depth is also the writer's history: a reader
#: (a recorder) that falls more than `depth` samples behind loses the oldest, so 1000 lets it
#: lag a full second at 1 kHz without losing anything.
LOOP_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_LAST)
JOINT = 'pam_joint'
DEFAULT_SCENARIO = 'case1_sin'


def _ros_value(value: Any, typ: Any) -> Any:
    """A record value as a ROS parameter value (records in tuples become YAML text)."""
    if isinstance(value, tuple):
        item = typing.get_args(typ)[0] if typing.get_args(typ) else float
        if item is not float:                 # records (disturbance terms): YAML text
            return _flow_yaml(to_dict(value))
        return [float(v) for v in value]
    if typ == (float | str) and not isinstance(value, str):
        return str(value)
    return value


def _flow_yaml(data: Any) -> str:
    import yaml
    return yaml.safe_dump(data, default_flow_style=True, width=10_000).strip()


def _descriptor(key: str, meta: dict[str, Any], value: Any) -> ParameterDescriptor:
    unit = f' [{meta["unit"]}]' if meta.get('unit') else ''
    d = ParameterDescriptor(name=key, description=meta.get('description', '') + unit,
                            read_only=bool(meta.get('read_only')))
    if isinstance(value, float) and (meta.get('low') is not None or meta.get('high') is not None):
        low = meta.get('low')
        high = meta.get('high')
        d.floating_point_range = [FloatingPointRange(
            from_value=-math.inf if low is None else float(low),
            to_value=math.inf if high is None else float(high), step=0.0)]
    if meta.get('choices'):
        d.additional_constraints = 'one of: ' + ', '.join(meta['choices'])
    return d


def declare_record(node: Node, record: Any, prefix: str) -> list[str]:
    """Declare one parameter per scalar of ``record`` under ``prefix``; return their names."""
    names = []
    if hasattr(record, 'KIND'):     # a tagged record (a reference): its kind is fixed
        node.declare_parameter(f'{prefix}.kind', record.KIND, ParameterDescriptor(
            description='kind of record; change it through the scenario', read_only=True))
        names.append(f'{prefix}.kind')
    for leaf in walk(record, prefix):
        value = _ros_value(leaf.value, leaf.typ)
        if value is None:          # an absent optional section (e.g. plant.physical)
            continue
        node.declare_parameter(leaf.key, value, _descriptor(leaf.key, dict(leaf.meta), value))
        names.append(leaf.key)
    return names


def _from_ros(value: Any) -> Any:
    if isinstance(value, str):
        stripped = value.strip()
        if stripped.startswith(('[', '{')):
            return yaml_load(stripped)
        try:
            return float(stripped)
        except ValueError:
            return value
    if isinstance(value, (list, tuple)) or type(value).__name__ == 'array':
        return list(value)
    return value


def rebuild(cls: Any, names: list[str], prefix: str, values: dict[str, Any]) -> Any:
    """Build the record ``cls`` from parameter values (dotted names under ``prefix``).

    Raises:
        ConfigError: from the core's strict builder, naming the parameter.
    """
    data: dict[str, Any] = {}
    strip = len(prefix) + 1
    for name in names:
        set_dotted(data, name[strip:], _from_ros(values[name]))
    return build(cls, data, prefix)


def load_node_scenario(node: Node) -> Scenario:
    """Declare ``scenario`` (read-only) and load it: the defaults of every other parameter."""
    name = node.declare_parameter(
        'scenario', DEFAULT_SCENARIO,
        ParameterDescriptor(description='scenario name or YAML path whose values are the '
                                        'defaults of every other parameter', read_only=True)
    ).value
    return load_scenario(name)


def validated_updates(node: Node, names: list[str], prefix: str, cls: Any,
                      apply: Callable[[Any], None]) -> None:
    """Register a set-parameters callback that validates a change through the core builder.

    ``apply`` receives the new record only when the whole new set is valid.
    """
    def on_set(params: list[Parameter]) -> SetParametersResult:
        mine = [p for p in params if p.name in names]
        if not mine:
            return SetParametersResult(successful=True)
        values = {n: node.get_parameter(n).value for n in names}
        for p in mine:
            values[p.name] = p.value
        try:
            record = rebuild(cls, names, prefix, values)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        apply(record)
        return SetParametersResult(successful=True)
    node.add_on_set_parameters_callback(on_set)


def msg_class(msgtype: str) -> Any:
    """The Python class of a message type named 'pkg/msg/Type'."""
    pkg, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def stamp_to_s(stamp: Any) -> float:
    """builtin_interfaces/Time to seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def s_to_stamp(t: float, msg_stamp: Any) -> None:
    """Write t [s] into a builtin_interfaces/Time, rounding to the nanosecond."""
    ns = int(round(t * 1e9))
    msg_stamp.sec, msg_stamp.nanosec = divmod(ns, 1_000_000_000)


def spin(node_factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """main() of every node: init, spin with the events executor, shut down cleanly.

    SIGINT and SIGTERM are handled here, not by rclpy: they set a flag that the spin loop checks
    every 0.1 s, then the node's ``close()`` (if any) runs, the node is destroyed and rclpy shut
    down. Letting rclpy's handler shut the context down under a running EventsExecutor can
    leave the process spinning at 100 % CPU, deaf to further signals (seen with Jazzy's wheels).

    Returns:
        0 after a normal end or a signal, 2 on a configuration error.
    """
    stop = install_stop_handlers()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    code = 0
    try:
        node = node_factory()
        executor = make_executor()
        executor.add_node(node)
        # Not executor.spin(): Jazzy's EventsExecutor.spin() never returns once the context is
        # shut down from another thread; spin_once in a loop does.
        prof = _profiler(node)
        ctx, ok, spin_once, i = node.context, rclpy.ok, executor.spin_once, 0
        while not stop.is_set():
            spin_once(timeout_sec=0.1)
            i += 1      # a shut-down context raises out of spin_once; check it now and then
            if not i & 63 and not ok(context=ctx):
                break
        if prof is not None:
            prof()
        # a node that must not lose what is queued (the recorder) drains until 0.3 s of quiet
        idle = getattr(node, 'idle_for', None)
        end = time.monotonic() + 5.0
        while idle is not None and rclpy.ok(context=node.context) and time.monotonic() < end \
                and idle() < 0.3:
            executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ConfigError, ParameterException, BagError) as exc:
        # a bad params file: one clear line, no traceback, exit 2
        print(f'configuration error: {exc}', file=sys.stderr, flush=True)
        code = 2
    finally:
        if node is not None:
            close = getattr(node, 'close', None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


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


def install_stop_handlers() -> threading.Event:
    """SIGINT and SIGTERM set the returned event instead of raising or killing."""
    stop = threading.Event()

    def handler(signum: int, frame: Any) -> None:
        stop.set()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)
    return stop


def make_executor() -> Any:
    """EventsExecutor (about a third of the default executor's CPU at 1 kHz), unless
    PAM_EXECUTOR=single asks for the default one."""
    if os.environ.get('PAM_EXECUTOR') == 'single':
        return rclpy.executors.SingleThreadedExecutor()
    from rclpy.experimental import EventsExecutor
    return EventsExecutor()
