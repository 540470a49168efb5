"""The emulated valve board without its pseudo-terminal: requests in, replies out, its own
saturation and watchdog, the encoder, step mode's one period a request, and its faults."""

import math

import pytest
from fakes import Clock

from pam_control.core.config.scenario import load_scenario
from pam_control.core.wire import protocol as proto
from pam_control.core.wire.device import ValveBoard


def replies(board, *msgs):
    out = proto.FrameReader().feed(board.receive(b''.join(proto.encode(m) for m in msgs)))
    assert all(isinstance(m, proto.State) for m in out)
    return out


@pytest.fixture
def plant():
    return load_scenario('rig_step').plant


def test_a_board_needs_an_encoder():
    with pytest.raises(ValueError, match='needs an encoder'):
        ValveBoard(load_scenario('physical_sin').plant)


def test_configure_then_a_voltage_clamped_at_u_max_and_a_nan_never_applied(plant):
    b = ValveBoard(plant, clock=Clock())
    (s,) = replies(b, proto.ReadState(1))
    assert s.seq == 1 and not s.status & proto.CONFIGURED and s.applied == 0.0
    (s,) = replies(b, proto.Configure(2, safe_voltage=0.25, watchdog_timeout_us=50_000,
                                      u_max=1.0))
    assert s.status & proto.CONFIGURED and s.applied == 0.25     # not commanded: safe
    (s,) = replies(b, proto.SetVoltage(3, 2.5))
    assert s.applied == 1.0 and s.status & proto.CLAMPED
    (s,) = replies(b, proto.SetVoltage(4, math.nan))
    assert s.applied == 1.0 and s.bad_frames == 1                 # refused, counted
    (s,) = replies(b, proto.Configure(5, math.inf, 50_000, 1.0))
    assert b.safe_voltage == 0.25 and s.bad_frames == 2           # kept its configuration
    assert b.stats.requests == 5 and b.stats.applied == 1


def test_the_watchdog_applies_the_safe_voltage_when_requests_stop(plant):
    clock = Clock()
    b = ValveBoard(plant, clock=clock)
    replies(b, proto.Configure(1, 0.1, 20_000, 1.0), proto.SetVoltage(2, 0.8))
    clock.t += 0.019
    b.tick(clock.t)
    assert b.plant.u == 0.8 and not b.tripped
    clock.t += 0.002
    b.tick(clock.t)
    (s,) = replies(b, proto.ReadState(3))
    assert s.status & proto.WATCHDOG and s.applied == 0.1 and b.stats.watchdog_trips == 1
    (s,) = replies(b, proto.SetVoltage(4, 0.5))                   # a fresh one clears it
    assert not s.status & proto.WATCHDOG and s.applied == 0.5


def test_wall_mode_integrates_at_its_physics_rate_and_does_not_catch_up_after_a_stall(plant):
    clock = Clock()
    b = ValveBoard(plant, clock=clock, physics_rate=1000.0)
    clock.t += 0.0505
    b.tick(clock.t)
    assert b.time_s == pytest.approx(0.050)
    clock.t += 5.0                                                 # this process stalled
    b.tick(clock.t)
    assert b.time_s == pytest.approx(0.051)                        # one tick on, no burst


def test_step_mode_holds_each_voltage_one_period_and_counts_the_encoder(plant):
    b = ValveBoard(plant, step_mode=True, control_rate=1000.0, clock=Clock())
    states = [replies(b, proto.SetVoltage(k, 1.0))[0] for k in range(200)]
    assert [s.time_us for s in states[:3]] == [1000, 2000, 3000] and b.k == 200
    assert all(s.status & proto.STEP_MODE for s in states)
    cpr = plant.sensor.counts_per_rev
    assert states[-1].count == b.encoder.count(b.plant.x1)
    assert states[-1].count != 0 and abs(states[-1].count) < cpr


@pytest.mark.parametrize('kind', ['drop', 'crc', 'late'])
def test_a_fault_spoils_one_reply_and_the_next_is_sound(plant, kind):
    clock = Clock()
    b = ValveBoard(plant, clock=clock, late_s=0.005)
    b.inject(kind)
    raw = b.receive(proto.encode(proto.ReadState(1)))
    reader = proto.FrameReader()
    assert reader.feed(raw) == []
    assert (reader.errors == 1) == (kind == 'crc')
    if kind == 'late':
        assert b.due() == b'' and b.next_due() == pytest.approx(clock.t + 0.005)
        clock.t += 0.006
        assert [m.seq for m in proto.FrameReader().feed(b.due())] == [1]
    assert [s.seq for s in replies(b, proto.ReadState(2))] == [2]


def test_a_reset_boots_the_board_unconfigured_at_its_default_safe_voltage(plant):
    b = ValveBoard(plant, clock=Clock())
    replies(b, proto.Configure(1, 0.3, 20_000, 1.0), proto.SetVoltage(2, 0.9))
    b.inject('reset')
    (s,) = replies(b, proto.ReadState(3))
    assert not s.status & proto.CONFIGURED and s.applied == 0.0 and b.stats.resets == 1
    with pytest.raises(ValueError, match='unknown fault'):
        b.inject('melt')
