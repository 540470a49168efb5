"""Typed parameter records and the one strict loader that builds them from plain dicts.

Every parameter is declared once, here, as a dataclass field that carries its description, unit
and admissible range (:func:`param`). The offline simulator loads scenarios through
:func:`build`; the ROS nodes declare their parameters from the same metadata (:func:`walk`), so
defaults, ranges and descriptions cannot drift between the two.

Rules of :func:`build` (each violation is a :class:`ConfigError` naming the dotted key):
- an unknown key is an error (a typo never silently falls back to a default);
- a field without a default is required;
- a float field takes an int or a float, never a bool or a string; NaN and inf are rejected
  unless the field says ``allow_inf``;
- ranges are checked; ``choices`` are checked;
- tagged records (references, disturbances) dispatch on their ``kind`` key.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from collections.abc import Iterator, Mapping
from typing import Any, TypeVar

from pam_control.core.errors import ConfigError

T = TypeVar('T')

#: Keys that appear in the paper's Section V but belong to no law of Section III.
NOT_IN_ANY_LAW = {
    'rho': 'rho belongs to no law in the paper (Section V lists it, Section III never uses it)',
    'eta_rho': 'eta_rho belongs to no law in the paper (no update law for rho exists)',
    'l_rho': 'l_rho belongs to no law in the paper (only (39) mentions it, in a term never '
             'derived)',
    'rho0': 'rho0 belongs to no law in the paper (Section V lists it, Section III never uses it)',
    'theta_hat0': 'theta_hat(0) belongs to no law in the paper (there is no theta estimate); '
                  'set controller.initial.d1_hat / d2_hat / D_hat instead',
}


def param(
    default: Any = dataclasses.MISSING,
    *,
    description: str,
    unit: str = '',
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    choices: tuple[str, ...] | None = None,
    allow_inf: bool | str = False,
    read_only: bool = False,
) -> Any:
    """Declare a parameter field with its description, unit and admissible range.

    Args:
        default: default value; omit for a required parameter.
        description: one sentence, with the paper's equation number where there is one.
        unit: SI unit, '' for dimensionless.
        low: lower bound (inclusive unless ``low_open``).
        high: upper bound (inclusive unless ``high_open``).
        low_open: the lower bound itself is excluded.
        high_open: the upper bound itself is excluded.
        choices: admissible strings for a str field.
        allow_inf: +inf is admissible (e.g. "no limit"); ``'both'``: -inf too (a lower
            limit).
        read_only: changing it while a node runs is unsafe (model structure, initial state).

    Returns:
        A ``dataclasses.field`` carrying the metadata.
    """
    meta = {
        'description': description, 'unit': unit, 'low': low, 'high': high,
        'low_open': low_open, 'high_open': high_open, 'choices': choices,
        'allow_inf': allow_inf, 'read_only': read_only,
    }
    if isinstance(default, (list, dict)):
        raise TypeError('use a tuple or a default_factory for mutable defaults')
    if dataclasses.is_dataclass(default):
        return dataclasses.field(default_factory=lambda: default, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def check_value(key: str, value: Any, meta: Mapping[str, Any], typ: Any) -> Any:
    """Coerce and check one scalar against its declared type and range.

    Args:
        key: dotted key, for the error message.
        value: the raw value (from YAML, a CLI override or a ROS parameter).
        meta: the field metadata made by :func:`param`.
        typ: the declared type (float, int, bool, str, or float | str).

    Returns:
        The value converted to the declared type.

    Raises:
        ConfigError: wrong type, non-finite, out of range or not among the choices.
    """
    if typ is bool:
        if not isinstance(value, bool):
            raise ConfigError(key, f'expected true or false, got {value!r}')
        return value
    if typ is str or (_is_union(typ) and str in typing.get_args(typ) and isinstance(value, str)):
        if not isinstance(value, str):
            raise ConfigError(key, f'expected a string, got {value!r}')
        if meta.get('choices') and value not in meta['choices']:
            raise ConfigError(key, f'{value!r} is not one of {", ".join(meta["choices"])}')
        return value
    if typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(key, f'expected an integer, got {value!r}')
        out: float = value
    else:  # float, or the float side of float | str
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(key, f'expected a number, got {value!r}')
        out = float(value)
        if math.isnan(out):
            raise ConfigError(key, 'NaN is not a valid value')
        inf_ok = meta.get('allow_inf')
        if math.isinf(out) and not (inf_ok and (out > 0 or inf_ok == 'both')):
            raise ConfigError(key, f'{out} is not a valid value (must be finite)')
    low, high = meta.get('low'), meta.get('high')
    if low is not None and (out < low or (meta.get('low_open') and out == low)):
        op = '>' if meta.get('low_open') else '>='
        raise ConfigError(key, f'{value!r} is out of range: must be {op} {low}')
    if high is not None and (out > high or (meta.get('high_open') and out == high)):
        op = '<' if meta.get('high_open') else '<='
        raise ConfigError(key, f'{value!r} is out of range: must be {op} {high}')
    return out


def _is_union(typ: Any) -> bool:
    return typing.get_origin(typ) in (typing.Union, types.UnionType)


@functools.lru_cache(maxsize=None)
def _hints(cls: type) -> dict[str, Any]:
    """A record's field types, resolved once a class (read only)."""
    return typing.get_type_hints(cls)


