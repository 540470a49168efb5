"""A valve board, emulated: the serial protocol (core.wire.protocol) before the plant, without ROS.

:class:`ValveBoard` is what a microcontroller board with a DAC and an encoder input does, run on
the plant model of a scenario (the real-rig effects of core.plant.rig included): it decodes
requests, applies the voltage through its own saturation and watchdog, counts the encoder and
replies with its state. pam-fake-device puts it behind a pseudo-terminal (:class:`PtyLink`).

Two clocks:

- *wall*: the board integrates the joint at ``physics_rate`` against its own clock, as a board
  does; a request is answered at once with the state of the last tick;
- *step*: each ``SET_VOLTAGE`` holds the voltage for one control period of the scenario
  (``substeps`` RK4 steps, the offline simulator's integration) and is answered with the state
  after it, so a lockstep loop through the board equals the offline run, the counts included.

Faults are injected on command (:meth:`ValveBoard.inject`): a reply with a flipped bit
(``crc``), a reply not sent (``drop``) or sent late (``late``), garbage on the line
(``garbage``), a request corrupted on its way in (``crc_in``), a reset of the board (``reset``)
and, by the link, a disconnect (``disconnect``).
"""

from __future__ import annotations

import dataclasses
import heapq
import select
import math
import os
import random
import time
import tty
from collections.abc import Callable
from pathlib import Path

from pam_control.core.wire import protocol as proto
from pam_control.core.base import PythonLog
from pam_control.core.plant.model import PlantConfig, sat
from pam_control.core.plant.plant_loop import PlantLoop
from pam_control.core.plant.rig import Encoder
from pam_control.core.config.settings import PlantSimSettings

#: faults :meth:`ValveBoard.inject` knows, with what each does
FAULTS = {
    'crc': 'the next replies go out with one bit flipped (their CRC fails)',
    'drop': 'the next replies are not sent',
    'late': 'the next replies are sent late_s late',
    'garbage': 'bursts of 1-64 random bytes go on the line',
    'crc_in': 'the next requests are corrupted by one bit on their way in',
    'reset': 'the board restarts: unconfigured, at its default safe voltage, its time from 0',
    'disconnect': 'the line is closed for disconnect_s, then a new one is opened (the link)',
}
#: a board's defaults before CONFIGURE, and after a reset
DEFAULT_SAFE_VOLTAGE = 0.0
DEFAULT_WATCHDOG_S = 0.1


@dataclasses.dataclass
class BoardStats:
    requests: int = 0           # valid requests decoded
    bad_frames: int = 0         # frames that failed decoding (dropped, counted)
    applied: int = 0            # SET_VOLTAGE applied
    watchdog_trips: int = 0
    resets: int = 0
    injected: dict[str, int] = dataclasses.field(default_factory=dict)


