"""Arming, disarming, reset of a latched ERROR, and a reference clamped to the joint's limits,
on the loop objects without ROS (what the lifecycle node and the ~/reset service call)."""

import dataclasses
import math

import pytest
from fakes import Clock, Log

from pam_control.core.control.control_loop import JOINT, ControllerLoop
from pam_control.core.config.settings import ERROR, OK, WARN, ControllerNodeSettings
from pam_control.core.config.scenario import load_scenario, resolve_b0

MS = 1_000_000


def make(lockstep=False, scenario='case1_sin', **settings):
    sc = load_scenario(scenario)
    cfg = dataclasses.replace(sc.controller, b0=resolve_b0(sc))
    clock, log = Clock(), Log()
    loop = ControllerLoop(cfg, ControllerNodeSettings(**settings), lockstep=lockstep, log=log,
                          clock=clock)
    return loop, clock, log


def feed(loop, clock, k0, k1, x1=0.0, x2=0.0, y=0.0, yd=0.0, names=(JOINT,)):
    """Wall mode, 1 ms steps k0..k1-1: a reference sample and a joint state each."""
    out = []
    for k in range(k0, k1):
        clock.t += 1e-3
        loop.reference([(k * MS, [y], [yd], [0.0])])
        out += loop.joint_state(k * MS, list(names), [x1] * len(names), [x2] * len(names),
                                k * MS)
    return out


# -- arming and disarming ---------------------------------------------------------------------
def test_disarm_sends_the_safe_voltage_once_then_nothing_and_keeps_the_estimates():
    loop, clock, log = make(safe_voltage=0.3)
    feed(loop, clock, 1, 200, x1=0.05, y=0.0)
    est = (loop.ctrl.d1_hat, loop.ctrl.d2_hat, loop.ctrl.D_hat)
    r = loop.deactivate()
    assert r.command == 0.3 and r.signals is None and r.stamp_ns == 199 * MS
    assert feed(loop, clock, 200, 300, x1=0.05) == []         # nothing while disarmed
    assert (loop.ctrl.d1_hat, loop.ctrl.d2_hat, loop.ctrl.D_hat) == est
    assert loop.observed == (299 * MS, 0.05, 0.0)             # inputs still checked
    level, message, values = loop.report()
    assert level == OK and 'inactive' in message and dict(values)['active'] == 'no'


def test_rearm_is_bumpless_no_integration_across_the_pause_and_delta_u_zero():
    loop, clock, _ = make()
    run = feed(loop, clock, 1, 300, x1=0.02, y=0.0)
    before = run[-1].signals
    loop.deactivate()
    feed(loop, clock, 300, 2300, x1=0.02)                     # 2 s disarmed
    loop.activate()
    (r,) = feed(loop, clock, 2300, 2301, x1=0.02, y=0.0)
    s = r.signals
    # r1, r2 and the estimates go on from before (not integrated over 2 s), delta_u = 0
    assert s.delta_u == 0.0
    assert abs(s.r2) <= 2 * max(abs(before.r2), 1e-9) and abs(s.v) <= 2 * abs(before.v) + 1e-9
    assert (s.d1_hat, s.d2_hat) == pytest.approx((before.d1_hat, before.d2_hat), abs=1e-3)
    assert loop.gap.count == 0                                     # a pause is not an input gap


def test_lockstep_rearm_does_not_wait_for_applied_values_of_the_pause():
    loop, _, _ = make(lockstep=True)
    loop.applied(0.0)
    steps = []
    for k in range(0, 50):
        loop.reference([(k * MS, [0.0], [0.0], [0.0])])
        steps += loop.joint_state(k * MS, [JOINT], [0.01], [0.0])
        steps += loop.applied(steps[-1].command if steps else 0.0)
    loop.deactivate()
    for k in range(50, 60):                                   # the plant goes on meanwhile
        loop.reference([(k * MS, [0.0], [0.0], [0.0])])
        loop.applied(0.0)
        assert loop.joint_state(k * MS, [JOINT], [0.01], [0.0]) == ()
    loop.activate()
    loop.reference([(60 * MS, [0.0], [0.0], [0.0])])
    loop.applied(0.0)
    (r,) = loop.joint_state(60 * MS, [JOINT], [0.01], [0.0])
    assert r.signals is not None and r.signals.delta_u == 0.0


