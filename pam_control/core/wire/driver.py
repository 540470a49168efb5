"""valve_driver's loop, without ROS: plant_sim's contract in front of a valve board.

:class:`DriverLoop` is :class:`~pam_control.core.plant.plant_loop.PlantLoop` (the command checks,
the host's watchdog, the lockstep steps, the statistics) with the joint replaced by a board behind
a :class:`ValveBackend`: each period one request (the voltage, or a read before the first command)
and one reply (the encoder count, the voltage applied, the board's time and status). x1 is the
count times 2 pi / counts_per_rev, x2 the filtered backward difference of the counts
(core.plant.rig.Encoder), as plant_sim's encoder model computes them.

The line's faults are counted and shown on /diagnostics. Nothing is published from a frame that
failed decoding (core.wire.protocol drops it). A reply that does not come is a missed period; no
valid reply for ``reply_timeout`` is an ERROR: the safe voltage is sent until a reply, and then a
fresh command, come. A line that fails (a disconnect) is an ERROR: it is reopened every
``reconnect_interval``, and the board configured again, without a restart. A board that has
reset (its CONFIGURED flag gone) is configured again, at the safe voltage until a fresh command.
"""

from __future__ import annotations

import abc
import dataclasses
import math
import os
import select
import time
from collections.abc import Callable
from typing import Any

from pam_control.core.wire import protocol as proto
from pam_control.core.base import Log
from pam_control.core.errors import ConfigError
from pam_control.core.plant.model import PlantConfig
from pam_control.core.plant.plant_loop import PlantLoop, pace
from pam_control.core.plant.rig import Encoder
from pam_control.core.config.settings import DriverSettings


class BackendError(RuntimeError):
    """The line to the board is down (a disconnect, a device that cannot be opened)."""


@dataclasses.dataclass(frozen=True)
class Reading:
    """One reply of the board."""

    count: int            # the encoder's count
    applied: float        # the voltage the board applies [V]
    time_s: float         # the board's time [s], unwrapped
    status: int           # core.wire.protocol's status flags
    bad_frames: int       # frames the board has dropped (wrapping u16)
    seq: int = 0          # the request it answers


class ValveBackend(abc.ABC):
    """How a driver reaches its valve and encoder: a serial board (:class:`SerialBackend`), or
    a DAQ card, a CAN bus... one file each. ``counters`` holds the line's fault counts."""

    def __init__(self) -> None:
        self.counters: dict[str, int] = {'bad_frames': 0, 'missed_replies': 0,
                                         'stale_replies': 0}

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the line (BackendError if it cannot be)."""

    @abc.abstractmethod
    def configure(self, safe_voltage: float, watchdog_timeout: float, u_max: float,
                  timeout: float) -> Reading | None:
        """Set the board's safe voltage, watchdog timeout [s] and voltage bound; its reply."""

    @abc.abstractmethod
    def exchange(self, voltage: float | None, timeout: float) -> Reading | None:
        """Set the voltage (None: read only, the board's watchdog not fed) and read the state
        that answers it; None when no valid reply came within timeout [s]; BackendError when
        the line is down."""

    @abc.abstractmethod
    def close(self) -> None:
        """Close the line (idempotent)."""

    def describe(self) -> str:
        return type(self).__name__


