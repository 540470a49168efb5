"""core.wire.protocol: round trips, every single-bit corruption detected, resynchronisation after
garbage (property tests), and the baud rate a 1 kHz loop needs."""

from __future__ import annotations

import struct
import zlib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pam_control.core.wire import protocol as proto

u16 = st.integers(0, 0xFFFF)
volts = st.floats(allow_nan=False, width=64)
messages = st.one_of(
    st.builds(proto.SetVoltage, u16, volts),
    st.builds(proto.ReadState, u16),
    st.builds(proto.Configure, u16, volts, st.integers(0, 0xFFFFFFFF), volts),
    st.builds(proto.State, u16, st.integers(-2**31, 2**31 - 1), volts,
              st.integers(0, 0xFFFFFFFF), u16, u16))


@given(messages)
def test_round_trip(m):
    frame = proto.encode(m)
    assert frame.endswith(b'\x00') and b'\x00' not in frame[:-1]
    assert len(frame) <= proto.MAX_FRAME
    assert proto.decode(frame[:-1]) == m
    assert proto.FrameReader().feed(frame) == [m]


@given(st.binary(max_size=600))
def test_cobs_round_trip_on_any_bytes(data):
    enc = proto.cobs_encode(data)
    assert b'\x00' not in enc and proto.cobs_decode(enc) == data


@settings(max_examples=60)
@given(messages, messages)
def test_every_single_bit_corruption_is_detected(m, after):
    # each bit of the frame, delimiter included, flipped in turn: the corrupted frame never
    # yields a message; the frame after it decodes (or, when the flip destroyed the delimiter
    # and the two ran together, the one after that: nothing in between is invented)
    frame = proto.encode(m)
    nxt, last = proto.encode(after), proto.encode(proto.ReadState(7))
    for i in range(8 * len(frame)):
        bad = bytearray(frame)
        bad[i // 8] ^= 1 << (i % 8)
        reader = proto.FrameReader()
        got = reader.feed(bytes(bad) + nxt + last)
        assert got[-1] == proto.ReadState(7)
        assert got[:-1] in ([after], []), (i, got)
        assert reader.errors >= 1
        if got[:-1] == []:          # only a lost delimiter may take the next frame with it
            assert i // 8 == len(frame) - 1, i


@given(st.binary(min_size=1, max_size=300), messages)
def test_resynchronises_after_garbage(garbage, m):
    # garbage, then a delimiter (a driver sends one after an error), then frames: every frame
    # after the delimiter decodes, in any chunking of the stream
    stream = garbage + b'\x00' + proto.encode(m) + proto.encode(m)
    reader = proto.FrameReader()
    out = []
    for i in range(0, len(stream), 7):
        out += reader.feed(stream[i:i + 7])
    assert out[-2:] == [m, m] and len(out) <= 2 + garbage.count(0)


def test_garbage_without_a_delimiter_is_dropped_and_counted():
    reader = proto.FrameReader()
    assert reader.feed(b'\x55' * 3 * proto.MAX_FRAME) == []
    assert reader.errors == 1 and 'garbage' in reader.last_error
    m = proto.SetVoltage(3, 1.5)
    assert reader.feed(b'\x00' + proto.encode(m)) == [m]      # the next delimiter resyncs


@pytest.mark.parametrize('cut', [1, 5, 9])
def test_a_frame_cut_short_fails_its_length(cut):
    # a prefix with a valid CRC over itself still fails: each type has one length
    payload = struct.pack('<BH', proto.SET_VOLTAGE, 1) + b'\x01' * (8 - cut)
    frame = proto.cobs_encode(payload + struct.pack('<I', zlib.crc32(payload)))
    with pytest.raises(proto.ProtocolError, match='not 15'):
        proto.decode(frame)


def test_unknown_type_and_bad_cobs_are_refused_with_the_reason():
    with pytest.raises(proto.ProtocolError, match='unknown message type'):
        proto.decode(proto.cobs_encode(b'\x55\x01\x00' + b'\x00' * 4))
    with pytest.raises(proto.ProtocolError, match='runs past'):
        proto.decode(b'\x09\x01\x02')
    with pytest.raises(TypeError):
        proto.encode('set 1 V')      # type: ignore[arg-type]


def test_the_baud_rate_of_a_1_khz_loop():
    # SET_VOLTAGE (17 bytes on the wire) and its STATE (29 bytes): 460 bits a period; within
    # half of a 1 ms period at 921600 baud, not at 460800
    assert proto.ROUND_TRIP_BYTES == 46
    assert proto.min_baud(1000.0) <= 921600 < proto.min_baud(1000.0) * 2
    assert proto.min_baud(1000.0) > 460800