# -- reset --------------------------------------------------------------------------------------
def diverge(loop, clock):
    feed(loop, clock, 1, 10, x1=0.0)
    feed(loop, clock, 10, 11, x1=5.0)                         # beyond state_bound 1
    assert loop.diverged is not None


def test_reset_after_divergence_resumes_when_the_state_is_back():
    loop, clock, log = make(state_bound=1.0, safe_voltage=0.25)
    diverge(loop, clock)
    assert [r.command for r in feed(loop, clock, 11, 20, x1=0.0)] == [0.25] * 9
    ok, msg = loop.reset()
    assert ok and 'cleared' in msg and loop.diverged is None and loop.resets == 1
    (r,) = feed(loop, clock, 20, 21, x1=0.0)
    assert r.signals is not None and r.signals.delta_u == 0.0
    assert r.signals.r1 == 0.0 or abs(r.signals.r1) < 1e-6
    assert loop.report()[0] != ERROR


@pytest.mark.parametrize('x1, x2, why', [
    (4.5, 0.0, 'state_bound'),
    (0.5, 0.0, 'position_limits'),
    (0.0, 2.0, 'velocity_limit'),
])
def test_reset_is_refused_with_the_reason_while_the_state_is_unsafe(x1, x2, why):
    loop, clock, log = make(state_bound=4.0, position_limits=(-0.4, 0.4), velocity_limit=1.0)
    feed(loop, clock, 1, 10)
    feed(loop, clock, 10, 11, x1=9.0)
    feed(loop, clock, 11, 12, x1=x1, x2=x2)
    ok, msg = loop.reset()
    assert not ok and why in msg and loop.diverged is not None
    assert ('warn', msg) in log.lines
    # back inside: accepted
    feed(loop, clock, 12, 13, x1=0.0, x2=0.0)
    assert loop.reset()[0]


def test_reset_is_refused_without_a_recent_joint_state():
    loop, clock, _ = make(state_bound=1.0)
    diverge(loop, clock)
    ok, msg = loop.reset()                                    # no sample since the latch
    assert not ok and 'not known' in msg
    feed(loop, clock, 11, 12, x1=0.0)
    clock.t += 5.0                                            # then silence
    ok, msg = loop.reset()
    assert not ok and 'no joint state for more than' in msg


def test_reset_judges_only_samples_after_the_latch():
    # a sample observed while disarmed, before the divergence, does not make a reset safe
    loop, clock, _ = make(state_bound=1.0)
    feed(loop, clock, 1, 10)
    loop.deactivate()
    feed(loop, clock, 10, 20, x1=0.0)                         # observed, harmless
    loop.activate()
    feed(loop, clock, 20, 21, x1=5.0)                         # diverges on this one
    assert loop.diverged is not None
    ok, msg = loop.reset()
    assert not ok and 'not known' in msg


def test_reset_is_refused_outside_the_recoverable_region():
    # case1 with a known u_M: a state far out on the unstable mode is not recoverable
    loop, clock, _ = make(unrecoverable_action='safe_voltage', state_bound=100.0)
    feed(loop, clock, 1, 10)
    feed(loop, clock, 10, 12, x1=20.0, x2=20.0)
    assert loop.diverged is not None and 'recoverable' in loop.diverged
    ok, msg = loop.reset()
    assert not ok and 'recoverable region' in msg
    feed(loop, clock, 12, 13, x1=0.0, x2=0.0)
    assert loop.reset()[0]