class SerialBackend(ValveBackend):
    """A board on a serial line, speaking core.wire.protocol (pyserial opens and sets the line up;
    the frames are read and written on its file descriptor)."""

    def __init__(self, port: str, baud: int = 921600) -> None:
        super().__init__()
        self.port, self.baud = port, baud
        self._ser: Any = None
        self._fd = -1
        self._seq = 0
        self._reader = proto.FrameReader()
        self._errors_seen = 0
        self._time_wraps = 0
        self._last_us: int | None = None

    def describe(self) -> str:
        return f'serial {self.port} at {self.baud} baud'

    def connect(self) -> None:
        import serial                       # pyserial: only the serial backend needs it
        self.close()
        try:
            ser = serial.Serial(self.port, self.baud, timeout=0, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as e:
            raise BackendError(f'{self.port}: {e}') from None
        self._ser, self._fd = ser, ser.fileno()
        try:
            ser.reset_input_buffer()
        except (serial.SerialException, OSError, ValueError, AttributeError):
            pass
        self._reader.reset()
        self._last_us = None
        self._write(b'\x00')                # a delimiter: the board resynchronises on it

    def close(self) -> None:
        if self._ser is not None:
            try:
                self._ser.close()
            except Exception:       # a line that is gone may fail to close: it is closed
                pass
        self._ser, self._fd = None, -1

    def _write(self, data: bytes) -> None:
        if self._fd < 0:
            raise BackendError('the line is not open')
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(self._fd, view):]
        except OSError as e:
            raise BackendError(f'{self.port}: write: {e}') from None

    def _request(self, msg: proto.Message, timeout: float) -> Reading | None:
        self._write(proto.encode(msg))
        end = time.monotonic() + timeout
        seq = msg.seq
        while True:
            left = end - time.monotonic()
            if left <= 0.0:
                self.counters['missed_replies'] += 1
                return None
            try:
                ready, _, _ = select.select([self._fd], [], [], left)
                if not ready:
                    continue
                data = os.read(self._fd, 4096)
            except OSError as e:
                raise BackendError(f'{self.port}: read: {e}') from None
            if not data:
                raise BackendError(f'{self.port}: the line was closed')
            found: proto.State | None = None
            for m in self._reader.feed(data):
                if isinstance(m, proto.State) and m.seq == seq and found is None:
                    found = m
                else:                   # a late reply to an earlier request, or not a reply
                    self.counters['stale_replies'] += 1
            self.counters['bad_frames'] += self._reader.errors - self._errors_seen
            self._errors_seen = self._reader.errors
            if found is not None:
                return self._reading(found)

    def _reading(self, m: proto.State) -> Reading:
        if self._last_us is not None and m.time_us < self._last_us and \
                self._last_us - m.time_us > 0x80000000:
            self._time_wraps += 1           # the u32 of microseconds wrapped (71.6 min)
        self._last_us = m.time_us
        return Reading(count=m.count, applied=m.applied,
                       time_s=1e-6 * (m.time_us + (self._time_wraps << 32)), status=m.status,
                       bad_frames=m.bad_frames, seq=m.seq)

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFFFF
        return self._seq

    def configure(self, safe_voltage: float, watchdog_timeout: float, u_max: float,
                  timeout: float) -> Reading | None:
        self._time_wraps, self._last_us = 0, None    # a configured board's time starts anew
        return self._request(proto.Configure(self._next_seq(), safe_voltage,
                                             int(round(watchdog_timeout * 1e6)), u_max), timeout)

    def exchange(self, voltage: float | None, timeout: float) -> Reading | None:
        seq = self._next_seq()
        msg = proto.ReadState(seq) if voltage is None else proto.SetVoltage(seq, voltage)
        return self._request(msg, timeout)