class ValveBoard:
    """The board: requests in, replies out, the plant integrated behind its DAC.

    Args:
        plant_cfg: the plant (a scenario's, rig effects included).
        control_rate, substeps: step mode's period and its RK4 steps (the offline simulator's).
        physics_rate: wall mode's integration rate [Hz].
        step_mode: step mode (see the module) instead of wall.
        counts_per_rev: the encoder (0: the plant's ``sensor.counts_per_rev``).
        late_s: how late a ``late`` reply is sent [s].
        seed: the faults' random bits.
        clock: monotonic seconds.
        record: keep every voltage applied and every state sent (tests).
    """

    def __init__(self, plant_cfg: PlantConfig, *, control_rate: float = 1000.0,
                 substeps: int = 1, physics_rate: float = 1000.0, step_mode: bool = False,
                 counts_per_rev: int = 0, late_s: float = 0.005, seed: int = 0,
                 clock: Callable[[], float] = time.monotonic, record: bool = False) -> None:
        cpr = counts_per_rev or plant_cfg.sensor.counts_per_rev
        if cpr <= 0:
            raise ValueError('the board needs an encoder: plant.sensor.counts_per_rev is 0 in '
                             'this scenario; give counts_per_rev (e.g. 4096)')
        # the plant without its driver-side sensor: the board counts, the driver differentiates
        sensor = dataclasses.replace(plant_cfg.sensor, counts_per_rev=cpr)
        self.plant_cfg = dataclasses.replace(plant_cfg, sensor=sensor)
        self.encoder = Encoder(sensor)
        self.plant = PlantLoop(self.plant_cfg, PlantSimSettings(), log=PythonLog(
            'pam_control.device'))
        self.control_rate, self.substeps = control_rate, substeps
        self.h = 1.0 / physics_rate
        self.step_mode = step_mode
        self.late_s = late_s
        self._clock = clock
        self._rng = random.Random(seed)
        self.reader = proto.FrameReader()
        self.stats = BoardStats()
        self.record = record
        #: record: every voltage applied, when (monotonic) and why: 'set' (a SET_VOLTAGE),
        #: 'watchdog' (its safe voltage), 'boot' (a reset's default safe voltage)
        self.applied_log: list[tuple[float, str, float]] = []
        self.sent: dict[int, proto.State] = {}      # seq -> the last state sent with it
        self._faults: dict[str, int] = {}
        self._late: list[tuple[float, int, bytes]] = []     # (due, n, frame)
        self._n_late = 0
        self.k = 0                     # step mode: the periods integrated
        self._boot()

    def _boot(self) -> None:
        self.configured = False
        self.safe_voltage = DEFAULT_SAFE_VOLTAGE
        self.watchdog_s = DEFAULT_WATCHDOG_S
        self.u_max = self.plant.u_M
        self.commanded = False         # a SET since the (re)start
        self.tripped = False
        self.clamped = False
        self._last_set = self._clock()
        self._t0 = self._clock() - (self.k / self.control_rate if self.step_mode else 0.0)
        self.time_s = 0.0              # the board's time since it (re)started
        self._apply_safe()
        self.reader.reset()

    # -- faults ------------------------------------------------------------------------------
    def inject(self, kind: str, n: int = 1) -> None:
        """Inject n faults of a kind of :data:`FAULTS` (``reset`` at once; ``disconnect`` is
        the link's, :class:`PtyLink`)."""
        if kind not in FAULTS:
            raise ValueError(f'unknown fault {kind!r}; known: {", ".join(FAULTS)}')
        if n < 1:
            raise ValueError(f'fault count {n}: at least 1')
        self.stats.injected[kind] = self.stats.injected.get(kind, 0) + n
        if kind == 'reset':
            self.stats.resets += 1
            self._boot()
            if self.record:
                self.applied_log.append((self._clock(), 'boot', self.plant.u))
        elif kind != 'disconnect':
            self._faults[kind] = self._faults.get(kind, 0) + n

    def _take(self, kind: str) -> bool:
        left = self._faults.get(kind, 0)
        if left:
            self._faults[kind] = left - 1
            return True
        return False

    def _flip(self, frame: bytes) -> bytes:
        b = bytearray(frame)
        i = self._rng.randrange(8 * len(b))
        b[i // 8] ^= 1 << (i % 8)
        return bytes(b)

    # -- the line ----------------------------------------------------------------------------
    def receive(self, data: bytes) -> bytes:
        """Bytes from the host: the bytes to send back now (replies, garbage)."""
        if self._faults.get('crc_in') and data:
            self._take('crc_in')
            data = self._flip(data)
        before = self.reader.errors
        msgs = self.reader.feed(data)
        self.stats.bad_frames += self.reader.errors - before
        out = bytearray()
        for m in msgs:
            reply = self._handle(m)
            if reply is not None:
                out += self._send(reply)
        if self._take('garbage'):
            out += bytes(self._rng.randrange(256) for _ in range(self._rng.randint(1, 64)))
        return bytes(out)

    def _send(self, state: proto.State) -> bytes:
        frame = proto.encode(state)
        if self.record:
            self.sent[state.seq] = state
        if self._take('drop'):
            return b''
        if self._take('crc'):
            return self._flip(frame)
        if self._take('late'):
            self._n_late += 1
            heapq.heappush(self._late, (self._clock() + self.late_s, self._n_late, frame))
            return b''
        return frame

    def due(self) -> bytes:
        """Late replies whose time has come."""
        out = bytearray()
        now = self._clock()
        while self._late and self._late[0][0] <= now:
            out += heapq.heappop(self._late)[2]
        return bytes(out)

    def next_due(self) -> float | None:
        """When the next late reply is due (monotonic), if any."""
        return self._late[0][0] if self._late else None

    # -- the board ---------------------------------------------------------------------------
    def _handle(self, m: proto.Message) -> proto.State | None:
        if isinstance(m, proto.State):       # a board does not take replies
            self.stats.bad_frames += 1
            return None
        self.stats.requests += 1
        if isinstance(m, proto.Configure):
            if not (math.isfinite(m.safe_voltage) and math.isfinite(m.u_max) and m.u_max > 0.0
                    and m.watchdog_timeout_us > 0):
                self.stats.bad_frames += 1       # refused: the board keeps its configuration
                return self.state(m.seq)
            self.configured = True
            self.safe_voltage = m.safe_voltage
            self.watchdog_s = 1e-6 * m.watchdog_timeout_us
            self.u_max = m.u_max
            if not self.commanded or self.tripped:
                self._apply_safe()
            return self.state(m.seq)
        if isinstance(m, proto.SetVoltage):
            if not math.isfinite(m.voltage):
                self.stats.bad_frames += 1       # a NaN is never applied
                return self.state(m.seq)
            u = min(max(m.voltage, -self.u_max), self.u_max)
            self.clamped = u != m.voltage
            self.plant.apply(u)
            self.commanded = True
            self.tripped = False
            self._last_set = self._clock()
            self.stats.applied += 1
            if self.record:
                self.applied_log.append((self._clock(), 'set', m.voltage))
            if self.step_mode:
                self._step()
            return self.state(m.seq)
        return self.state(m.seq)                # READ_STATE

    def _apply_safe(self) -> None:
        self.plant.apply(sat(self.safe_voltage, self.u_max))

    def _step(self) -> None:
        """Step mode: one control period at the applied voltage."""
        p = self.plant
        t = self.k * (1.0 / self.control_rate)
        if not p.advance(t, 1.0 / self.control_rate / self.substeps, self.substeps):
            p.log.error('plant state became non-finite; holding the last state')
        self.k += 1
        self.time_s = self.k * (1.0 / self.control_rate)

    def tick(self, now: float) -> None:
        """Wall mode: integrate up to ``now`` in steps of 1 / physics_rate; the watchdog."""
        if self.step_mode:
            return
        p = self.plant
        if self.commanded and not self.tripped and now - self._last_set > self.watchdog_s:
            self.tripped = True
            self.stats.watchdog_trips += 1
            self._apply_safe()
            if self.record:
                self.applied_log.append((now, 'watchdog', self.plant.u))
        target = now - self._t0
        if target - self.time_s > 0.1:       # far behind (a stall): do not catch up
            self._t0 = now - self.time_s
            target = self.time_s + self.h
        while self.time_s + self.h <= target + 1e-12:
            if not p.advance(self.time_s, self.h, 1):
                p.log.error('plant state became non-finite; holding the last state')
            self.time_s += self.h

    def next_tick(self) -> float:
        """When the next physics tick is due (monotonic)."""
        return self._t0 + self.time_s + self.h

    def state(self, seq: int) -> proto.State:
        status = ((proto.WATCHDOG if self.tripped else 0)
                  | (proto.CONFIGURED if self.configured else 0)
                  | (proto.CLAMPED if self.clamped else 0)
                  | (proto.STEP_MODE if self.step_mode else 0))
        return proto.State(seq=seq, count=self.encoder.count(self.plant.x1),
                           applied=self.plant.u, time_us=int(round(self.time_s * 1e6))
                           & 0xFFFFFFFF, status=status,
                           bad_frames=self.stats.bad_frames & 0xFFFF)


class PtyLink:
    """The board's end of a pseudo-terminal: the driver opens the other end, the path of which
    ``link`` (a symlink) names, as a udev rule names a USB serial board. A disconnect closes the
    terminal; reconnecting opens a new one and moves the symlink to it."""

    def __init__(self, link: str | os.PathLike[str]) -> None:
        self.link = Path(link)
        self.master: int | None = None
        self._slave: int | None = None
        self.path = ''

    def open(self) -> str:
        master, slave = os.openpty()
        tty.setraw(slave)            # no echo, no line editing: the bytes as they are
        os.set_blocking(master, False)
        self.master, self._slave = master, slave
        self.path = os.ttyname(slave)
        tmp = self.link.with_name(self.link.name + '.tmp')
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(self.path)
        os.replace(tmp, self.link)
        return self.path

    def close(self) -> None:
        for fd in (self.master, self._slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self.master = self._slave = None

    def remove(self) -> None:
        """Close, and remove the symlink (at exit)."""
        self.close()
        try:
            if self.link.is_symlink():
                self.link.unlink()
        except OSError:
            pass

    def read(self) -> bytes:
        assert self.master is not None
        try:
            return os.read(self.master, 4096)
        except (BlockingIOError, InterruptedError):
            return b''
        except OSError:          # EIO: no one has the other end open
            return b''

    def write(self, data: bytes) -> None:
        if not data or self.master is None:
            return
        view = memoryview(data)
        while view:
            try:
                n = os.write(self.master, view)
            except BlockingIOError:      # the driver is not reading: the bytes are lost, as
                return                   # a board's UART overruns
            except OSError:
                return
            view = view[n:]


class DeviceServer:
    """The board's main loop: its line (a :class:`PtyLink`), its ticks, late replies, random
    faults (``faults``: kind -> probability per request) and commands (:meth:`command`, from
    any thread: a fault ``KIND [N]``, ``disconnect [S]``). pam-fake-device runs it; a test runs
    it on a thread."""

    def __init__(self, board: ValveBoard, link: PtyLink, *, faults: dict[str, float] | None
                 = None, seed: int = 0, disconnect_s: float = 0.5) -> None:
        self.board, self.link = board, link
        self.faults = dict(faults or {})
        self._rng = random.Random(seed + 1)
        self.disconnect_s = disconnect_s
        self.disconnects = 0
        self._reopen_at: float | None = None
        self._commands: list[str] = []
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)

    def command(self, line: str) -> None:
        """Queue a command (thread-safe); ValueError for an unknown one, at once."""
        words = line.split()
        if not words:
            return
        if words[0] != 'disconnect':
            if words[0] not in FAULTS:
                raise ValueError(f'unknown fault {words[0]!r}; known: {", ".join(FAULTS)}')
            if len(words) > 1 and (not words[1].isdigit() or int(words[1]) < 1):
                raise ValueError(f'{line!r}: KIND [N] with N >= 1')
        self._commands.append(line)
        os.write(self._wake_w, b'x')

    def disconnect(self, seconds: float | None = None) -> None:
        self.link.close()
        self.disconnects += 1
        self.board.stats.injected['disconnect'] = self.board.stats.injected.get(
            'disconnect', 0) + 1
        self._reopen_at = time.monotonic() + (self.disconnect_s if seconds is None
                                              else seconds)

    def run_commands(self) -> None:
        """Run the queued commands now (the loop runs them at each step)."""
        while self._commands:
            words = self._commands.pop(0).split()
            if words[0] == 'disconnect':
                self.disconnect(float(words[1]) if len(words) > 1 else None)
            else:
                self.board.inject(words[0], int(words[1]) if len(words) > 1 else 1)

    def step(self, extra_fds: tuple[int, ...] = (), timeout: float = 0.1) -> list[int]:
        """One pass: wait for bytes, a tick, a late reply or a command (at most timeout [s]);
        serve them. Returns which of extra_fds are readable."""
        board, link = self.board, self.link
        now = time.monotonic()
        if self._reopen_at is not None and now >= self._reopen_at:
            link.open()
            board.reader.reset()
            self._reopen_at = None
        waits = [timeout]
        if not board.step_mode:
            waits.append(board.next_tick() - now)
        due = board.next_due()
        if due is not None:
            waits.append(due - now)
        if self._reopen_at is not None:
            waits.append(self._reopen_at - now)
        fds = [fd for fd in (link.master, self._wake_r, *extra_fds) if fd is not None]
        try:
            ready, _, _ = select.select(fds, [], [], max(0.0, min(waits)))
        except InterruptedError:
            ready = []
        if self._wake_r in ready:
            try:
                os.read(self._wake_r, 4096)
            except BlockingIOError:
                pass
        self.run_commands()
        if link.master is not None and link.master in ready:
            data = link.read()
            if data:
                link.write(board.receive(data))
                for kind, p in self.faults.items():
                    if self._rng.random() < p:
                        if kind == 'disconnect':
                            self.disconnect()
                        else:
                            board.inject(kind)
        board.tick(time.monotonic())
        if link.master is not None:
            link.write(board.due())
        return [fd for fd in extra_fds if fd in ready]

    def serve(self, running: Callable[[], bool]) -> None:
        """:meth:`step` until ``running()`` is false."""
        while running():
            self.step()

    def close(self) -> None:
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass

    def stats(self) -> dict[str, object]:
        st = self.board.stats
        return {'requests': st.requests, 'bad_frames': st.bad_frames, 'applied': st.applied,
                'watchdog_trips': st.watchdog_trips, 'resets': st.resets,
                'disconnects': self.disconnects, 'injected': dict(st.injected),
                'time_s': self.board.time_s, 'x1': self.board.plant.x1,
                'applied_voltage': self.board.plant.u, 'path': self.link.path}
