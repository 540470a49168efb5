"""The serial protocol between valve_driver and a valve board (docs/protocol.md), without ROS.

One request and one reply per control period. A frame on the wire is

    COBS( type:u8 | seq:u16 | body | crc:u32 ) 0x00

little-endian, with the CRC-32 of IEEE 802.3 (zlib's) over type, seq and body. COBS (Cheshire
and Baker, 1999) leaves 0x00 only as the delimiter, so a reader resynchronises on the next 0x00
after any garbage. Every type has a fixed length: a frame cut short or run together with the next
one (a lost or an invented delimiter) fails the length check whatever its CRC.

Requests (host to board), each answered by one ``STATE`` with the request's seq:

- ``SET_VOLTAGE`` (0x01): the valve voltage [V, f64]. Feeds the board's watchdog.
- ``READ_STATE`` (0x02): nothing; the state without commanding (it does not feed the watchdog).
- ``CONFIGURE`` (0x03): the safe voltage [V, f64], the watchdog timeout [us, u32] and the
  board's voltage bound u_max [V, f64] (its saturation (12)).

Reply (board to host):

- ``STATE`` (0x81): the encoder count [i32], the voltage applied [V, f64], the board's time
  [us, u32, wrapping], the status flags [u16] and the count of bad frames the board has dropped
  [u16, wrapping].
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from typing import Union

SET_VOLTAGE = 0x01
READ_STATE = 0x02
CONFIGURE = 0x03
STATE = 0x81

#: status flags of ``STATE``
WATCHDOG = 0x0001       #: the board's watchdog has tripped: it applies its safe voltage
CONFIGURED = 0x0002     #: a CONFIGURE was accepted since the board (re)started
CLAMPED = 0x0004        #: the last voltage set was beyond u_max and was clamped
STEP_MODE = 0x0008      #: the board is an emulator in step mode (one period per request)

_HEAD = struct.Struct('<BH')
_CRC = struct.Struct('<I')
_BODY = {
    SET_VOLTAGE: struct.Struct('<d'),
    READ_STATE: struct.Struct('<'),
    CONFIGURE: struct.Struct('<dId'),
    STATE: struct.Struct('<idIHH'),
}
#: the payload's length (type, seq, body, CRC) of each type
LENGTH = {t: _HEAD.size + b.size + _CRC.size for t, b in _BODY.items()}
#: the longest encoded frame, delimiter included (COBS adds one byte per 254, and one)
MAX_FRAME = max(LENGTH.values()) + 2
#: bytes on the wire per control period: SET_VOLTAGE and its STATE, delimiters included
ROUND_TRIP_BYTES = LENGTH[SET_VOLTAGE] + 2 + LENGTH[STATE] + 2


@dataclass(frozen=True)
class SetVoltage:
    seq: int
    voltage: float


@dataclass(frozen=True)
class ReadState:
    seq: int


@dataclass(frozen=True)
class Configure:
    seq: int
    safe_voltage: float
    watchdog_timeout_us: int
    u_max: float


@dataclass(frozen=True)
class State:
    seq: int
    count: int
    applied: float
    time_us: int
    status: int
    bad_frames: int


Message = Union[SetVoltage, ReadState, Configure, State]


class ProtocolError(ValueError):
    """A frame that fails decoding: its reason in the message."""


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode data (no delimiter)."""
    out = bytearray(b'\x00')
    code_at, code = 0, 1
    for byte in data:
        if byte:
            out.append(byte)
            code += 1
            if code < 0xFF:
                continue
        out[code_at] = code     # a zero, or a full block of 254: a new code byte
        code_at, code = len(out), 1
        out.append(0)
    out[code_at] = code
    return bytes(out)


def cobs_decode(enc: bytes) -> bytes:
    """Decode a COBS block sequence (no delimiter); ProtocolError if it is not one."""
    out = bytearray()
    i, n = 0, len(enc)
    while i < n:
        code = enc[i]
        if code == 0:
            raise ProtocolError('COBS: a zero inside the frame')
        end = i + code
        if end > n:
            raise ProtocolError('COBS: a block runs past the frame')
        out += enc[i + 1:end]
        i = end
        if code < 0xFF and i < n:
            out.append(0)
    return bytes(out)


