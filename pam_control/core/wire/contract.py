"""The valve-driver contract's checks, from what a checker heard: no ROS.

pam-check-driver records every sample it hears with the DDS layer's own figures for it (the
writer's source timestamp, the reader's reception timestamp, the writer's publication sequence
number) and every command it sends with the time it sent it. From those, this module separates
what the driver did from what the checker's own process did:

- a gap in a writer's sequence numbers is a sample the checker did not hear (its reader's
  history overflowed while its process was descheduled, or the transport lost it): not a joint
  state the driver skipped, nor an answer it did not give;
- the checker's own lag is its callback's time minus the sample's reception time (the wait in
  its executor's queue); the driver's part of the loop delay runs from the checker's sending of a
  command to the driver's publishing of its answer (the answer's source timestamp), so neither
  the checker's queueing nor its reception is in it (a starved checker's callbacks lagged up to
  300 ms here with both cores busy);
- a command the checker sent late (more than one period after its joint state's stamp, where a
  controller of that rate would have sent it), or that a newer command of the checker's
  overtook before the driver's next period, is not one the driver failed to answer: it may
  have aged past the driver's command age on the way, through the checker's fault.

Each check is PASS, FAIL, or INCONCLUSIVE: the driver's figure is beyond its limit, but only by
as much as the checker's own losses or lag could explain. A slow checker turns only a failed
timing check (rate, delay, the answered fraction) into INCONCLUSIVE (:func:`settle`): it can
make a driver look worse, never better, so a check that passed stands. docs/protocol.md has the
thresholds and the figures they come from.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

PASS, FAIL, INCONCLUSIVE, NOT_APPLICABLE = 'PASS', 'FAIL', 'INCONCLUSIVE', 'N/A'
#: not judged: a check it depends on failed (one cause is reported once, not as four failures)
SKIPPED = 'SKIP'


#: the fewest commands sent in time (of the pattern's 1750 at 1 kHz) that judge the driver's
#: answers; fewer: the checker was too slow to judge (inconclusive)
MIN_ELIGIBLE = 100


class Heard(NamedTuple):
    """One sample the checker heard. Times in seconds (system clock); ``seq`` the writer's
    publication sequence number (None where the middleware gives none)."""
    rx: float            # the checker's callback ran
    recv: float          # the checker's DDS reader received it
    seq: int | None
    stamp: int           # header.stamp [ns] (0 for a message without one)
    value: float         # x1 (joint_states) or the voltage (valve_applied*)
    extra: float = 0.0   # x2 (joint_states)
    src: float = math.nan  # the writer published it (its source timestamp; nan: not given)

    @property
    def sent(self) -> float:
        """When the driver published it: its source timestamp, else its reception."""
        return self.src if self.src == self.src else self.recv


class Sent(NamedTuple):
    """One command the checker sent: the joint state's stamp it answers [ns], the voltage, when
    it was sent (system clock [s]) and when that joint state reached the checker's reader."""
    stamp: int
    v: float
    at: float
    heard: float


@dataclass
class Check:
    name: str
    verdict: str
    detail: str
    figures: dict[str, Any] = field(default_factory=dict)
    #: a failure the checker's own slowness could cause (a figure of time or of answers)
    timing: bool = False

    @property
    def ok(self) -> bool:
        return self.verdict in (PASS, NOT_APPLICABLE)

    @property
    def applicable(self) -> bool:
        return self.verdict != NOT_APPLICABLE

    def unless(self, cause: str | None) -> Check:
        """This check, or SKIP naming ``cause`` (a failed check it depends on)."""
        if cause is None:
            return self
        return Check(self.name, SKIPPED, f'not judged: {cause}')


