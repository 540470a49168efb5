"""core.wire.contract: the driver's figures apart from the checker's own losses and lag."""

from __future__ import annotations

from pam_control.core.wire.contract import (FAIL, INCONCLUSIVE, PASS, SKIPPED, Check, Heard, Sent,
                                            applied_check, checker_check, delay_check, lost, pair,
                                            rate_check, rejected_check, settle, verdict_of,
                                            watchdog_check)

T = 1e-3            # the driver's period
S0 = 1_000_000_000_000


def joint_states(n: int, skip: set[int] = frozenset(), late: dict[int, float] | None = None,
                 seq: bool = True) -> list[Heard]:
    """n samples at 1 kHz, those in ``skip`` not heard; ``late``: sample -> its stamp's delay."""
    late = late or {}
    out = []
    for k in range(n):
        if k in skip:
            continue
        stamp = S0 + int(round(1e9 * (k * T + late.get(k, 0.0))))
        t = 1e-9 * stamp + 2e-4
        out.append(Heard(t + 1e-4, t, k + 1 if seq else None, stamp, 0.0))
    return out


def test_a_sample_the_checker_did_not_hear_is_not_jitter():
    every_tenth = {k for k in range(1000) if k % 10 == 3}
    c = rate_check(joint_states(1000, skip=every_tenth), 2.0)
    assert c.verdict == PASS, c.detail
    assert c.figures['jitter_periods']['p99'] < 1e-6
    assert c.figures['not_heard'] == len(every_tenth) == lost(joint_states(1000, every_tenth))
    assert abs(c.figures['rate_hz'] - 1000.0) < 1.5, c.figures
    # without sequence numbers (another middleware) the same, from the stamps alone
    c = rate_check(joint_states(1000, skip=every_tenth, seq=False), 2.0)
    assert c.verdict == PASS and c.figures['jitter_periods']['p99'] < 1e-6


def test_stamps_late_by_three_periods_fail_the_rate_with_their_margin():
    late = {k: 3.2 * T for k in range(0, 1000, 50)}          # 2 % of the samples
    c = rate_check(joint_states(1000, late=late), 2.0)
    assert c.verdict == FAIL
    assert 3.1 < c.figures['jitter_periods']['p99'] < 3.3
    assert 'margin -1.' in c.detail and 'p50' in c.detail and 'max' in c.detail


def commands(js: list[Heard], v: float = 0.1, react: float = 2e-4) -> list[Sent]:
    return [Sent(h.stamp, v, h.recv + react, h.recv) for h in js]


def answers(sent: list[Sent], every: int = 1, delay: float = 8e-4,
            value: float | None = None) -> list[Heard]:
    kept = [c for i, c in enumerate(sent) if i % every == 0]
    return [Heard(c.at + delay + 1e-4, c.at + delay, i + 1, c.stamp,
                  c.v if value is None else value) for i, c in enumerate(kept)]


def test_every_command_answered_passes_with_the_drivers_delay():
    sent = commands(joint_states(1000))
    p = pair(sent, answers(sent), T)
    assert (p.answered, p.eligible, p.overtaken, p.late) == (1000, 1000, 0, 0)
    assert applied_check(p, [], {0.1}, 0.9).verdict == PASS
    d = delay_check(p, T, 5.0)
    assert d.verdict == PASS and abs(d.figures['driver_s']['p99'] - 8e-4) < 1e-9
    # the whole loop holds the checker's reaction too; the driver's part does not
    assert d.figures['loop_s']['p50'] > d.figures['driver_s']['p50'] + 3e-4


def test_commands_sent_late_by_the_checker_or_overtaken_are_not_the_drivers():
    js = joint_states(1000)
    sent = commands(js)
    # the checker's process stalls: 300 commands sent 4 ms after their joint states (the driver
    # rejects them as old), and 100 overtaken by the next in a burst (10 us apart)
    sent = [c._replace(at=c.at + 4e-3) if 200 <= i < 500 else c for i, c in enumerate(sent)]
    sent = [c._replace(at=sent[i - 1].at + 1e-5) if 600 < i < 800 and i % 2 == 1 else c
            for i, c in enumerate(sent)]
    kept = [c for i, c in enumerate(sent)
            if not (200 <= i < 500) and not (600 <= i < 800 and i % 2 == 0)]
    p = pair(sent, answers(kept), T)
    assert (p.late, p.overtaken, p.eligible, p.answered) == (300, 100, 600, 600)
    assert applied_check(p, [], {0.1}, 0.9).verdict == PASS


