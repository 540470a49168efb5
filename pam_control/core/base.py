"""What every loop object shares: the logger it writes to, when two stamps are one step, and the
one conversion between integer nanoseconds and a ROS stamp's (sec, nanosec).

It imports nothing of the package, so any core module can import it.
"""

from __future__ import annotations

import logging
from typing import Any, Protocol

#: nanoseconds in a second
NS_PER_S = 1_000_000_000
#: stamps within this of each other are the same step (both sides round to the nanosecond)
SAME_STEP_NS = 1000


def split_ns(ns: int) -> tuple[int, int]:
    """Integer nanoseconds as a builtin_interfaces Time's or Duration's (sec, nanosec)."""
    return divmod(ns, NS_PER_S)


def s_to_ns(t: float) -> int:
    """Seconds as integer nanoseconds, rounded as every stamp of the package is."""
    return int(round(t * 1e9))


def stamp_ns(st: Any) -> int:
    """A builtin_interfaces Time or Duration (a message, or a rosbags record) in integer
    nanoseconds."""
    return int(st.sec) * NS_PER_S + int(st.nanosec)


def set_stamp(st: Any, ns: int) -> None:
    """Write integer nanoseconds into a builtin_interfaces Time or Duration."""
    st.sec, st.nanosec = divmod(ns, NS_PER_S)


class Log(Protocol):
    """What a loop logs through: an rclpy logger, or :class:`PythonLog`."""

    def info(self, msg: str) -> Any: ...
    def warn(self, msg: str) -> Any: ...
    def error(self, msg: str) -> Any: ...


class PythonLog:
    """:class:`Log` on the standard logging module (the simulator, the tests)."""

    def __init__(self, name: str = 'pam_control.loop') -> None:
        self._log = logging.getLogger(name)

    def info(self, msg: str) -> None:
        self._log.info(msg)

    def warn(self, msg: str) -> None:
        self._log.warning(msg)

    def error(self, msg: str) -> None:
        self._log.error(msg)


def lazy_exports(package: str, table: dict[str, tuple[str, ...]]) -> tuple[Any, Any, list[str]]:
    """A subpackage's re-exports, each imported from its module on first use (PEP 562).

    ``table`` maps a module of ``package`` to the public names it gives. Nothing is imported
    with the package itself, so the subpackages import one another's modules in any order
    without a cycle. Returns the package's ``__getattr__``, ``__dir__`` and ``__all__``.
    """
    where = {name: module for module, names in table.items() for name in names}
    names = sorted(where)

    def __getattr__(name: str) -> Any:
        if name not in where:
            raise AttributeError(f'module {package!r} has no attribute {name!r}')
        import importlib
        return getattr(importlib.import_module(f'{package}.{where[name]}'), name)

    def __dir__() -> list[str]:
        return names

    return __getattr__, __dir__, names
