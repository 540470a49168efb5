"""AppliedInput: the u of each step from plain valve_applied values, or from values paired with
their command by the stamp (wall mode)."""

import math

import pytest

from pam_control.core.control.applied import SENT_KEPT, AppliedInput


def test_plain_values_are_u_and_a_non_finite_one_is_refused_and_not_kept():
    a = AppliedInput()
    assert a.of_wall_step(1.0) is None                 # nothing heard yet
    assert a.plain(0.4) and a.u == 0.4 and a.of_wall_step(2.0) == 0.4
    assert not a.plain(math.nan) and a.u == 0.4
    assert not a.plain(math.inf) and a.u == 0.4
    assert (a.n_plain, a.n) == (3, 3)                  # counted, kept or not


def test_a_stamped_value_pairs_with_its_command_and_learns_where_the_valve_clips():
    a = AppliedInput()
    a.plain(0.3)
    for k, v in enumerate((0.5, 2.0, -3.0)):
        a.sent(k, v)
    assert a.stamped(0, [0.5]) is False                # applied as asked
    assert a.paired and a.u is None                    # the plain values are not used now
    assert a.stamped(1, [1.5]) is True and a.clip == (-math.inf, 1.5)
    assert a.stamped(2, [-1.2]) is True and a.clip == (-1.2, 1.5)
    assert a.pair == (-3.0, -1.2)
    # a step's u: the last command within the levels the valve clips at
    assert a.of_wall_step(4.0) == 1.5 and a.of_wall_step(-4.0) == -1.2
    assert a.of_wall_step(0.7) == 0.7 and a.of_wall_step(None) is None


def test_what_answers_no_command_of_ours_is_ignored_and_a_non_finite_one_raises():
    a = AppliedInput()
    a.sent(10, 1.0)
    assert a.stamped(11, [0.0]) is None                # the safe voltage, or another's
    assert a.stamped(10, [0.5, 0.5]) is None           # not one value
    with pytest.raises(ValueError, match='non-finite'):
        a.stamped(10, [math.nan])
    assert a.clip == (-math.inf, math.inf)


def test_a_seconds_worth_of_commands_is_remembered():
    a = AppliedInput()
    for k in range(SENT_KEPT + 5):
        a.sent(k, 1.0)
    assert a.stamped(4, [1.0]) is None                 # forgotten
    assert a.stamped(5, [1.0]) is False                # the oldest kept


def test_lockstep_takes_the_kth_value_for_step_k_even_when_the_stream_runs_ahead():
    # a replayed plant publishes on its own schedule: a controller a step behind has the next
    # value already when it steps (seen over DDS under load: the latest value paired one period
    # late, and the replayed run left the recorded one at the first change of the applied u)
    a = AppliedInput()
    for u in (0.0, 0.1, 0.2, 0.3):
        a.plain(u)
    assert [a.of_step(k) for k in range(4)] == [0.0, 0.1, 0.2, 0.3]
    assert a.of_step(9) == 0.3                     # beyond what is kept: the latest
    a.plain(float('nan'))                          # counted, as the last good value
    a.restart(10)                                  # a pause: the next value is step 10's
    assert a.n == 10
    a.plain(0.5)
    a.plain(0.6)
    assert a.of_step(10) == 0.5 and a.of_step(11) == 0.6
    # wall mode takes none: the memory stays bounded
    w = AppliedInput()
    for i in range(3 * SENT_KEPT):
        w.plain(float(i))
    assert len(w._queue) == SENT_KEPT and w.of_step(3 * SENT_KEPT - 1) == 3 * SENT_KEPT - 1
