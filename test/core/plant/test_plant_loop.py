"""The plant's loop object without ROS: command age and order, the watchdog, lockstep, the ZOH
and RK4 integration, in milliseconds."""

import math

import pytest
from fakes import Clock, Log

from pam_control.core.plant.plant_loop import PlantLoop
from pam_control.core.config.settings import PlantSimSettings
from pam_control.core.config.scenario import load_scenario

MS = 1_000_000



def make(**settings):
    clock, log = Clock(50.0), Log()
    lp = PlantLoop(load_scenario('case1_sin').plant, PlantSimSettings(**settings), log=log,
                   clock=clock)
    return lp, clock, log


def test_a_young_stamped_command_is_applied_at_the_next_tick_and_saturated():
    lp, clock, _ = make()
    lp.command_stamped(100.0, 10 * MS, 11 * MS)
    assert lp.u == 0.0                            # not before the tick
    assert lp.tick(clock.t, 11 * MS, 1e-3) is False
    assert lp.u == pytest.approx(lp.u_M) and lp.u_stamp == 10 * MS    # (12)
    assert lp.stats()['loop_delay_p50_ms'] == pytest.approx(1.0)


def test_old_out_of_order_and_malformed_commands_are_rejected_and_never_applied():
    lp, clock, _ = make()                          # max age: 5 publish periods = 5 ms
    lp.command_stamped(1.0, 10 * MS, 20 * MS)      # 10 ms old
    lp.command_stamped(None, 11 * MS, 11 * MS)     # malformed
    lp.command_stamped(math.nan, 12 * MS, 12 * MS)
    lp.command_stamped(0.5, 13 * MS, 13 * MS)      # accepted
    lp.command_stamped(0.7, 12 * MS, 13 * MS)      # older than the accepted one
    lp.tick(clock.t, 13 * MS, 1e-3)
    assert lp.u == 0.5
    assert (lp.rejected_stale, lp.rejected_order, lp.ignored) == (1, 1, 2)
    window, _ = lp.window()
    assert window.rejected == 2 and window.received == 4


def test_a_command_that_ages_before_its_tick_is_rejected_too():
    lp, clock, _ = make()
    lp.command_stamped(1.0, 10 * MS, 11 * MS)
    lp.tick(clock.t, 16 * MS, 1e-3)               # a late tick: 6 ms > 5 ms
    assert lp.u == 0.0 and lp.rejected_stale == 1


def test_the_joint_rests_until_the_first_command_then_the_watchdog_guards_it():
    lp, clock, log = make(watchdog_timeout=0.1, safe_voltage=0.2)
    assert lp.tick(clock.t, 0, 1e-3) is True      # resting at x0, waiting (not a trip)
    assert lp.watchdog_trips == 0 and 'waiting for the first command' in log.lines[-1][1]
    lp.command_stamped(0.5, MS, MS)
    assert lp.tick(clock.t, MS, 1e-3) is False and lp.u == 0.5
    clock.t += 0.0995                             # engaged on the last tick before 0.1 s
    lp.tick(clock.t, 2 * MS, 1e-3)
    assert lp.safe and lp.u == 0.2 and lp.u_stamp == 0 and lp.watchdog_trips == 1
    assert lp.stats()['watchdog_engaged_after_s'] == [pytest.approx(0.0995)]
    lp.command_stamped(0.3, 200 * MS, 200 * MS)
    lp.tick(clock.t, 200 * MS, 1e-3)
    assert not lp.safe and lp.u == 0.3 and 'commands are back' in log.lines[-1][1]


def test_lockstep_takes_the_awaited_steps_command_only():
    lp, _, _ = make(mode='lockstep', control_rate=1000.0)
    lp.lockstep_time()
    lp.step_ns = 0
    assert lp.lockstep_command(0.5, 5 * MS) is False    # not the awaited step
    assert lp.lockstep_command(0.4, 500) is True        # within 1 us
    assert lp.lockstep_ready()
    lp.lockstep_step(timed_out=False)
    assert lp.k == 1 and lp.u == 0.4
    lp.lockstep_time()
    lp.step_ns = MS
    lp.lockstep_step(timed_out=True)                    # no command: the safe voltage
    assert lp.u == 0.0 and lp.lockstep_timeouts == 1
    assert lp.rejected_order == 1