def test_reset_after_the_end_stop_latch_with_the_safe_voltage_action():
    loop, clock, _ = make(lockstep=True, latch_timeout=0.05, latch_action='safe_voltage')
    loop.applied(0.0)
    for k in range(1, 120):
        loop.reference([(k * MS, [0.5], [0.0], [0.0])])
        loop.applied(0.0)
        loop.joint_state(k * MS, [JOINT], [0.0], [0.0])
    assert 'end-stop latch' in (loop.diverged or '')
    ok, msg = loop.reset()
    assert ok and not loop.latch.latched and loop.diverged is None


def test_reset_of_a_report_latch_and_of_nothing():
    loop, clock, _ = make()
    assert loop.reset() == (True, 'nothing latched: nothing to reset')
    loop.latch.latched = True
    ok, msg = loop.reset()
    assert ok and 'report' in msg and not loop.latch.latched


def test_estimates_beyond_the_signal_bound_start_again_from_the_initial_ones():
    loop, clock, _ = make(state_bound=1.0)
    diverge(loop, clock)
    loop.ctrl.d1_hat = math.inf
    feed(loop, clock, 11, 12, x1=0.0)
    ok, msg = loop.reset()
    assert ok and 'controller.initial' in msg
    assert loop.ctrl.d1_hat == loop.cfg.initial.d1_hat


# -- joint limits -------------------------------------------------------------------------------
def test_the_controller_clamps_a_reference_beyond_the_limits_and_warns_once_per_excursion():
    loop, clock, log = make(position_limits=(-0.5, 0.5), velocity_limit=2.0)
    r = feed(loop, clock, 1, 100, x1=0.5, y=0.8)              # one excursion
    assert r[-1].signals.e == pytest.approx(0.0)              # e against the clamped 0.5
    feed(loop, clock, 100, 110, y=0.0)
    feed(loop, clock, 110, 120, y=-0.9)                       # a second one
    feed(loop, clock, 120, 130, y=0.0)
    feed(loop, clock, 130, 135, y=0.0, yd=3.0)                # a third: too fast
    warns = [m for lv, m in log.lines if lv == 'warn' and 'reference clamped' in m]
    assert len(warns) == 3 and 'velocity limit' in warns[2]
    level, message, values = loop.report()
    v = dict(values)
    assert v['reference_excursions'] == '3' and int(v['reference_clamped_steps']) == 99 + 10 + 5
    assert level == WARN and 'joint limits' in message


def test_the_first_arming_changes_nothing_of_the_first_steps():
    # autostart arms a loop that has never stepped: no delta_u hold, no lockstep bookkeeping,
    # so a lockstep run equals the offline one from step 0 (seen: a hold of 5 steps made the
    # DDS lockstep run differ from pam-sim by 2e-3 rad)
    runs = []
    for armed_late in (False, True):
        loop, _, _ = make(lockstep=True)
        if armed_late:
            loop.active = False
            loop.activate()
        loop.applied(0.3)
        out = []
        for k in range(0, 20):
            loop.reference([(k * MS, [0.5], [0.0], [0.0])])
            out += loop.joint_state(k * MS, [JOINT], [0.0], [0.0])
            out += loop.applied(0.3)              # a valve that clips: delta_u != 0
        runs.append([r.command for r in out])
    assert runs[0] == runs[1] and len(runs[0]) == 20


def test_a_disarmed_controller_reports_no_saturation():
    # seen over DDS: every report after deactivate read saturation_fraction 0.496 (the safe
    # voltage the valve applies, paired with the last commands), against 0.000 while active
    loop, clock, _ = make(safe_voltage=0.0)
    for k in range(1, 200):
        clock.t += 1e-3
        loop.reference([(k * MS, [0.0], [0.0], [0.0])])
        (r,) = loop.joint_state(k * MS, [JOINT], [0.05], [0.0], k * MS)
        loop.applied_stamped(k * MS, [r.command * 0.5])     # clipped: saturated while active
    assert float(dict(loop.report()[2])['saturation_fraction']) > 0.9
    loop.deactivate()
    for k in range(200, 400):
        clock.t += 1e-3
        loop.joint_state(k * MS, [JOINT], [0.05], [0.0], k * MS)
        loop.applied_stamped(0, [0.0])                      # the safe voltage, applied
        loop.applied_stamped(199 * MS, [0.0])               # ... against our last command
    level, message, values = loop.report()
    assert 'inactive' in message and float(dict(values)['saturation_fraction']) == 0.0


