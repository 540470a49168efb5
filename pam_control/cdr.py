"""CDR serialisation of rclpy messages in Python, byte for byte what DDS delivers.

Why not ``rclpy.serialization.serialize_message``: with the Jazzy wheels it returns the buffer
of Fast DDS's size *estimate*, not of the data: trailing bytes past the message (rosbags, and
so ``pam-report``, refuse such a bag: "CDR message size mismatch") and alignment padding left
as uninitialised heap memory (bags that differ from run to run and carry stray memory). This
module writes what a DDS raw subscription receives (checked against it in the tests): the
encapsulation header of little-endian plain CDR (``00 01 00 00``), each primitive aligned to
its size (at most 8) from the start of the payload, strings as a uint32 length with the
terminating NUL, sequences as a uint32 count, an empty structure as one byte, no trailing
padding. Used by the composed loop's intra-process delivery for raw subscriptions (the
recorder). Wide strings are not supported (no message of the package has one).
"""

from __future__ import annotations

import importlib
import struct
from array import array
from typing import Any, Callable

from rosidl_parser.definition import (AbstractSequence, AbstractString, AbstractWString, Array,
                                      BasicType, NamespacedType)

_HEADER = b'\x00\x01\x00\x00'
#: rosidl basic type -> (struct code, size)
_BASIC = {'boolean': ('?', 1), 'octet': ('c', 1), 'char': ('B', 1), 'uint8': ('B', 1),
          'int8': ('b', 1), 'uint16': ('H', 2), 'int16': ('h', 2), 'uint32': ('I', 4),
          'int32': ('i', 4), 'uint64': ('Q', 8), 'int64': ('q', 8), 'float': ('f', 4),
          'double': ('d', 8)}
_U32 = struct.Struct('<I')
_ZEROS = bytes(8)
_little = array('H', [1]).tobytes() == b'\x01\x00'

Writer = Callable[[Any, bytearray], None]
_plans: dict[type, Writer] = {}


def serialize(msg: Any) -> bytes:
    """``msg`` (an rclpy message) as the CDR bytes a DDS raw subscription would receive."""
    out = bytearray(_HEADER)
    plan(type(msg))(msg, out)
    return bytes(out)


def _pad(out: bytearray, n: int) -> None:
    r = (len(out) - 4) % n           # aligned from the start of the payload
    if r:
        out += _ZEROS[:n - r]


def plan(cls: type) -> Writer:
    """The writer of one message class (made once, cached)."""
    w = _plans.get(cls)
    if w is None:
        w = _plans[cls] = _struct_writer(cls)
    return w


def _struct_writer(cls: type) -> Writer:
    names = list(cls.get_fields_and_field_types())
    types = cls.SLOT_TYPES
    if not names:
        def empty(_msg: Any, out: bytearray) -> None:
            out += b'\x00'           # structure_needs_at_least_one_member
        return empty
    fields = [('_' + n, _writer(t)) for n, t in zip(names, types)]

    def write(msg: Any, out: bytearray) -> None:
        for slot, w in fields:
            w(getattr(msg, slot), out)
    return write


def _nested_class(t: NamespacedType) -> type:
    return getattr(importlib.import_module('.'.join(t.namespaces)), t.name)


def _writer(t: Any) -> Writer:
    if isinstance(t, BasicType):
        code, size = _BASIC[t.typename]
        st = struct.Struct('<' + code)

        def basic(v: Any, out: bytearray) -> None:
            _pad(out, size)
            out += st.pack(v)
        return basic
    if isinstance(t, AbstractWString):
        raise NotImplementedError('wide strings are not supported')
    if isinstance(t, AbstractString):
        def string(v: str, out: bytearray) -> None:
            b = v.encode('utf-8')
            _pad(out, 4)
            out += _U32.pack(len(b) + 1)
            out += b
            out += b'\x00'
        return string
    if isinstance(t, NamespacedType):
        cls = _nested_class(t)

        def nested(v: Any, out: bytearray) -> None:
            plan(cls)(v, out)
        return nested
    if isinstance(t, (AbstractSequence, Array)):
        counted = isinstance(t, AbstractSequence)
        vt = t.value_type
        if isinstance(vt, BasicType):
            code, size = _BASIC[vt.typename]

            def basics(v: Any, out: bytearray) -> None:
                n = len(v)
                if counted:
                    _pad(out, 4)
                    out += _U32.pack(n)
                if n:
                    _pad(out, size)
                    if code == 'c':               # octets: bytes, or a list of 1-byte bytes
                        out += v if isinstance(v, (bytes, bytearray)) else b''.join(v)
                    elif _little and isinstance(v, array) and v.itemsize == size:
                        out += v.tobytes()
                    else:
                        out += struct.pack(f'<{n}{code}', *v)
            return basics
        each = _writer(vt)

        def items(v: Any, out: bytearray) -> None:
            if counted:
                _pad(out, 4)
                out += _U32.pack(len(v))
            for x in v:
                each(x, out)
        return items
    raise NotImplementedError(f'no CDR writer for {t!r}')