def test_advance_is_rk4_with_the_input_held():
    # case1's plant (48) with a constant input, against the same RK4 written out here
    lp, _, _ = make()
    lp.apply(0.3)
    deriv = lp.plant.deriv
    x1, x2, h = lp.x1, lp.x2, 1e-3
    for j in range(4):
        t = j * h
        k1 = deriv(t, x1, x2, 0.3)
        k2 = deriv(t + h / 2, x1 + h / 2 * k1[0], x2 + h / 2 * k1[1], 0.3)
        k3 = deriv(t + h / 2, x1 + h / 2 * k2[0], x2 + h / 2 * k2[1], 0.3)
        k4 = deriv(t + h, x1 + h * k3[0], x2 + h * k3[1], 0.3)
        x1 += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        x2 += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    assert lp.advance(0.0, h, 4)
    assert (lp.x1, lp.x2) == pytest.approx((x1, x2), rel=1e-12, abs=1e-15)


def test_a_non_finite_state_is_not_kept():
    lp, _, _ = make()
    lp._deriv = lambda t, x1, x2, u: (math.nan, 0.0)     # a model that fails
    x = (lp.x1, lp.x2)
    assert lp.advance(0.0, 1e-3, 1) is False and (lp.x1, lp.x2) == x


def test_lockstep_starts_half_a_second_after_the_peers_match_or_late_without_them():
    lp, clock, _ = make(mode='lockstep', startup_timeout=10.0)
    assert lp.lockstep_peers(False) is None
    clock.t += 1.0
    assert lp.lockstep_peers(True) is None               # matched now: 0.5 s to settle
    clock.t += 0.49
    assert lp.lockstep_peers(False) is None              # a count that flickers is not reset
    clock.t += 0.02
    assert lp.lockstep_peers(False) == 'start'
    lp, clock, _ = make(mode='lockstep', startup_timeout=10.0)
    clock.t += 10.01
    assert lp.lockstep_peers(False) == 'late'


def test_a_waiting_step_resends_its_clock_then_times_out():
    lp, clock, _ = make(mode='lockstep', lockstep_timeout=1.0)
    assert lp.lockstep_wait() is None                    # nothing published yet
    lp.lockstep_sent()
    clock.t += 0.2
    assert lp.lockstep_wait() is None
    clock.t += 0.1
    assert lp.lockstep_wait() == 'resend'                # every 0.25 s, from the last one
    clock.t += 0.1
    assert lp.lockstep_wait() is None
    clock.t += 0.2
    assert lp.lockstep_wait() == 'resend'
    clock.t += 0.45
    assert lp.lockstep_wait() == 'timeout'
    lp.lockstep_step(timed_out=True)
    assert not lp.awaiting and lp.lockstep_wait() is None and lp.lockstep_timeouts == 1


def test_lockstep_reports_each_whole_sim_second_and_ends_after_the_duration():
    lp, _, _ = make(mode='lockstep', control_rate=100.0, duration=2.0)
    due = []
    for _ in range(201):
        lp.lockstep_time()
        lp.lockstep_step(timed_out=True)
        report, over = lp.lockstep_next()
        due.append((lp.k, report, over))
    assert [k for k, r, _ in due if r] == [100, 200]
    assert [k for k, _, o in due if o] == [201]          # 2 s simulated: steps 0..200


def test_a_lockstep_step_is_two_calls_begin_and_end():
    # what plant_sim calls: begin (the stamp of step k, its command awaited), end (the step run;
    # a report due, the run over), the same sequence as the fine-grained calls
    lp, _, _ = make(mode='lockstep', duration=0.002, control_rate=1000.0)
    assert lp.lockstep_begin() == 0 and lp.awaiting and lp.step_ns == 0
    assert lp.lockstep_command(0.1, 0) and lp.lockstep_ready()
    assert lp.lockstep_end(timed_out=False) == (False, False)   # the first report at 1 s
    assert not lp.awaiting and lp.k == 1 and lp.u == 0.1
    assert lp.lockstep_begin() == 1_000_000 and lp.t == 1.0 * (1.0 / 1000.0)
    assert lp.lockstep_end(timed_out=True) == (False, False)    # no command: safe voltage
    assert lp.u == 0.0 and lp.lockstep_timeouts == 1
    lp.lockstep_begin()
    assert lp.lockstep_end(timed_out=True)[1] is True          # steps 0..2 for 2 ms: over