def test_a_late_answer_to_the_last_command_before_a_disarm_sets_no_clip_level():
    # seen over DDS under load (stop 37's CI): the disarm's safe voltage carries the stamp of
    # the last command; the valve's answer to that command came after it, was paired with
    # the safe voltage (0 V) and read as a clip at the command's level: after the re-arm every
    # command was "clipped" there and r2 wound up to 1.03 against 0 before the disarm
    loop, clock, _ = make(scenario='physical_sin', safe_voltage=0.0)

    def run(k0, k1, x1):
        out = []
        for k in range(k0, k1):
            clock.t += 1e-3
            loop.reference([(k * MS, [0.0], [0.0], [0.0])])
            (r,) = loop.joint_state(k * MS, [JOINT], [x1], [0.0], k * MS)
            if k < k1 - 1:
                loop.applied_stamped(k * MS, [r.command])       # applied as asked
            out.append(r)
        return out

    last = run(1, 200, 0.05)[-1]
    clip = loop.applied_input.clip
    assert abs(last.command) > 0.01 and clip[0] < last.command < clip[1], (last.command, clip)
    loop.deactivate()                                   # safe voltage at stamp 199 ms
    loop.applied_stamped(199 * MS, [last.command])      # the late answer to the last command
    loop.applied_stamped(199 * MS, [0.0])               # ... and the safe voltage's
    assert loop.applied_input.clip == clip
    for k in range(200, 300):
        clock.t += 1e-3
        loop.joint_state(k * MS, [JOINT], [0.05], [0.0], k * MS)
    loop.activate()
    after = run(300, 400, 0.05)
    assert all(r.signals.delta_u == 0.0 for r in after), [r.signals.delta_u for r in after]
    assert max(abs(r.signals.r2) for r in after) == 0.0


def test_the_tracking_error_is_reported_and_warns_above_its_threshold():
    loop, clock, _ = make()
    feed(loop, clock, 1, 101, x1=0.05, y=0.0)         # e = 0.05 rad for 100 steps
    level, message, values = loop.report()
    v = dict(values)
    assert float(v['tracking_rms']) == pytest.approx(0.05, rel=1e-3)
    assert float(v['tracking_max']) == pytest.approx(0.05, rel=1e-3)
    assert level == OK, message                        # under the default 0.1 rad
    loop, clock, _ = make(tracking_warn=0.02)
    feed(loop, clock, 1, 101, x1=0.05, y=0.0)
    level, message, _ = loop.report()
    assert level == WARN and 'tracking error 0.05 rad RMS' in message
    # a new window: the figures start again
    feed(loop, clock, 101, 201, x1=0.001, y=0.0)
    level, message, values = loop.report()
    assert float(dict(values)['tracking_max']) == pytest.approx(0.001, rel=1e-3)
    assert level == OK, message


def test_lockstep_pairs_each_step_with_its_own_applied_value_when_the_stream_runs_ahead():
    # a replayed plant (replay --clock) publishes on the bag's schedule, not in answer to the
    # commands: a controller a step behind holds the next step's valve_applied when it steps
    loop, _, _ = make(lockstep=True)
    loop.reference([(k * MS, [0.0], [0.0], [0.0]) for k in range(3)])
    loop.applied(0.0)                                         # step 0's (the initial u)
    (r0,) = loop.joint_state(0, [JOINT], [0.01], [0.0])
    loop.applied(r0.command)                                  # step 1's: command 0 applied
    loop.applied(0.123)                                       # step 2's, already here
    (r1,) = loop.joint_state(MS, [JOINT], [0.01], [0.0])
    assert r1.signals.delta_u == 0.0                          # 0.123 - v would be the bug's