def _tagged(typ: Any) -> dict[str, type] | None:
    """Return {kind: record class} if ``typ`` is a union of tagged records, else None."""
    if not _is_union(typ):
        return None
    args = [a for a in typing.get_args(typ) if a is not type(None)]
    if args and all(dataclasses.is_dataclass(a) and hasattr(a, 'KIND') for a in args):
        return {a.KIND: a for a in args}  # type: ignore[attr-defined]
    return None


def build(cls: type[T], data: Any, path: str = '') -> T:
    """Build a parameter record from a plain mapping, strictly.

    Args:
        cls: the dataclass (or tagged union of dataclasses) to build.
        data: a mapping as loaded from YAML.
        path: dotted prefix for error messages.

    Returns:
        The validated, frozen record.

    Raises:
        ConfigError: naming the first offending key.
    """
    kinds = _tagged(cls)
    if kinds is not None:
        if not isinstance(data, Mapping) or 'kind' not in data:
            raise ConfigError(path, 'expected a mapping with a "kind" key, one of '
                                    + ', '.join(kinds))
        if data['kind'] not in kinds:
            raise ConfigError(f'{path}.kind', f'{data["kind"]!r} is not one of {", ".join(kinds)}')
        return build(kinds[data['kind']], data, path)  # type: ignore[return-value]
    if not isinstance(data, Mapping):
        raise ConfigError(path, f'expected a mapping, got {data!r}')
    normalize = getattr(cls, 'normalize', None)
    if normalize is not None:         # a record's own shorthand (ControllerConfig's b0)
        data = normalize(dict(data), path)
    prefix = f'{path}.' if path else ''
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    hints = _hints(cls)
    for key in data:
        if key == 'kind' and hasattr(cls, 'KIND'):
            continue
        if key not in fields:
            if key in NOT_IN_ANY_LAW:
                raise ConfigError(prefix + str(key), NOT_IN_ANY_LAW[key])
            raise ConfigError(prefix + str(key),
                              f'unknown key; expected one of {", ".join(fields)}')
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        key = prefix + name
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(key, 'missing required key')
            continue
        kwargs[name] = _convert(key, data[name], f.metadata, hints[name])
    try:
        obj = cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(path, str(exc)) from exc
    validate = getattr(obj, 'validate', None)
    if validate is not None:
        validate(path)
    return obj


def _convert(key: str, value: Any, meta: Mapping[str, Any], typ: Any) -> Any:
    if _tagged(typ) is not None or dataclasses.is_dataclass(typ):
        return build(typ, value, key)
    origin = typing.get_origin(typ)
    if origin is tuple:
        args = typing.get_args(typ)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(key, f'expected a list, got {value!r}')
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(f'{key}[{i}]', v, meta, args[0])
                         for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(key, f'expected a list of {len(args)} values, got {len(value)}')
        return tuple(_convert(f'{key}[{i}]', v, meta, a)
                     for i, (v, a) in enumerate(zip(value, args)))
    if _is_union(typ) and type(None) in typing.get_args(typ):
        if value is None:
            return None
        inner = [a for a in typing.get_args(typ) if a is not type(None)]
        one = inner[0] if len(inner) == 1 else typing.Union[tuple(inner)]
        return _convert(key, value, meta, one)
    return check_value(key, value, meta, typ)


def to_dict(obj: Any) -> Any:
    """Turn a record into plain data (kinds included), for metrics.json and YAML dumps."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out: dict[str, Any] = {}
        if hasattr(obj, 'KIND'):
            out['kind'] = obj.KIND
        for f in dataclasses.fields(obj):
            out[f.name] = to_dict(getattr(obj, f.name))
        return out
    if isinstance(obj, tuple):
        return [to_dict(v) for v in obj]
    if isinstance(obj, float) and math.isinf(obj):
        return 'inf' if obj > 0 else '-inf'
    return obj


class Leaf(typing.NamedTuple):
    """One scalar parameter of a record tree, as :func:`walk` yields it."""

    key: str
    value: Any
    typ: Any
    meta: Mapping[str, Any]


def walk(obj: Any, path: str = '') -> Iterator[Leaf]:
    """Yield every scalar parameter of a record tree with its dotted key and metadata.

    Nested records recurse; tuples (lists of records or vectors) are yielded whole.
    """
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        key = f'{path}.{f.name}' if path else f.name
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            yield from walk(value, key)
        else:
            yield Leaf(key, value, hints[f.name], f.metadata)


def deep_merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """Merge ``over`` into a copy of ``base``; mappings merge, everything else replaces.

    A tagged record whose ``kind`` changes is replaced whole (a sin reference's omega must not
    leak into an exp reference).
    """
    out = dict(base)
    for k, v in over.items():
        old = out.get(k)
        if (isinstance(v, Mapping) and isinstance(old, Mapping)
                and v.get('kind', old.get('kind')) == old.get('kind')):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def set_dotted(data: dict[str, Any], key: str, value: Any) -> None:
    """Set ``a.b.c`` in a nested dict, creating mappings on the way."""
    parts = key.split('.')
    if not all(parts):
        raise ConfigError(key, 'malformed key')
    node = data
    for p in parts[:-1]:
        nxt = node.get(p)
        if not isinstance(nxt, dict):
            nxt = {} if nxt is None else nxt
            if not isinstance(nxt, dict):
                raise ConfigError(key, f'{p} is not a section')
            node[p] = nxt
        node = nxt
    node[parts[-1]] = value
