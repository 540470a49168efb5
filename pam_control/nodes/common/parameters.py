"""Parameters of the nodes, declared from the core records (the registry's), never by hand.

:func:`declare_record` walks a core record (its fields carry description, unit, range and
read_only) and declares one ROS parameter per scalar, named by its dotted key
(``controller.gains.c1``), with the record's value as default. :func:`rebuild` turns the current
parameter values back into a record through the core's strict
:func:`pam_control.core.params.build`, so a runtime change is validated by the very code that
validates a scenario file; an invalid change is rejected with that reason and the running loop
keeps its old record. :func:`usage` is a node's ``--help`` from the same records.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import typing
from collections.abc import Callable
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from pam_control.core.errors import ConfigError
from pam_control.core.params import build, set_dotted, to_dict, walk
from pam_control.core.config.registry import SCENARIO_FREE, node_records, parameter_names
from pam_control.core.config.scenario import DEFAULT_SCENARIO, Scenario, load_scenario, yaml_load


def _ros_value(value: Any, typ: Any) -> Any:
    """A record value as a ROS parameter value (records in tuples become YAML text)."""
    if isinstance(value, tuple):
        item = typing.get_args(typ)[0] if typing.get_args(typ) else float
        if item is str:                       # names (the recorder's topics)
            return [str(v) for v in value]
        if item is not float:                 # records (disturbance terms): YAML text
            return _flow_yaml(to_dict(value))
        return [float(v) for v in value]
    if typ == (float | str) and not isinstance(value, str):
        return str(value)
    return value


def _flow_yaml(data: Any) -> str:
    import yaml
    return yaml.safe_dump(data, default_flow_style=True, width=10_000).strip()


def _range_text(meta: dict[str, Any]) -> str:
    low, high = meta.get('low'), meta.get('high')
    parts = []
    if low is not None:
        parts.append(f'{">" if meta.get("low_open") else ">="} {low:g}')
    if high is not None:
        parts.append(f'{"<" if meta.get("high_open") else "<="} {high:g}')
    return 'range: ' + ' and '.join(parts) if parts else ''


def _descriptor(key: str, meta: dict[str, Any], value: Any) -> ParameterDescriptor:
    """The descriptor ``ros2 param describe`` shows. Ranges go into additional_constraints, not
    floating_point_range: the core checks them (open bounds included, which a
    FloatingPointRange cannot express) and rejects with one ``key: reason``."""
    unit = f' [{meta["unit"]}]' if meta.get('unit') else ''
    d = ParameterDescriptor(name=key, description=meta.get('description', '') + unit,
                            read_only=bool(meta.get('read_only')))
    constraints = []
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        constraints.append(_range_text(meta))
        if isinstance(value, float) and meta.get('allow_inf'):
            constraints.append('inf allowed (off)')
    if meta.get('choices'):
        constraints.append('one of: ' + ', '.join(meta['choices']))
    d.additional_constraints = '; '.join(c for c in constraints if c)
    return d


def parameter_overrides(node: Node) -> dict[str, Parameter]:
    """The values a params file or ``-p`` gave this node, before they are declared. rclpy keeps
    them in ``Node._parameter_overrides`` and has no public accessor in Jazzy."""
    return node._parameter_overrides


_DOUBLE, _INT, _STR = Parameter.Type.DOUBLE, Parameter.Type.INTEGER, Parameter.Type.STRING


def coerce(p: Parameter, want: Parameter.Type) -> Parameter:
    """``p`` as a value of type ``want`` where ROS users expect it to be one: an integer for a
    float (``-p controller.gains.c1:=2``, ``ros2 param set ... 2``), a number written as text
    for a float (``ros2 param load`` turns ``.inf`` and ``1.0e-05`` of a dump into the strings
    'inf' and '1e-05'), integers for a float array. Anything else is returned unchanged, and
    rclpy rejects it for its type."""
    t = p.type_
    if want == _DOUBLE:
        if t == _INT:
            return Parameter(p.name, _DOUBLE, float(p.value))
        if t == _STR:
            try:
                return Parameter(p.name, _DOUBLE, _number(p.value))
            except ValueError:
                return p
    elif want == Parameter.Type.DOUBLE_ARRAY and t == Parameter.Type.INTEGER_ARRAY:
        return Parameter(p.name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in p.value])
    elif want == Parameter.Type.DOUBLE_ARRAY and t == Parameter.Type.STRING_ARRAY:
        # a dumped [-.inf, .inf] (node.position_limits) loads back as text
        try:
            return Parameter(p.name, Parameter.Type.DOUBLE_ARRAY, [_number(v) for v in p.value])
        except ValueError:
            return p
    return p


_YAML_SPECIAL = {'.inf': math.inf, '+.inf': math.inf, '-.inf': -math.inf}


def _number(text: str) -> float:
    """A float written as text: Python's spelling or YAML's (.inf, -.inf); ValueError else."""
    t = text.strip()
    special = _YAML_SPECIAL.get(t.lower())
    return special if special is not None else float(t)


def accept_ros_typing(node: Node,
                      then: Callable[[list[Parameter]], list[Parameter]] | None = None) -> None:
    """Coerce what :func:`coerce` accepts, at run time (a pre-set callback, before rclpy's type
    check) as at start (:func:`declare_record` coerces the overrides). ``then`` is the node's
    own pre-set rule, applied after: rclpy concatenates the lists of several pre-set callbacks,
    so a node has this one only."""
    def pre_set(params: list[Parameter]) -> list[Parameter]:
        out = [coerce(p, node.get_parameter(p.name).type_) if node.has_parameter(p.name)
               else p for p in params]
        return then(out) if then is not None else out
    node.add_pre_set_parameters_callback(pre_set)


def _parameter_type(value: Any, typ: Any) -> Parameter.Type:
    """The ROS type of a record value as declared: its own, or for an empty list the record's
    item type (a string list: the recorder's hold_until)."""
    if value == []:
        return (Parameter.Type.STRING_ARRAY if typing.get_args(typ)[:1] == (str,)
                else Parameter.Type.DOUBLE_ARRAY)
    return Parameter.Type.from_parameter_value(value)


def normalize_overrides(node: Node, cls: Any, prefix: str) -> None:
    """The shorthand a record class accepts in scenario files (its ``normalize``: the
    controller's ``b0: plant | eq9 | <number>``) applied to the overrides under ``prefix`` too,
    so ``-p`` means what a scenario file means: the same rule, on the values given, written
    back as overrides (a number given as a string, '2.5', is a number)."""
    normalize = getattr(cls, 'normalize', None)
    if normalize is None:
        return
    ov = parameter_overrides(node)
    head = f'{prefix}.'
    given: dict[str, Any] = {}
    for name, p in ov.items():
        key = name[len(head):]
        if name.startswith(head) and '.' not in key:
            value = p.value
            if isinstance(value, str):
                try:
                    value = float(value)
                except ValueError:
                    pass
            given[key] = value
    normal = normalize(dict(given), prefix)
    for key in given.keys() - normal.keys():
        del ov[head + key]
    for key, value in normal.items():
        if key not in given or given[key] != value:
            ov[head + key] = Parameter(head + key, value=value)


def declare_record(node: Node, record: Any, prefix: str) -> list[str]:
    """Declare one parameter per scalar of ``record`` under ``prefix``; return their names."""
    names = []
    if hasattr(record, 'KIND'):     # a tagged record (a reference): its kind is fixed
        node.declare_parameter(f'{prefix}.kind', record.KIND, ParameterDescriptor(
            description='kind of record; change it through the scenario', read_only=True))
        names.append(f'{prefix}.kind')
    overrides = parameter_overrides(node)
    for leaf in walk(record, prefix):
        value = _ros_value(leaf.value, leaf.typ)
        if value is None:          # an absent optional section (e.g. plant.physical)
            continue
        typ = _parameter_type(value, leaf.typ)
        if leaf.key in overrides:
            overrides[leaf.key] = coerce(overrides[leaf.key], typ)
        # an empty list is declared by its type (rclpy cannot tell it from the value)
        node.declare_parameter(leaf.key, typ if value == [] else value,
                               _descriptor(leaf.key, dict(leaf.meta), value))
        names.append(leaf.key)
    return names


#: Parameters every rclpy node has, or that launch tools pass; never reported as unknown.
_ROS_OWN = ('use_sim_time', 'start_type_description_service', 'qos_overrides.')


def warn_unknown_parameters(node: Node, known: set[str]) -> None:
    """WARN for every override (params file, ``-p``) that no pam_control node declares, naming
    the closest valid name: a typo never silently falls back to a default. ``known`` is every
    parameter name of every pam_control node for this scenario (a ``/**`` section feeds all of
    them, so a name another node declares is not a typo); a name under one of this node's own
    prefixes, or under no known prefix, is reported."""
    import difflib
    declared = set(node.list_parameters([], 0).names)
    mine = {n.split('.')[0] for n in declared}
    prefixes = {n.split('.')[0] for n in known}
    for name in parameter_overrides(node):
        if name in known or name in declared or name.startswith(_ROS_OWN):
            continue
        top = name.split('.')[0]
        if top in mine or top not in prefixes:
            close = difflib.get_close_matches(name, sorted(known | declared), n=1, cutoff=0.6)
            hint = f'; did you mean {close[0]}?' if close else ''
            node.get_logger().warn(f'{name}: unknown parameter, ignored{hint}')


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


@functools.lru_cache(maxsize=None)
def _is_text(cls: Any, key: str) -> bool:
    """The field at dotted ``key`` of the record class ``cls`` is a str: its value is text, never
    parsed as YAML or a number (the recorder's custom_data, a JSON object)."""
    typ = cls
    for part in key.split('.'):
        if not dataclasses.is_dataclass(typ):
            return False
        typ = typing.get_type_hints(typ).get(part)
    return typ is str


def current_values(node: Node, names: list[str]) -> dict[str, Any]:
    """The parameters' values; None for one declared by its type with no value (an empty
    list)."""
    out = {}
    for n in names:
        try:
            out[n] = node.get_parameter(n).value
        except ParameterUninitializedException:
            out[n] = None
    return out


def rebuild(cls: Any, names: list[str], prefix: str, values: dict[str, Any]) -> Any:
    """Build the record ``cls`` from parameter values (dotted names under ``prefix``).

    Raises:
        ConfigError: from the core's strict builder, naming the parameter.
    """
    data: dict[str, Any] = {}
    strip = len(prefix) + 1 if prefix else 0
    for name in names:
        if values[name] is None:        # an empty list declared by its type: the default
            continue
        key = name[strip:]
        set_dotted(data, key, values[name] if _is_text(cls, key) else _from_ros(values[name]))
    return build(cls, data, prefix)


def load_node_scenario(node: Node) -> Scenario:
    """Declare ``scenario`` (read-only) and load it: the defaults of every other parameter."""
    name = node.declare_parameter(
        'scenario', DEFAULT_SCENARIO,
        ParameterDescriptor(description='scenario name or YAML path whose values are the '
                                        'defaults of every other parameter', read_only=True)
    ).value
    return load_scenario(name)


@dataclasses.dataclass(frozen=True)
class Declared:
    """What :func:`declare_node` declared: the scenario, and by prefix (``plant``, ``node``...)
    the parameters' names and the record built from their values."""

    scenario: Scenario
    names: dict[str, list[str]]
    records: dict[str, Any]


def declare_node(node: Node, name: str,
                 then: Callable[[list[Parameter]], list[Parameter]] | None = None) -> Declared:
    """Every parameter of the pam_control node ``name``, in one call, from the registry's
    table (``core.config.registry.node_records``, which ``--help``, the unknown-name check and
    pam-run read too): ``scenario``, then each core record under its prefix, built back from
    the values given (a params file, ``-p``) through the core's strict builder. ROS typing is
    accepted at run time (``then``: the node's own pre-set rule, :func:`accept_ros_typing`) and
    every override no node declares is warned of.

    Raises:
        ConfigError: a value the core refuses, naming the parameter.
    """
    sc = load_scenario(DEFAULT_SCENARIO) if name in SCENARIO_FREE else load_node_scenario(node)
    names: dict[str, list[str]] = {}
    records: dict[str, Any] = {}
    for record, prefix, cls in node_records(sc)[name]:
        normalize_overrides(node, cls, prefix)
        names[prefix] = declare_record(node, record, prefix)
        records[prefix] = rebuild(cls, names[prefix], prefix,
                                  current_values(node, names[prefix]))
    accept_ros_typing(node, then)
    warn_unknown_parameters(node, parameter_names(sc))
    return Declared(sc, names, records)


def validated_updates(node: Node, names: list[str], prefix: str, cls: Any,
                      apply: Callable[[Any], None]) -> None:
    """Register a set-parameters callback that validates a change through the core builder.

    ``apply`` receives the new record only when the whole new set is valid; it may still
    refuse it by raising ConfigError before it changes anything (a check that needs more than
    the record).
    """
    def on_set(params: list[Parameter]) -> SetParametersResult:
        mine = [p for p in params if p.name in names]
        if not mine:
            return SetParametersResult(successful=True)
        values = current_values(node, names)
        for p in mine:
            values[p.name] = p.value
        try:
            apply(rebuild(cls, names, prefix, values))
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)
    node.add_on_set_parameters_callback(on_set)