def quantiles(xs: Sequence[float]) -> dict[str, float]:
    """p50, p99 and max of xs (nearest rank); empty: {}."""
    if not xs:
        return {}
    d = sorted(xs)
    return {'p50': d[len(d) // 2], 'p99': d[min(len(d) - 1, int(0.99 * len(d)))], 'max': d[-1]}


def _ms(q: dict[str, float]) -> str:
    return f'p50 {1e3 * q["p50"]:.2f}, p99 {1e3 * q["p99"]:.2f}, max {1e3 * q["max"]:.2f} ms'


def lost(heard: Sequence[Heard]) -> int:
    """Samples of one writer the checker did not hear between the first and the last it did
    (gaps in the publication sequence numbers; 0 where there are none)."""
    seqs = [h.seq for h in heard if h.seq is not None]
    return sum(max(0, b - a - 1) for a, b in zip(seqs, seqs[1:]))


def lag(heard: Sequence[Heard]) -> dict[str, float]:
    """The checker's own lag: callback time minus reception time, p50/p99/max [s]."""
    return quantiles([max(0.0, h.rx - h.recv) for h in heard])


# -- rate ------------------------------------------------------------------------------------
def period_of(js: Sequence[Heard]) -> float:
    """The driver's period: the median interval of consecutive stamps per sequence number
    (a sample the checker missed does not halve the rate); 0 if it cannot be read."""
    per = []
    for a, b in zip(js, js[1:]):
        n = (b.seq - a.seq) if a.seq is not None and b.seq is not None else 1
        if n > 0:
            per.append((b.stamp - a.stamp) * 1e-9 / n)
    if not per:
        return 0.0
    per.sort()
    return per[len(per) // 2]


def rate_check(js: Sequence[Heard], max_jitter_periods: float) -> Check:
    """joint_states' rate and the jitter of their stamps: each interval's deviation from the
    periods it spans (by sequence number: a sample the checker missed is not jitter)."""
    if len(js) < 20:
        return Check('rate', FAIL, f'only {len(js)} joint states in the window')
    period = period_of(js)
    if period <= 0.0:
        return Check('rate', FAIL, 'joint_states stamps do not advance')
    dev = []
    for a, b in zip(js, js[1:]):
        if a.seq is not None and b.seq is not None:
            n = b.seq - a.seq
        else:               # no sequence numbers: the nearest whole number of periods
            n = max(1, round((b.stamp - a.stamp) * 1e-9 / period))
        dev.append(abs((b.stamp - a.stamp) * 1e-9 - n * period) / period)
    q = quantiles(dev)
    missed = lost(js)
    span = (js[-1].stamp - js[0].stamp) * 1e-9
    rate = (len(js) + missed - 1) / span if span > 0 else 0.0
    ok = q['p99'] <= max_jitter_periods
    return Check('rate', PASS if ok else FAIL, timing=True, detail=
                 f'{rate:.1f} Hz; stamp jitter p50 {q["p50"]:.2f}, p99 {q["p99"]:.2f}, max '
                 f'{q["max"]:.2f} periods (p99 at most {max_jitter_periods}: margin '
                 f'{max_jitter_periods - q["p99"]:+.2f}); {missed} of {len(js) + missed} not '
                 'heard by the checker (its loss)',
                 figures={'rate_hz': rate, 'period_s': period, 'jitter_periods': q,
                          'limit_periods': max_jitter_periods, 'not_heard': missed})


# -- applied and delay -----------------------------------------------------------------------
@dataclass
class Pairing:
    """The commands sent during the pattern, and what the driver's answers say of each."""
    pairs: list[tuple[float, float]]      # (command, applied) for each answered command
    delays: list[float]                   # the driver's part: answer published - command sent
    loop: list[float]                     # the whole loop: applied received - joint state stamp
    sent: int
    answered: int
    overtaken: int                        # a newer command followed within half a period
    late: int                             # sent more than a period after its joint state
    not_heard: int                        # valve_applied_stamped the checker did not hear

    @property
    def eligible(self) -> int:
        return self.sent - self.overtaken - self.late

    @property
    def answered_fraction(self) -> float:
        return self.answered / self.eligible if self.eligible > 0 else 0.0


def pair(sent: Sequence[Sent], applied_st: Sequence[Heard], period: float) -> Pairing:
    """Pair each command with the valve_applied_stamped answering it (the first one heard with
    its stamp). The answered fraction counts the commands sent within one period of their
    joint state's stamp (as a controller of that rate sends them); of those, one not answered
    is excused when a newer one was sent within half a period of it: a burst, whose newest
    the driver applies at its next period (commands a period apart are the loop's rate, and
    each must be answered)."""
    by_stamp: dict[int, Heard] = {}
    for h in applied_st:
        by_stamp.setdefault(h.stamp, h)
    pairs, delays, loop = [], [], []
    overtaken = late = 0
    answered = 0
    for i, c in enumerate(sent):
        h = by_stamp.get(c.stamp)
        if h is not None:       # every answer is checked and timed, a late command's too
            pairs.append((c.v, h.value))
            delays.append(h.sent - c.at)
            loop.append(h.sent - 1e-9 * c.stamp)
        if c.at - 1e-9 * c.stamp > period:
            late += 1
        elif h is not None:
            answered += 1
        elif i + 1 < len(sent) and sent[i + 1].at - c.at < 0.5 * period:
            overtaken += 1      # a burst (its commands microseconds apart), not the rate's
    return Pairing(pairs, delays, loop, len(sent), answered, overtaken, late, lost(applied_st))


def applied_check(p: Pairing, plain: Sequence[Heard], sent_values: set[float],
                  min_answered: float) -> Check:
    """valve_applied: each (command, applied) pair equal, or the command saturated (the same
    sign, smaller, one level per sign); at least ``min_answered`` of the commands the driver
    could answer answered. Short of that only by answers the checker did not hear: inconclusive."""
    if not plain and not p.pairs and not p.not_heard:
        return Check('applied', FAIL, 'no valve_applied (nor valve_applied_stamped) received')
    if not p.pairs:
        bad = [h.value for h in plain if h.value not in sent_values]
        return Check('applied', FAIL, 'no valve_applied_stamped answered a command: the applied '
                     f'voltage cannot be paired with its command ({len(bad)} of {len(plain)} '
                     'plain values sent by no command)')
    levels: dict[bool, set[float]] = {True: set(), False: set()}
    bad = 0
    for v, a in p.pairs:
        if a == v:
            continue
        if a != 0.0 and (a > 0) == (v > 0) and abs(a) < abs(v):
            levels[a > 0].add(a)
        else:
            bad += 1
    sat = sorted(x for s in levels.values() for x in s)
    wrong = bad > 0 or any(len(s) > 1 for s in levels.values())
    frac = p.answered_fraction
    short = math.ceil(min_answered * p.eligible) - p.answered     # answers missing
    if wrong:
        verdict = FAIL
    elif p.eligible < MIN_ELIGIBLE:     # the checker answered too few in time to judge
        verdict = INCONCLUSIVE
    elif frac >= min_answered:
        verdict = PASS
    else:   # short: the driver's, unless the answers the checker missed could have been them
        verdict = INCONCLUSIVE if p.not_heard >= short else FAIL
    return Check('applied', verdict, timing=not wrong, detail=
                 f'{p.answered} of {p.eligible} commands answered ({100 * frac:.1f} %; at least '
                 f'{100 * min_answered:.0f} %: margin {100 * (frac - min_answered):+.1f} points), '
                 f'{bad} applied neither as sent nor saturated'
                 + (f', saturated at {sat} V' if sat else '')
                 + f'; not counted: {p.overtaken} overtaken in a burst (the next within half '
                 'a period), '
                 f'{p.late} sent by the checker over a period late; {p.not_heard} answers not '
                 'heard by the checker',
                 figures={'answered_fraction': frac, 'answered': p.answered,
                          'eligible': p.eligible, 'sent': p.sent, 'overtaken': p.overtaken,
                          'late': p.late, 'not_heard': p.not_heard, 'mismatched': bad,
                          'saturation': sat, 'limit': min_answered})


def delay_check(p: Pairing, period: float, max_periods: float) -> Check:
    """The driver's part of the loop delay: a command sent to the driver's publishing of the
    valve_applied_stamped that answers it (the checker's queueing and reception are not in it).
    Its p99 within ``max_periods``. The whole loop (the joint state's stamp to the answer, the
    checker's reaction included) is reported beside it."""
    if not p.delays:
        return Check('delay', FAIL, 'no valve_applied_stamped answered a command')
    q, ql = quantiles(p.delays), quantiles(p.loop)
    p99 = q['p99'] / period
    verdict = PASS if p99 <= max_periods else FAIL
    return Check('delay', verdict, timing=True, detail=
                 f"the driver's part (command sent to its answer): {_ms(q)} ({p99:.2f} periods; "
                 f'p99 at most {max_periods}: margin {max_periods - p99:+.2f}); the whole loop '
                 f"(joint state's stamp to the answer): {_ms(ql)}",
                 figures={'driver_s': q, 'loop_s': ql, 'period_s': period,
                          'limit_periods': max_periods})


def checker_check(heard: Sequence[Heard], period: float, sent: Sequence[Sent],
                  max_lag_periods: float) -> Check:
    """The checker's own process: the lag of its callbacks (reception to callback) and its
    reaction (a joint state received to its command sent). Its p99 beyond ``max_lag_periods``:
    the machine was too busy for the checker to judge the driver's timing (inconclusive)."""
    q = lag(heard)
    react = quantiles([c.at - c.heard for c in sent])
    if not q:
        return Check('checker', INCONCLUSIVE, 'the checker heard nothing')
    p99 = q['p99'] / period if period > 0 else math.inf
    ok = p99 <= max_lag_periods
    return Check('checker', PASS if ok else INCONCLUSIVE,
                 f'its own lag (reception to callback) {_ms(q)} ({p99:.2f} periods; p99 at most '
                 f'{max_lag_periods}: margin {max_lag_periods - p99:+.2f})'
                 + (f'; its reaction (joint state to command) {_ms(react)}' if react else '')
                 + ('' if ok else ': this machine was too busy for the checker to judge timing'),
                 {'lag_s': q, 'reaction_s': react, 'limit_periods': max_lag_periods})


def rejected_check(name: str, what: str, applied: Sequence[Heard],
                   applied_st: Sequence[Heard], v: float, stamp: int, since: float) -> Check:
    """A command (voltage v, answering ``stamp``, sent at ``since``) that must not be applied,
    as valve_applied(_stamped) shows it."""
    if not applied and not applied_st:
        return Check(name, FAIL, f'no valve_applied: whether {what} is rejected cannot be seen')
    if any(h.stamp == stamp and h.value == v for h in applied_st):
        return Check(name, FAIL, f'{what} was applied (valve_applied_stamped answered it)')
    n = sum(1 for h in applied if h.sent >= since and h.value == v)
    if n:
        return Check(name, FAIL, f'{what} was applied (valve_applied showed {v} V {n} times)')
    return Check(name, PASS, f'{what} was rejected')


def watchdog_check(applied: Sequence[Heard], stopped: float, last: float, waited: float,
                   max_watchdog: float) -> Check:
    """Commands stopped at ``stopped`` (the last sent), the last applied as ``last``: the
    applied voltage leaves it within ``max_watchdog`` (by the driver's publishing of it: the
    checker's lag is not in it)."""
    if not applied:
        return Check('watchdog', FAIL, 'no valve_applied: the safe voltage cannot be seen')
    after = [h for h in applied if h.sent > stopped]
    left = next((h for h in after if h.value != last), None)
    if left is None:
        return Check('watchdog', FAIL, f'commands stopped; {len(after)} valve_applied later, '
                     f'still the last command {last} V after {waited:.1f} s')
    dt = left.sent - stopped
    return Check('watchdog', PASS if dt <= max_watchdog else FAIL,
                 f'the safe voltage {left.value} V {dt:.3f} s after the last command (at most '
                 f'{max_watchdog} s: margin {max_watchdog - dt:+.3f} s)',
                 {'time_s': dt, 'safe_voltage': left.value, 'limit_s': max_watchdog})


def settle(checks: Sequence[Check]) -> list[Check]:
    """The checks with the checker's own line (named ``checker``) applied: when it was too slow,
    each failed timing check becomes INCONCLUSIVE; when no check needed it, its line is PASS
    (every verdict stands: a slower checker only makes a driver look worse)."""
    mine = next((c for c in checks if c.name == 'checker'), None)
    slow = mine is not None and mine.verdict == INCONCLUSIVE
    out = []
    for c in checks:
        if slow and c.verdict == FAIL and c.timing:
            c = Check(c.name, INCONCLUSIVE, c.detail + ' (the checker was too slow to judge '
                      'this: see its own line)', c.figures, c.timing)
        out.append(c)
    if slow and not any(c.verdict == INCONCLUSIVE for c in out if c is not mine):
        out = [Check(c.name, PASS, c.detail.replace(
            ': this machine was too busy for the checker to judge timing',
            ': slow, but no check needed it'), c.figures) if c is mine else c for c in out]
    return out


def verdict_of(checks: Sequence[Check]) -> str:
    """FAIL if any check failed (a skipped one was skipped for a failed one); else INCONCLUSIVE
    if any was (the checker itself included); else PASS."""
    vs = {c.verdict for c in checks}
    return (FAIL if FAIL in vs or SKIPPED in vs else INCONCLUSIVE if INCONCLUSIVE in vs
            else PASS)
