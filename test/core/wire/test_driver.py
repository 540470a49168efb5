"""valve_driver's loop (core.wire.driver) against the emulated board (core.wire.device) over a real
pseudo-terminal, without ROS: faults, the watchdogs, reconnection, and no bad frame applied or
reported over more than 10 000 injected faults."""

from __future__ import annotations

import dataclasses
import math
import threading
import time

import pytest

from pam_control.core.wire import protocol as proto
from pam_control.core.wire.device import DeviceServer, PtyLink, ValveBoard
from pam_control.core.wire.driver import DriverLoop, SerialBackend
from pam_control.core.config.settings import DriverSettings
from pam_control.core.config.scenario import load_scenario


class Board:
    """The emulated board served on a thread, behind a pty whose link is ``path``."""

    def __init__(self, tmp_path, *, faults=None, record=False, step=False, seed=0):
        sc = load_scenario('rig_sin')
        self.board = ValveBoard(sc.plant, control_rate=sc.sim.control_rate, step_mode=step,
                                record=record, late_s=0.005, seed=seed)
        self.link = PtyLink(tmp_path / 'valve')
        self.path = str(self.link.link)
        self.server = DeviceServer(self.board, self.link, faults=faults, seed=seed,
                                   disconnect_s=0.3)
        self.link.open()
        self._run = True
        self.thread = threading.Thread(target=self.server.serve, args=(lambda: self._run,),
                                       daemon=True)
        self.thread.start()

    def close(self):
        self._run = False
        self.thread.join(5)
        self.link.remove()
        self.server.close()