def test_a_driver_that_ignores_commands_fails_and_one_the_checker_did_not_hear_is_inconclusive():
    sent = commands(joint_states(1000))
    half = answers(sent, every=2)                   # heard every answer the driver sent
    p = pair(sent, half, T)
    assert p.answered == 500 and p.not_heard == 0
    c = applied_check(p, [], {0.1}, 0.9)
    assert c.verdict == FAIL and 'margin -40.0 points' in c.detail
    # the same answers, but the checker missed half of them (gaps in the sequence numbers)
    unheard = [h._replace(seq=2 * (i + 1)) for i, h in enumerate(half)]
    c = applied_check(pair(sent, unheard, T), [], {0.1}, 0.9)
    assert c.verdict == INCONCLUSIVE, c.detail


def test_a_voltage_neither_sent_nor_saturated_fails():
    sent = commands(joint_states(300), v=2.0)
    assert applied_check(pair(sent, answers(sent, value=1.5), T), [], {2.0}, 0.9).verdict == PASS
    assert applied_check(pair(sent, answers(sent, value=-1.0), T), [], {2.0},
                         0.9).verdict == FAIL


def test_a_slow_checker_makes_a_failed_timing_check_inconclusive_and_nothing_else():
    js = joint_states(1000)
    slow = checker_check([h._replace(rx=h.recv + 8e-3) for h in js], T, commands(js), 3.0)
    assert slow.verdict == INCONCLUSIVE and 'too busy' in slow.detail
    fast = checker_check(js, T, commands(js), 3.0)
    assert fast.verdict == PASS
    passed, late = Check('rate', PASS, ''), Check('delay', FAIL, 'p99 7 periods', timing=True)
    # every check passed: a slower checker only makes a driver look worse, the pass stands
    assert verdict_of(settle([passed, slow])) == PASS
    # a failed timing check the slow checker may have caused: inconclusive
    got = settle([passed, late, slow])
    assert verdict_of(got) == INCONCLUSIVE and got[1].verdict == INCONCLUSIVE
    assert verdict_of(settle([passed, late, fast])) == FAIL      # a fast checker: the driver's
    # a failure of behaviour is the driver's whatever the checker's speed
    assert verdict_of(settle([passed, Check('watchdog', FAIL, ''), slow])) == FAIL
    assert verdict_of([passed, Check('delay', SKIPPED, '')]) == FAIL


def test_one_cause_is_one_failure_the_rest_not_judged():
    c = watchdog_check([Heard(1.0, 1.0, 1, 0, 0.0)], 0.5, 0.0, 1.5, 1.0)
    assert c.verdict == FAIL          # judged alone: still the last command (0.0) after 1.5 s
    s = c.unless('no command of the checker reached the driver (see qos)')
    assert s.verdict == SKIPPED and 'not judged: no command' in s.detail
    assert c.unless(None) is c


def test_the_watchdog_and_the_rejections_read_reception_times():
    applied = [Heard(10.0 + 0.5, 10.0 + 0.01 * k, k, 0, 0.2 if k < 60 else 0.0)
               for k in range(100)]
    c = watchdog_check(applied, 10.0, 0.2, 1.5, 1.0)
    assert c.verdict == PASS and abs(c.figures['time_s'] - 0.6) < 1e-9, c.detail
    assert watchdog_check(applied, 10.0, 0.2, 1.5, 0.5).verdict == FAIL
    old = [Heard(0.0, 1.0, 1, 42, -0.3)]
    assert rejected_check('old command', 'x', [], old, -0.3, 42, 0.5).verdict == FAIL
    assert rejected_check('old command', 'x', [], old, -0.3, 43, 0.5).verdict == PASS
    assert rejected_check('old command', 'x', [], [], -0.3, 43, 0.5).verdict == FAIL


def test_the_drivers_delay_ends_when_it_publishes_not_when_a_starved_checker_hears():
    # with a core busy the checker's DDS thread received answers up to 300 ms late; the
    # driver's part ends at the answer's source timestamp
    sent = commands(joint_states(300))
    heard = [h._replace(recv=h.recv + 0.05, rx=h.rx + 0.05, src=h.recv)
             for h in answers(sent, delay=8e-4)]
    d = delay_check(pair(sent, heard, T), T, 5.0)
    assert d.verdict == PASS and abs(d.figures['driver_s']['p99'] - 8e-4) < 1e-9, d.detail