def usage(name: str, doc: str) -> str:
    """The ``--help`` text of a node executable: its docstring (topics) and its parameters from
    the registry's core records (name, default, unit, description), as ``ros2 param describe``
    gives them once it runs."""
    records = node_records(load_scenario(DEFAULT_SCENARIO))[name]
    defaults = '' if name in SCENARIO_FREE else f'defaults of the scenario {DEFAULT_SCENARIO}; '
    lines = [f'usage: ros2 run pam_control {name} [--help] [--ros-args --params-file FILE '
             '-p NAME:=VALUE -r FROM:=TO ...]', '', doc.strip(), '',
             f'Parameters ({defaults}ros2 param describe /{name} NAME for ranges):']
    for record, prefix, _ in records:
        for leaf in walk(record, prefix):
            if leaf.value is None:
                continue
            unit = f' [{leaf.meta["unit"]}]' if leaf.meta.get('unit') else ''
            value = _ros_value(leaf.value, leaf.typ)
            lines.append(f'  {leaf.key} = {value!r}{unit}: {leaf.meta.get("description", "")}')
    return '\n'.join(lines)


class ShownB0:
    """``controller.b0`` shows the b0 in use, whatever its source (the plant's, (9)'s or a
    value): it is set to it at start and after ``controller.b0_source`` changes; set by the
    user alone, it selects b0_source "value". ``b0_in_use`` gives the b0 the controller runs."""

    B0, SOURCE = 'controller.b0', 'controller.b0_source'

    def __init__(self, node: Node, source: Callable[[], str],
                 b0_in_use: Callable[[], float]) -> None:
        self._node, self._source, self._b0 = node, source, b0_in_use
        self._syncing = False

    def selects_value(self, params: list[Parameter]) -> list[Parameter]:
        """A pre-set rule: controller.b0 set alone selects b0_source "value"."""
        names = {p.name for p in params}
        if (self.B0 in names and self.SOURCE not in names and not self._syncing
                and self._source() != 'value'):
            return [*params, Parameter(self.SOURCE, value='value')]
        return params

    def show(self, params: list[Parameter] | None = None) -> None:
        """controller.b0 set to the b0 in use: at start (``params`` None), or after a change of
        b0_source to plant or eq9 (a post-set callback)."""
        if params is not None and not any(p.name == self.SOURCE for p in params):
            return
        if self._source() == 'value' and params is not None:
            return
        if self._node.get_parameter(self.B0).value != self._b0():
            self._syncing = True
            try:
                self._node.set_parameters([Parameter(self.B0, value=self._b0())])
            finally:
                self._syncing = False