def encode(msg: Message) -> bytes:
    """The frame of msg on the wire, delimiter included."""
    if isinstance(msg, SetVoltage):
        t, body = SET_VOLTAGE, _BODY[SET_VOLTAGE].pack(msg.voltage)
    elif isinstance(msg, ReadState):
        t, body = READ_STATE, b''
    elif isinstance(msg, Configure):
        t, body = CONFIGURE, _BODY[CONFIGURE].pack(msg.safe_voltage, msg.watchdog_timeout_us,
                                                    msg.u_max)
    elif isinstance(msg, State):
        t, body = STATE, _BODY[STATE].pack(msg.count, msg.applied, msg.time_us, msg.status,
                                           msg.bad_frames)
    else:
        raise TypeError(f'not a protocol message: {msg!r}')
    payload = _HEAD.pack(t, msg.seq & 0xFFFF) + body
    return cobs_encode(payload + _CRC.pack(zlib.crc32(payload))) + b'\x00'


def decode(frame: bytes) -> Message:
    """The message of one frame (its bytes between delimiters); ProtocolError with the reason
    when it fails COBS, its type, its length or its CRC."""
    payload = cobs_decode(frame)
    if len(payload) < _HEAD.size + _CRC.size:
        raise ProtocolError(f'frame too short ({len(payload)} bytes)')
    t = payload[0]
    want = LENGTH.get(t)
    if want is None:
        raise ProtocolError(f'unknown message type 0x{t:02x}')
    if len(payload) != want:
        raise ProtocolError(f'type 0x{t:02x}: {len(payload)} bytes, not {want}')
    (crc,) = _CRC.unpack_from(payload, want - _CRC.size)
    if zlib.crc32(payload[:want - _CRC.size]) != crc:
        raise ProtocolError('CRC mismatch')
    seq = _HEAD.unpack_from(payload)[1]
    vals = _BODY[t].unpack_from(payload, _HEAD.size)
    if t == SET_VOLTAGE:
        return SetVoltage(seq, *vals)
    if t == READ_STATE:
        return ReadState(seq)
    if t == CONFIGURE:
        return Configure(seq, *vals)
    return State(seq, *vals)


class FrameReader:
    """Frames out of a byte stream: :meth:`feed` bytes as they come, get the messages decoded
    and the count of frames that failed (``errors``, the last reason in ``last_error``). A
    run of bytes longer than any frame without a delimiter is garbage: dropped, counted, and
    the reader waits for the next delimiter (it resynchronises)."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._skipping = False
        self.errors = 0
        self.last_error = ''

    def feed(self, data: bytes) -> list[Message]:
        out: list[Message] = []
        buf = self._buf
        buf += data
        while True:
            i = buf.find(0)
            if i < 0:
                if len(buf) > MAX_FRAME:         # no frame is that long: garbage
                    if not self._skipping:
                        self._fail('garbage: no delimiter within the longest frame')
                    self._skipping = True
                    del buf[:]
                break
            chunk = bytes(buf[:i])
            del buf[:i + 1]
            if self._skipping:          # the end of the garbage: frames start after it
                self._skipping = False
                continue
            if not chunk:               # an empty frame: a delimiter sent to resynchronise
                continue
            try:
                out.append(decode(chunk))
            except ProtocolError as e:
                self._fail(str(e))
        return out

    def _fail(self, reason: str) -> None:
        self.errors += 1
        self.last_error = reason

    def reset(self) -> None:
        """Forget a partial frame (after a reconnect)."""
        del self._buf[:]
        self._skipping = False


def min_baud(rate_hz: float, margin: float = 2.0) -> float:
    """The baud rate (8N1: 10 bits a byte) for one round trip a period at rate_hz, with the
    round trip taking at most 1 / margin of the period (a request and its reply in sequence)."""
    return ROUND_TRIP_BYTES * 10 * rate_hz * margin
