"""A safe excitation experiment for identifying (48) on a real muscle (docs/bringup.md).

The experiment replaces the controller on the valve command. It sends

    v(t) = safe_voltage + ramp(t) * s(t) + PD hold (optional),

limited to +-v_limit, where s is one of the standard identification signals, each with a peak
``amplitude`` and a band [f_low, f_high] (Hz):

- ``chirp``: a logarithmic sweep from f_low to f_high over the experiment;
- ``multisine``: ``n_sines`` log-spaced sines in the band with Schroeder phases (low crest
  factor), scaled to the peak amplitude;
- ``prbs``: a maximum-length binary sequence, +-amplitude, bit time 0.44 / f_high (its power
  is flat to within 3 dB up to f_high), repeated;
- ``steps``: levels drawn uniformly in [-amplitude, amplitude], each held for a time drawn in
  [1 / f_high, 1 / f_low] (seeded).

``ramp`` rises from 0 to 1 over ``ramp_time`` at the start and falls back to 0 over the last
``ramp_time``, so the experiment starts and ends at the safe voltage. Beyond ``position_limit``
or ``velocity_limit`` it commands the safe voltage at once and ends, with the reason
(:attr:`Excitation.stopped`). The optional weak PD (``hold_kp``, ``hold_kd``) keeps the joint
near ``hold_setpoint`` while the excitation rides on top; an unstable or drifting joint needs it.

:class:`Excitation` has the controller's ``step`` signature, so the offline simulator runs it
like any controller, and the ``excitation`` node wraps it. No ROS import here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pam_control.core.config.settings import ERROR, OK, WARN
from pam_control.core.control.controller import Signals
from pam_control.core.errors import ConfigError, NumericalError
from pam_control.core.params import param

_INF = math.inf
FORMS = ('chirp', 'multisine', 'prbs', 'steps')


@dataclass(frozen=True)
class ExcitationConfig:
    """The excitation signal, its safety limits and the optional hold."""

    form: str = param('multisine', description='the signal: chirp, multisine, prbs or steps',
                      choices=FORMS, read_only=True)
    amplitude: float = param(1.0, description='peak amplitude of the signal around '
                                              'safe_voltage', unit='V', low=0.0,
                             low_open=True, read_only=True)
    f_low: float = param(0.2, description='lower edge of the band', unit='Hz', low=0.0,
                         low_open=True, read_only=True)
    f_high: float = param(5.0, description='upper edge of the band', unit='Hz', low=0.0,
                          low_open=True, read_only=True)
    duration: float = param(30.0, description='length of the experiment, ramps included',
                            unit='s', low=0.0, low_open=True, read_only=True)
    ramp_time: float = param(1.0, description='ramp from and back to safe_voltage at the start '
                                              'and the end', unit='s', low=0.0,
                             read_only=True)
    n_sines: int = param(20, description='multisine: number of sines in the band', low=1,
                         high=1000, read_only=True)
    seed: int = param(0, description='prbs, steps, multisine: seed (same seed, same signal)',
                      low=0, read_only=True)
    safe_voltage: float = param(0.0, description='the voltage the experiment starts and ends '
                                                 'at, and commands when a limit trips (for a '
                                                 'PAM pair: equal pressures)', unit='V',
                                low=-100.0, high=100.0, read_only=True)
    v_limit: float = param(_INF, description='hardware bound on |v| of the valve driver; inf = '
                                             'off', unit='V', low=0.0, low_open=True,
                           allow_inf=True, read_only=True)
    position_limit: float = param(1.0, description='|x1| beyond this: safe voltage, the '
                                                   'experiment ends; when a scenario does not '
                                                   "set it: the joint's limits (the smaller "
                                                   'of |lower|, upper), 1 rad where there are '
                                                   'none; inf = off', unit='rad', low=0.0,
                                  low_open=True, allow_inf=True, read_only=True)
    velocity_limit: float = param(10.0, description='|x2| beyond this: safe voltage, the '
                                                    'experiment ends', unit='rad/s', low=0.0,
                                  low_open=True, allow_inf=True, read_only=True)
    hold_kp: float = param(0.0, description='weak PD hold: gain on hold_setpoint - x1; 0 = no '
                                            'hold', unit='V/rad', low=0.0, read_only=True)
    hold_kd: float = param(0.0, description='weak PD hold: gain on -x2', unit='V s/rad',
                           low=0.0, read_only=True)
    hold_setpoint: float = param(0.0, description='weak PD hold: the set point', unit='rad',
                                 read_only=True)

    def validate(self, path: str) -> None:
        if not self.f_low < self.f_high:
            raise ConfigError(f'{path}.f_high', f'must be above f_low ({self.f_low} Hz)')
        if 2.0 * self.ramp_time >= self.duration:
            raise ConfigError(f'{path}.ramp_time', f'two ramps ({2 * self.ramp_time} s) leave '
                                                   f'no excitation in {self.duration} s')
        if abs(self.safe_voltage) > self.v_limit:
            raise ConfigError(f'{path}.safe_voltage', f'beyond v_limit ({self.v_limit} V)')


def _prbs_bits(seed: int, n_min: int) -> np.ndarray:
    """A maximum-length sequence of at least ``n_min`` bits, as +-1 (scipy's LFSR)."""
    from scipy.signal import max_len_seq
    nbits = max(4, min(18, int(math.ceil(math.log2(n_min + 1)))))
    state = np.array([(seed >> i) & 1 for i in range(nbits)], dtype=np.int8)
    if not state.any():
        state[0] = 1
    seq, _ = max_len_seq(nbits, state=state)
    return 2.0 * seq.astype(float) - 1.0


class Signal:
    """s(t) of one form, unit-free times the amplitude; precomputed where it pays."""

    def __init__(self, cfg: ExcitationConfig) -> None:
        self.cfg = cfg
        T = cfg.duration
        A, f0, f1 = cfg.amplitude, cfg.f_low, cfg.f_high
        if cfg.form == 'multisine':
            k = np.arange(cfg.n_sines)
            self._w = 2.0 * math.pi * (f0 * (f1 / f0) ** (k / max(cfg.n_sines - 1, 1)))
            rng = np.random.default_rng(cfg.seed)
            # Schroeder phases (plus a seeded shift: different seeds, different signals)
            self._ph = -math.pi * k * (k + 1) / cfg.n_sines + rng.uniform(0, 2 * math.pi)
            grid = np.linspace(0.0, min(T, 4.0 / f0), 20001)
            peak = np.max(np.abs(np.sin(np.outer(grid, self._w) + self._ph).sum(axis=1)))
            self._scale = A / peak
        elif cfg.form == 'prbs':
            self._tb = 0.44 / f1
            self._bits = _prbs_bits(cfg.seed, int(math.ceil(T / self._tb)) + 1) * A
        elif cfg.form == 'steps':
            rng = np.random.default_rng(cfg.seed)
            times, levels, t = [0.0], [], 0.0
            while t < T:
                t += rng.uniform(1.0 / f1, 1.0 / f0)
                times.append(t)
                levels.append(rng.uniform(-A, A))
            self._times = np.array(times)
            self._levels = np.array(levels)
        else:   # chirp: phase of a log sweep f(t) = f0 (f1/f0)^(t/T)
            self._k = math.log(f1 / f0) / T

    def __call__(self, t: float) -> float:
        cfg = self.cfg
        if cfg.form == 'multisine':
            return float(self._scale * np.sin(self._w * t + self._ph).sum())
        if cfg.form == 'prbs':
            bits = self._bits
            return float(bits[int(t / self._tb) % len(bits)])
        if cfg.form == 'steps':
            i = int(np.searchsorted(self._times, t, side='right')) - 1
            return float(self._levels[min(max(i, 0), len(self._levels) - 1)])
        f0, k = cfg.f_low, self._k
        return cfg.amplitude * math.sin(2.0 * math.pi * f0 * (math.exp(k * t) - 1.0) / k)


class Excitation:
    """The experiment, one sample at a time; same ``step`` as the controllers.

    The command of a step is a function of the experiment's own time (the sum of the dt it is
    given), the measured state (limits, hold) and nothing else. After the end, or after a limit
    tripped, it commands the safe voltage; :attr:`done` and :attr:`stopped` say which.
    """

    def __init__(self, cfg: ExcitationConfig) -> None:
        self.cfg = cfg
        self.signal = Signal(cfg)
        self.reset()

    def reset(self) -> None:
        self.t = 0.0
        self._started = False
        self.done = False
        self.stopped: str | None = None      # why a limit ended the experiment

    def envelope(self, t: float) -> float:
        """0 -> 1 over the first ramp_time, 1 -> 0 over the last (half-cosine)."""
        c = self.cfg
        if t <= 0.0 or t >= c.duration:
            return 0.0
        if c.ramp_time <= 0.0:
            return 1.0
        a = min(t, c.duration - t) / c.ramp_time
        return 1.0 if a >= 1.0 else 0.5 - 0.5 * math.cos(math.pi * a)

    def command(self, t: float, x1: float, x2: float) -> float:
        """v at experiment time t for the measured state (no limit checks)."""
        c = self.cfg
        env = self.envelope(t)
        v = c.safe_voltage + env * self.signal(t)
        if c.hold_kp or c.hold_kd:
            v += env * (c.hold_kp * (c.hold_setpoint - x1) - c.hold_kd * x2)
        lim = c.v_limit
        return v if -lim <= v <= lim else math.copysign(lim, v)

    def step(self, x1: float, x2: float, y_r: float, y_r_dot: float, y_r_ddot: float,
             u: float | None, dt: float) -> Signals:
        """One sample: y_r is ignored (the experiment has no reference)."""
        if not (math.isfinite(x1) and math.isfinite(x2)):
            raise NumericalError(f'non-finite input: x1={x1}, x2={x2}')
        c = self.cfg
        if self._started:
            self.t += dt
        self._started = True
        if not self.done:
            if abs(x1) > c.position_limit:
                self.stop(f'|x1| = {abs(x1):.4g} rad beyond position_limit '
                           f'{c.position_limit} rad')
            elif abs(x2) > c.velocity_limit:
                self.stop(f'|x2| = {abs(x2):.4g} rad/s beyond velocity_limit '
                           f'{c.velocity_limit} rad/s')
            elif self.t >= c.duration:
                self.done = True
        v = c.safe_voltage if self.done else self.command(self.t, x1, x2)
        u_used = v if u is None else u
        return Signals(v, v, v, u_used, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                       x1 - y_r, 1.0)

    def stop(self, why: str) -> None:
        """End the experiment now, for ``why``: the safe voltage from here on."""
        self.done = True
        self.stopped = why


class ExcitationLoop:
    """The excitation node's rules, without ROS: each joint state in, the command out.

    The joint by name with a finite position and velocity; stamps strictly increasing (an
    out-of-order or repeated one is dropped, no command); dt from the stamps. A joint state with
    no usable state ends the experiment safely. Armed and disarmed by the node's lifecycle: an
    activation after steps starts the experiment again from its ramp. Rejections are counted;
    :meth:`take_log` gives what to log once (the first rejection and every 1000th, the end of
    the experiment); :meth:`health` is the diagnostic.
    """

    def __init__(self, cfg: ExcitationConfig, joint: str) -> None:
        self.cfg = cfg
        self.joint = joint
        self.exc = Excitation(cfg)
        self.last_ns: int | None = None
        self.steps = 0
        self.rejected = 0
        self.v = cfg.safe_voltage
        self.active = False
        self._logs: list[tuple[str, str]] = []     # (level, message) to log, oldest first
        self._ended_said = False

    def activate(self) -> None:
        """Armed: an experiment that has run starts again from its beginning."""
        if self.steps:
            self._logs.append(('info', 'activated again: the experiment starts from its '
                                       'beginning (ramp up from the safe voltage)'))
            self.exc = Excitation(self.cfg)
            self.last_ns = None
            self._ended_said = False
        self.active = True

    def deactivate(self) -> float:
        """Disarmed: the safe voltage, to send once."""
        self.active = False
        return self.cfg.safe_voltage

    def _reject(self, why: str) -> None:
        self.rejected += 1
        if self.rejected == 1 or self.rejected % 1000 == 0:
            self._logs.append(('warn', f'input not used: {why} ({self.rejected} so far)'))

    def joint_state(self, ns: int, names: Sequence[str], position: Sequence[float],
                    velocity: Sequence[float]) -> float | None:
        """A joint state stamped ns [ns]: the command to send, or None (disarmed, or a stamp
        not after the last one)."""
        if not self.active:
            return None
        try:
            i = list(names).index(self.joint)
            x1, x2 = float(position[i]), float(velocity[i])
        except (ValueError, IndexError):
            self._reject(f'joint_states without position and velocity of {self.joint!r}')
            x1 = x2 = math.nan
        if self.last_ns is not None and ns <= self.last_ns:
            self._reject('out-of-order or repeated joint_states stamp')
            return None
        dt = 0.0 if self.last_ns is None else (ns - self.last_ns) * 1e-9
        self.last_ns = ns
        if not (math.isfinite(x1) and math.isfinite(x2)):
            # no state to check the limits against: the experiment ends, safely
            if not self.exc.done:
                self.exc.stop('no valid joint state (non-finite or missing)')
            v = self.cfg.safe_voltage
        else:
            v = self.exc.step(x1, x2, 0.0, 0.0, 0.0, None, dt).v_cmd
        self.steps += 1
        self.v = v
        if self.exc.done and not self._ended_said:
            self._ended_said = True
            safe = self.cfg.safe_voltage
            self._logs.append(
                ('error', f'experiment stopped at t = {self.exc.t:.3f} s: {self.exc.stopped}; '
                          f'commanding the safe voltage {safe} V') if self.exc.stopped else
                ('info', f'experiment complete ({self.exc.t:.3f} s); holding the safe voltage '
                         f'{safe} V'))
        return v

    def take_log(self) -> list[tuple[str, str]]:
        """What to log since the last call: (level: info, warn or error; message). Called at
        every joint state: nothing is allocated when there is nothing."""
        out = self._logs
        if out:
            self._logs = []
        return out

    def health(self) -> tuple[int, str, list[tuple[str, object]]]:
        """The diagnostic: (level, message, values)."""
        e = self.exc
        if e.stopped:
            level, message = ERROR, f'stopped: {e.stopped}'
        elif e.done:
            level, message = OK, 'complete: holding the safe voltage'
        elif not self.active:
            level, message = OK, 'inactive: not commanding'
        elif not self.steps:
            level, message = WARN, 'waiting for joint_states'
        else:
            level, message = OK, f'running: {e.t:.1f} of {self.cfg.duration} s'
        return level, message, [
            ('t', f'{e.t:.3f}'), ('steps', self.steps), ('command_v', f'{self.v:.6g}'),
            ('rejected_inputs', self.rejected), ('done', 'yes' if e.done else 'no'),
            ('stopped', e.stopped or 'no'), ('form', self.cfg.form),
            ('active', 'yes' if self.active else 'no')]