class DriverLoop(PlantLoop):
    """plant_sim's loop with a board in place of the simulated joint.

    Args:
        plant_cfg: the plant the driver serves (its u_M and encoder; nothing is integrated).
        settings: valve_driver's settings.
        backend: the board's line.
        log, clock: as PlantLoop's.
    """

    def __init__(self, plant_cfg: PlantConfig, settings: DriverSettings,
                 backend: ValveBackend, *, log: Log | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__(plant_cfg, settings, log=log, clock=clock)
        self.settings: DriverSettings = settings
        cpr = settings.counts_per_rev or plant_cfg.sensor.counts_per_rev
        if cpr <= 0:
            raise ValueError('counts_per_rev is 0 and the scenario has no encoder '
                             "(plant.sensor.counts_per_rev): set the board's counts per "
                             'revolution')
        self.encoder = Encoder(dataclasses.replace(plant_cfg.sensor, counts_per_rev=cpr))
        self.valve = None               # the valve is the board's: no simulated valve line
        self._rig_on = False
        self.backend = backend
        self.reading: Reading | None = None
        self.applied = settings.safe_voltage    # the voltage the board reports applying
        self.applied_stamp = 0                  # ... the stamp of the command it answers
        self.link_up = False
        self.link_lost = False          # up, but no valid reply for reply_timeout
        self._next_connect = 0.0
        self._last_reply = clock()
        self._safe_since = -math.inf    # commands accepted before this are not resumed
        self._sent_stamp = 0            # the stamp of the command last sent
        self.disconnects = self.reconnects = self.device_resets = 0
        self.connect_attempts = 0
        self.device_watchdog_trips = self.reply_losses = 0
        self._device_tripped = False
        self._faults_seen = 0
        self.error = ''                 # why the link is in ERROR ('' when it is not)
        self._ever_up = False           # connected once: a later connect is a reconnect
        self._board_configured = False  # the board's CONFIGURED flag, as last seen
        self.lockstep_lost = 0          # lockstep: steps whose reply was lost (read again)
        self._window_error = ''         # the last error of the report window
        self._waiting_logged = True     # PlantLoop's "the joint rests" is not a board's
        self.log.info('waiting for the first command; the board holds its safe voltage until '
                      'then')

    # -- the line ----------------------------------------------------------------------------
    @property
    def _slow_timeout(self) -> float:
        """How long CONFIGURE and a read outside the loop wait for their reply [s]."""
        return min(max(self.settings.reply_timeout, 0.05), 0.5)

    def connect(self) -> bool:
        """Open and configure the line if it is down and an attempt is due. True when up."""
        if self.link_up:
            return True
        now = self._clock()
        if now < self._next_connect:
            return False
        self._next_connect = now + self.settings.reconnect_interval
        self.connect_attempts += 1
        s = self.settings
        try:
            self.backend.connect()
            r = self.backend.configure(s.safe_voltage, s.device_watchdog_timeout, self.u_M,
                                       self._slow_timeout)
        except BackendError as e:
            self.backend.close()
            self._set_error(f'line down: {e}')
            return False
        if r is None or not r.status & proto.CONFIGURED:
            self.backend.close()
            self._set_error(f'{self.backend.describe()}: the board did not answer CONFIGURE')
            return False
        lockstep = s.mode == 'lockstep'
        if lockstep != bool(r.status & proto.STEP_MODE):
            self.backend.close()
            raise ConfigError(
                'node.mode', f'{s.mode}: the board on {self.backend.describe()} is '
                + ('not in step mode (lockstep needs one period per command: '
                   'pam-fake-device --step)' if lockstep else
                   'in step mode (it integrates one period per request: wall mode needs a '
                   'board on its own clock; drop --step)'))
        was_down, self._ever_up = self._ever_up, True
        self._board_configured = True
        self.link_up, self.link_lost = True, False
        self._last_reply = self._clock()
        self._hold_safe()
        self._got(r)
        if was_down:
            self.reconnects += 1
            self.log.info(f'{self.backend.describe()}: the board is back; the safe voltage until '
                          'a fresh command')
        else:
            self.log.info(f'{self.backend.describe()}: board configured (safe voltage '
                          f'{s.safe_voltage} V, its watchdog {s.device_watchdog_timeout} s)')
        self.error = ''
        return True

    def _hold_safe(self) -> None:
        """The safe voltage until a command newer than the last one applied (a recovery does
        not resume a command from before the fault)."""
        self._safe_since = self._clock()

    def _set_error(self, why: str) -> None:
        if why != self.error:
            self.log.error(f'valve_driver: {why}')
        self.error = self._window_error = why

    def _got(self, r: Reading) -> None:
        """A valid reply."""
        if self.link_lost:
            self.link_lost = False
            self._hold_safe()
            self.error = ''
            self.log.info('valve_driver: replies are back; the safe voltage until a fresh '
                          'command')
        self._last_reply = self._clock()
        tripped = bool(r.status & proto.WATCHDOG)
        if tripped and not self._device_tripped:
            self.device_watchdog_trips += 1
            self.log.warn("valve_driver: the board's watchdog tripped: it applies the safe "
                          'voltage')
        self._device_tripped = tripped
        self.reading = r
        self.applied = r.applied
        self.applied_stamp = self._sent_stamp if not tripped else 0

    def _exchange(self, voltage: float | None, timeout: float) -> bool:
        """One request and its reply; the line's faults handled. True: a new reading."""
        s = self.settings
        try:
            r = self.backend.exchange(voltage, timeout)
        except BackendError as e:
            self.backend.close()
            self.link_up = False
            self.disconnects += 1
            self._next_connect = self._clock() + s.reconnect_interval
            self._set_error(f'line down: {e}; reopening every {s.reconnect_interval} s')
            return False
        if r is None:
            if not self.link_lost and self._clock() - self._last_reply > s.reply_timeout:
                self.link_lost = True
                self.reply_losses += 1
                self._set_error(f'no valid reply for {s.reply_timeout} s; sending the safe '
                                'voltage')
            return False
        if not r.status & proto.CONFIGURED:        # the board restarted: configure it again
            if self._board_configured:             # once per reset, however many tries
                self._board_configured = False
                self.device_resets += 1
                self.log.warn('valve_driver: the board has reset; configuring it again (the '
                              'safe voltage until a fresh command)')
            self._hold_safe()
            try:
                r2 = self.backend.configure(s.safe_voltage, s.device_watchdog_timeout,
                                            self.u_M, self._slow_timeout)
            except BackendError:
                return False
            if r2 is None or not r2.status & proto.CONFIGURED:
                return False
            self._board_configured = True
            r = r2
        self._got(r)
        return True

    def request_voltage(self) -> float | None:
        """What the next request sets: None (a read) before the first command; the safe voltage
        while the replies are lost, and after a recovery until a fresh command; else u."""
        if self.settings.mode == 'lockstep':    # every step steps the board: u, or the safe
            self._sent_stamp = self.u_stamp     # voltage of a step without its command
            return self.u
        if self.v is None:
            return None
        fresh = self._last_cmd > self._safe_since
        if self.link_lost or self.safe or not fresh:
            self._sent_stamp = 0
            return self.settings.safe_voltage
        self._sent_stamp = self.u_stamp
        return self.u

    # -- PlantLoop's joint, replaced ---------------------------------------------------------
    def measure(self, t: float) -> tuple[float, float]:
        """(x1, x2) from the last reading's count at time t."""
        n = self.reading.count if self.reading is not None else 0
        return self.encoder.reading(t, n)

    @property
    def u_valve(self) -> float:
        return self.applied

    def reported(self) -> tuple[float, int]:
        """The voltage the board reports applying, and the stamp of the command it answers."""
        return self.applied, self.applied_stamp

    def effort(self) -> float:
        return float('nan')             # no torque sensor: the node publishes no effort

    def pressures(self) -> tuple[float, float] | None:
        return None

    def advance(self, t: float, h: float, n: int) -> bool:
        """Lockstep: the board (in step mode) integrates the period at the voltage sent,
        waiting for its reply up to ``exchange_timeout`` (0: ``lockstep_timeout``, a loaded
        machine's stall is not a fault here). A reply lost all the same: the step happened on
        the board, so its state is read again (READ_STATE does not step), with an ERROR."""
        s = self.settings
        if not (self.link_up or self.connect()):
            return True
        timeout = s.exchange_timeout or s.lockstep_timeout
        if self._exchange(self.request_voltage(), timeout):
            return True
        self.lockstep_lost += 1
        self.log.error(f'lockstep: no reply to step {self.k} within {timeout} s; reading the '
                       "board's state again")
        for _ in range(3):
            if self.link_up and self._exchange(None, timeout):
                return True
        return True

    def initial_reading(self, timeout: float) -> bool:
        """Before the loop: connect and read until a reading comes (at most timeout [s])."""
        end = self._clock() + timeout
        while self._clock() < end:
            if self.connect() and self._exchange(None, self._slow_timeout):
                return True
            time.sleep(0.01)
        return False

    def run_wall(self, publish: Callable[[], None], running: Callable[[], bool],
                 now_ns: Callable[[], int]) -> None:
        """Wall mode: every publish period, the host's checks (:meth:`tick`), one request and
        its reply, and ``publish`` of a new reading; the line reopened while it is down."""
        s = self.settings
        h = 1.0 / s.publish_rate
        timeout = s.exchange_timeout or 0.8 * h
        deadline = time.monotonic()
        while running():
            if self.link_up or self.connect():
                self.tick(time.monotonic(), now_ns(), h)
                if self._exchange(self.request_voltage(), timeout):
                    self.t = self.reading.time_s if self.reading is not None else self.t
                    publish()
            if s.duration > 0.0 and self.t >= s.duration:
                break
            deadline = pace(deadline, h)

    # -- reports -----------------------------------------------------------------------------
    def faults(self) -> dict[str, int]:
        """Every fault counted: the line's (backend), the link's and the board's."""
        c = dict(self.backend.counters)
        c.update(disconnects=self.disconnects, reconnects=self.reconnects,
                 connect_attempts=self.connect_attempts, lockstep_lost=self.lockstep_lost,
                 device_resets=self.device_resets, reply_losses=self.reply_losses,
                 device_watchdog_trips=self.device_watchdog_trips,
                 device_bad_frames=self.reading.bad_frames if self.reading else 0)
        return c

    def report(self, publish_rate: float) -> tuple[int, str, list[tuple[str, str]]]:
        level, message, values = super().report(publish_rate)
        f = self.faults()
        total = sum(v for k, v in f.items()
                    if k not in ('reconnects', 'connect_attempts', 'device_bad_frames'))
        new, self._faults_seen = total - self._faults_seen, total
        window_error, self._window_error = self._window_error, ''
        values = [(k, v) for k, v in values if k not in ('sim_time_s',)]
        values += [('link', 'down' if not self.link_up else
                    ('no replies' if self.link_lost else 'up')),
                   ('line', self.backend.describe()),
                   ('device_time_s', f'{self.t:.3f}'),
                   ('device_watchdog', 'tripped' if self._device_tripped else 'ok'),
                   ('line_faults_window', str(new))]
        values += [(k, str(v)) for k, v in f.items()]
        if self.error:
            level, message = 2, self.error
        elif window_error:              # an error the window saw, already recovered from
            level, message = 2, f'{window_error} (recovered)'
        elif new and level < 1:
            level, message = 1, f'{new} line faults in the last report window'
        elif self._device_tripped and level < 1:
            level, message = 1, "the board's watchdog has tripped"
        return level, message, values

    def stats(self) -> dict[str, Any]:
        return {**super().stats(), **self.faults(), 'line': self.backend.describe()}