class Recording(SerialBackend):
    """The serial backend, recording every voltage it sent and every reading it returned."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.sent: list[float] = []
        self.sent_at: list[tuple[float, float]] = []
        self.readings: list = []

    def exchange(self, voltage, timeout):
        if voltage is not None:
            self.sent.append(voltage)
            self.sent_at.append((time.monotonic(), voltage))
        r = super().exchange(voltage, timeout)
        if r is not None:
            self.readings.append(r)
        return r


@pytest.fixture
def sc():
    return load_scenario('rig_sin')


def make_loop(sc, path, **settings):
    s = DriverSettings(port=path, command_input='plain', **settings)
    backend = Recording(path)
    return DriverLoop(sc.plant, s, backend), backend


@pytest.mark.slow
def test_no_bad_frame_is_applied_or_reported_over_10000_faults(tmp_path, sc):
    # every kind of line fault at random, ~1 in 2 requests, both ways: the board applies only
    # voltages the driver sent, and every reading the driver accepted is a state the board sent
    # with that seq (nothing from a frame that failed its CRC, nothing late taken for now)
    dev = Board(tmp_path, faults={'crc': 0.12, 'drop': 0.1, 'late': 0.1, 'garbage': 0.1,
                                  'crc_in': 0.1}, record=True, seed=3)
    lp, backend = make_loop(sc, dev.path, reply_timeout=10.0)
    try:
        assert lp.initial_reading(5.0)
        n = 0
        while sum(dev.board.stats.injected.values()) < 10_500:
            v = 0.37 * math.sin(0.01 * n)
            lp.command_plain(v)
            lp.tick(time.monotonic(), 0, 0.001)
            lp._exchange(lp.request_voltage(), 0.003)
            n += 1
            assert n < 200_000
    finally:
        dev.close()
    injected = dev.board.stats.injected
    assert sum(injected.values()) >= 10_000, injected
    sent = set(backend.sent)
    assert {v for _, why, v in dev.board.applied_log if why == 'set'} <= sent
    assert len(dev.board.applied_log) > 10_000
    for r in backend.readings:
        s = dev.board.sent[r.seq]
        assert (r.count, r.applied, r.status) == (s.count, s.applied, s.status)
    f = lp.faults()
    assert f['bad_frames'] > 1000 and f['missed_replies'] > 1000 and f['stale_replies'] > 100
    assert dev.board.stats.bad_frames > 500          # the requests corrupted on their way in


def test_the_boards_watchdog_applies_the_safe_voltage_when_requests_stop(tmp_path, sc):
    dev = Board(tmp_path, record=True)
    lp, backend = make_loop(sc, dev.path, safe_voltage=0.25, device_watchdog_timeout=0.05)
    try:
        assert lp.initial_reading(5.0)
        lp.command_plain(1.0)
        lp.tick(time.monotonic(), 0, 0.001)
        assert lp._exchange(lp.request_voltage(), 0.05) and lp.applied == 1.0
        t0 = time.monotonic()
        while dev.board.plant.u != 0.25 and time.monotonic() - t0 < 2.0:
            time.sleep(0.001)
        assert lp._exchange(None, 0.05)
    finally:
        dev.close()
    assert dev.board.plant.u == 0.25 and lp.reading.status & proto.WATCHDOG
    # the board's own times: from the voltage set to its watchdog's safe voltage (this thread
    # may hear the reply late on a loaded machine: seen 41 ms from it to the trip)
    t_set = max(t for t, why, _ in dev.board.applied_log if why == 'set')
    t_trip = min(t for t, why, _ in dev.board.applied_log if why == 'watchdog')
    assert 0.05 <= t_trip - t_set < 0.05 + 0.2   # the timeout, plus a loaded machine's tick
    assert lp.device_watchdog_trips == 1



def test_the_report_on_a_rig_scenario_has_the_boards_voltage_and_no_simulated_valve(tmp_path,
                                                                                   sc):
    # rig_sin has a valve line, but a driver's valve is the board's: its report gives what the
    # board applies (seen: the report read the simulated valve line, None in a driver, and
    # valve_driver ended on its first /diagnostics)
    dev = Board(tmp_path)
    lp, _ = make_loop(sc, dev.path)
    try:
        assert lp.initial_reading(5.0)
        lp.command_plain(0.5)
        lp.tick(time.monotonic(), 0, 0.001)
        assert lp._exchange(lp.request_voltage(), 0.05)
        level, _, values = lp.report(1000.0)
    finally:
        dev.close()
    values = dict(values)
    assert 'valve_output_voltage' not in values and 'muscle_pressures_MPa' not in values
    assert float(values['applied_voltage']) == lp.u and lp.u_valve == lp.applied == 0.5

def run_wall(lp, seconds, on_period=None):
    t0 = time.monotonic()
    k = {'n': 0}

    def running():
        k['n'] += 1
        if on_period is not None:
            on_period(k['n'], time.monotonic() - t0)
        return time.monotonic() - t0 < seconds
    published = []
    lp.run_wall(lambda: published.append((time.monotonic() - t0, lp.reading)), running,
                time.time_ns)
    return published


@pytest.mark.parametrize('kind', ['drop', 'crc', 'late', 'garbage', 'crc_in'])
def test_replies_that_stop_are_an_error_and_the_safe_voltage_until_a_fresh_command(
        tmp_path, sc, kind):
    # 200 consecutive faults of one kind (0.2 s at 1 kHz): the replies stop; past
    # reply_timeout the driver is in ERROR and sends the safe voltage; when replies come back
    # it holds the safe voltage until a command newer than the recovery, then resumes
    dev = Board(tmp_path)
    lp, backend = make_loop(sc, dev.path, safe_voltage=0.1, reply_timeout=0.02,
                            watchdog_timeout=5.0)
    seen = {}

    def on_period(n, t):
        if t < 0.3 or t > 1.0:
            lp.command_plain(0.8)
        if 'fault' not in seen and t > 0.3:
            seen['fault'] = t
            dev.server.command(f'{kind} 200')
        if lp.error and 'error' not in seen:
            seen['error'], seen['error_at'] = t, time.monotonic()
        if 'error' in seen and not lp.error and 'back' not in seen:
            seen['back'], seen['back_at'] = t, time.monotonic()
    try:
        assert lp.initial_reading(5.0)
        pub = run_wall(lp, 1.4, on_period)
    finally:
        dev.close()
    assert 'error' in seen and 'back' in seen, (seen, lp.faults())
    assert seen['error'] - seen['fault'] < 0.02 + 0.2     # reply_timeout, and a margin
    # once at least (garbage kills the reply after it only where it ends without a delimiter,
    # so a few get through; and a loaded machine can stall this process past reply_timeout)
    assert lp.reply_losses >= 1
    # while lost, the safe voltage is sent (the period that raised the error sent its command)
    lost = [v for t, v in backend.sent_at if seen['error_at'] < t < seen['back_at']]
    assert lost and set(lost) == {0.1}, lost[:5]
    # and after, held until a fresh command
    held = [r.applied for t, r in pub if seen['back'] < t < 1.0]
    assert held and all(a == 0.1 for a in held), held[:5]
    assert pub[-1][1].applied == 0.8                    # fresh commands from 1.0 s resumed


def test_a_disconnect_is_an_error_then_recovered_without_a_restart(tmp_path, sc):
    dev = Board(tmp_path, record=True)
    lp, backend = make_loop(sc, dev.path, safe_voltage=0.1, reconnect_interval=0.05,
                            watchdog_timeout=5.0)
    seen = {}

    def on_period(n, t):
        lp.command_plain(0.5)
        if 'cut' not in seen and t > 0.3:
            seen['cut'], seen['cut_at'] = t, time.monotonic()
            dev.server.command('disconnect 0.3')
        if not lp.link_up and 'down' not in seen:
            seen['down'] = t
        if 'down' in seen and lp.link_up and 'up' not in seen:
            seen['up'], seen['up_at'] = t, time.monotonic()
    try:
        assert lp.initial_reading(5.0)
        pub = run_wall(lp, 1.5, on_period)
    finally:
        dev.close()
    assert lp.disconnects == 1 and lp.reconnects == 1, lp.faults()
    # reopened at a bounded rate: one attempt per reconnect_interval (0.05 s) of the 0.3 s cut,
    # the first one at start
    assert 2 <= lp.connect_attempts <= 1 + 0.3 / 0.05 + 2, lp.connect_attempts
    assert seen['down'] - seen['cut'] < 0.2
    # the board comes back at 0.6 s: the driver is up within the reconnect interval, and the
    # loop resumes (a reading at the commanded voltage) within 1 s
    assert seen['up'] - (seen['cut'] + 0.3) < 0.05 + 0.4
    resumed = [t for t, r in pub if t > seen['up'] and r.applied == 0.5]
    assert resumed and resumed[0] - (seen['cut'] + 0.3) < 1.0
    # the board's own watchdog took it to its safe voltage while it was cut off (a loaded
    # machine that stalls this loop past the board's timeout trips it once more: seen, -n 3)
    trips = [t for t, why, _ in dev.board.applied_log if why == 'watchdog']
    assert any(seen['cut_at'] < t < seen['up_at'] for t in trips), (trips, seen)


def test_a_board_reset_is_configured_again(tmp_path, sc):
    dev = Board(tmp_path)
    lp, backend = make_loop(sc, dev.path, safe_voltage=0.1, watchdog_timeout=5.0)
    seen = {}

    def on_period(n, t):
        if t < 0.3 or t > 0.6:
            lp.command_plain(0.5)
        if 'reset' not in seen and t > 0.3:
            seen['reset'] = t
            dev.server.command('reset')
    try:
        assert lp.initial_reading(5.0)
        pub = run_wall(lp, 0.9, on_period)
    finally:
        dev.close()
    assert lp.device_resets == 1 and dev.board.configured
    assert dev.board.safe_voltage == 0.1
    held = [r.applied for t, r in pub if seen['reset'] + 0.05 < t < 0.6]
    assert held and set(held) == {0.1}
    assert pub[-1][1].applied == 0.5


def test_a_driver_without_a_port_or_encoder_is_refused(tmp_path, sc):
    with pytest.raises(ValueError, match='counts_per_rev'):
        DriverLoop(load_scenario('case1_sin').plant, DriverSettings(port='x'),
                   SerialBackend('x'))
    lp = DriverLoop(sc.plant, DriverSettings(port=str(tmp_path / 'none'),
                                             reconnect_interval=0.05), SerialBackend(
        str(tmp_path / 'none')))
    assert not lp.initial_reading(0.2)
    assert 'line down' in lp.error and 'none' in lp.error
    assert dataclasses.replace(lp.settings).reconnect_interval == 0.05


@pytest.mark.parametrize('step', [False, True])
def test_a_board_in_the_wrong_mode_is_a_configuration_error(tmp_path, sc, step):
    from pam_control.core.errors import ConfigError
    dev = Board(tmp_path, step=step)
    s = DriverSettings(port=dev.path, mode='wall' if step else 'lockstep')
    lp = DriverLoop(sc.plant, s, SerialBackend(dev.path))
    try:
        with pytest.raises(ConfigError, match='step mode'):
            lp.initial_reading(2.0)
    finally:
        dev.close()
