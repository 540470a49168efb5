"""The controller's loop object without ROS: what the node does with each input, in milliseconds.

Each test feeds plain values to :class:`ControllerLoop` as the node would from its messages, with
a clock the test moves, and checks the command, the counts and the report.
"""

import math

import pytest
from fakes import Clock, Log

from pam_control.core.control.control_loop import (JOINT, ControllerLoop, held_reference,
                                                   left_bounds, matched_reference)
from pam_control.core.control.controller import Signals
from pam_control.core.config.settings import ERROR, WARN, ControllerNodeSettings
from pam_control.core.config.scenario import load_scenario, resolve_b0

MS = 1_000_000          # ns



def make(lockstep=False, **settings):
    sc = load_scenario('case1_sin')
    import dataclasses
    cfg = dataclasses.replace(sc.controller, b0=resolve_b0(sc))
    clock, log = Clock(), Log()
    loop = ControllerLoop(cfg, ControllerNodeSettings(**settings), lockstep=lockstep, log=log,
                          clock=clock)
    return loop, clock, log


def window(t0_ns, n=12, period_ns=MS):
    """A reference window of y_r = 0.1 t (constant slope), n samples from t0."""
    return [(t0_ns + i * period_ns, [0.1 * (t0_ns + i * period_ns) * 1e-9], [0.1], [0.0])
            for i in range(n)]


def js(loop, ns, x1=0.0, x2=0.0, now_ns=None, names=(JOINT,)):
    return loop.joint_state(ns, list(names), [x1] * len(names), [x2] * len(names),
                            ns if now_ns is None else now_ns)


def test_a_valid_joint_state_with_a_current_reference_steps_once():
    loop, _, _ = make()
    loop.reference(window(0))
    (r,) = js(loop, 2 * MS, x1=0.01)
    assert r.stamp_ns == 2 * MS and r.signals is not None
    assert r.command == r.signals.v_cmd and math.isfinite(r.command)
    # the reference held to the stamp: y_r(2 ms) of the window's slope
    assert r.signals.e == pytest.approx(0.01 - 0.1 * 0.002)
    assert loop.steps == 1 and loop.rejected == 0


@pytest.mark.parametrize('names, pos, vel, why', [
    (['other'], [0.0], [0.0], "without 'pam_joint'"),
    ([JOINT], [0.0, 1.0], [0.0], 'wrong length'),
    ([JOINT], [math.nan], [0.0], 'non-finite'),
    ([JOINT], [0.0], [math.inf], 'non-finite'),
])
def test_malformed_joint_states_are_rejected_and_counted(names, pos, vel, why):
    loop, _, log = make()
    loop.reference(window(0))
    assert loop.joint_state(MS, names, pos, vel, MS) == ()
    assert loop.rejected == 1 and loop.steps == 0
    assert why in log.lines[-1][1]


def test_out_of_order_and_repeated_stamps_are_rejected():
    loop, _, _ = make()
    loop.reference(window(0))
    assert js(loop, 3 * MS)
    assert js(loop, 3 * MS) == () and js(loop, 2 * MS) == ()
    assert loop.rejected == 2 and loop.steps == 1


def test_a_stale_joint_state_is_rejected_and_the_clock_offset_reported():
    loop, _, _ = make(stale_timeout=0.5)
    loop.reference(window(0))
    assert js(loop, MS, now_ns=MS + 600 * MS) == ()
    assert loop.rejected == 1
    level, message, values = loop.report()
    assert level == WARN and 'not used' in message
    assert float(dict(values)['stamp_offset_max_ms']) == pytest.approx(600.0)


def test_no_reference_within_0_1_s_is_no_step():
    loop, _, log = make()
    assert js(loop, MS) == ()                      # none yet
    loop.reference(window(0))
    assert js(loop, 200 * MS) == ()                # 0.19 s after the window's last sample
    assert loop.rejected == 2 and 'no current reference' in log.lines[-1][1]


def test_reference_windows_are_validated():
    loop, _, _ = make()
    assert loop.reference([]) == ()
    assert loop.reference([(0, [0.0], [0.0], [math.nan])]) == ()
    assert loop.reference([(0, [0.0, 1.0], [0.0], [0.0])]) == ()
    assert loop.reference([(5, [0.0], [0.0], [0.0]), (5, [0.0], [0.0], [0.0])]) == ()
    assert loop.rejected == 4 and not loop.windows


def test_held_and_matched_reference():
    w = [([0, 10 * MS], [(1.0, 2.0, 4.0), (3.0, 0.0, 0.0)])]
    # second-order hold from the sample at or before the stamp
    y, yd, ydd = held_reference(w, 5 * MS)
    assert (y, yd, ydd) == pytest.approx((1.0 + 0.005 * 2.0 + 0.5 * 0.005 ** 2 * 4.0,
                                          2.0 + 0.005 * 4.0, 4.0))
    assert held_reference(w, 10 * MS + 200 * MS) is None
    assert matched_reference(w, 10 * MS + 999) == (3.0, 0.0, 0.0)    # within 1 us
    assert matched_reference(w, 5 * MS) is None


def test_a_gap_resumes_bumplessly_and_holds_delta_u():
    loop, clock, log = make(gap_periods=5.0)
    loop.reference(window(0, n=40))
    for k in range(1, 11):
        clock.t += 0.001
        (r,) = js(loop, k * MS, x1=0.001 * k)
    est = (loop.ctrl.d1_hat, loop.ctrl.d2_hat, loop.ctrl.D_hat)
    clock.t += 0.05
    loop.watch_gap()
    assert loop.gap.in_gap and loop.gap.count == 1
    assert 'input gap: no joint_states' in log.lines[-1][1]
    loop.reference(window(60 * MS, n=40))
    (r,) = loop.joint_state(60 * MS, [JOINT], [0.01], [0.0], 60 * MS)
    # no Euler step across the gap: the estimates are those of before it; delta_u = 0
    assert (r.signals.d1_hat, r.signals.d2_hat, r.signals.D_hat) == est
    assert r.signals.delta_u == 0.0
    assert not loop.gap.in_gap and 'inputs back' in log.lines[-1][1]
    # and delta_u = 0 for gap_periods steps after it, whatever u says
    for k in range(61, 66):
        (r,) = loop.joint_state(k * MS, [JOINT], [0.01], [0.0], k * MS)
        assert r.signals.delta_u == 0.0
    assert loop.clamped == 0


def test_a_gap_of_the_reference_is_named_as_such_even_when_it_starts_with_the_plant_stalled():
    loop, clock, log = make(gap_periods=5.0)
    loop.reference(window(0, n=40))
    for k in range(1, 11):
        clock.t += 0.001
        js(loop, k * MS)
    # the reference stops, joint states go on: a gap of the reference
    for k in range(11, 400):
        clock.t += 0.001
        js(loop, k * MS)
        loop.watch_gap()
    gaps = [m for _, m in log.lines if 'input gap' in m]
    assert loop.gap.count == 1 and len(gaps) == 1, gaps
    assert gaps[0].startswith('input gap: no current reference (joint_states arrive)')

    # the plant stalls when the gap starts (no joint states either), then comes back
    loop, clock, log = make(gap_periods=5.0)
    loop.reference(window(0, n=40))
    for k in range(1, 11):
        clock.t += 0.001
        js(loop, k * MS)
    for _ in range(5):
        clock.t += 0.01
        loop.watch_gap()
    assert 'input gap: no joint_states' in log.lines[-1][1]
    for k in range(200, 300):           # stamps beyond the reference's hold: no step
        clock.t += 0.001
        js(loop, k * MS)
        loop.watch_gap()
    gaps = [m for _, m in log.lines if 'input gap' in m]
    assert loop.gap.count == 1, gaps
    assert gaps[-1] == 'input gap goes on: no current reference (joint_states arrive)', gaps
    assert len(gaps) == 2


def test_a_gap_this_process_did_not_watch_is_counted_and_logged_at_the_step():
    # the controller itself stalled (SIGSTOP): its first step after is 0.5 s from the last
    loop, clock, log = make(gap_periods=5.0)
    loop.reference(window(0, n=40))
    for k in range(1, 11):
        clock.t += 0.001
        js(loop, k * MS)
    loop.reference(window(510 * MS, n=40))
    clock.t += 0.5
    (r,) = js(loop, 510 * MS)
    assert loop.gap.count == 1 and r.signals.delta_u == 0.0
    assert 'input gap' in log.lines[-1][1] and 'resuming with r1, r2' in log.lines[-1][1]
    loop.watch_gap()                    # the step ran just now: no second count
    assert loop.gap.count == 1


def test_dt_is_clamped():
    loop, _, _ = make(dt_max=0.002, gap_periods=1e6)
    loop.reference(window(0, n=12))
    js(loop, MS)
    js(loop, 2 * MS)
    js(loop, 6 * MS)                    # 4 ms: clamped to 2 ms
    assert loop.clamped == 1


def test_divergence_latches_the_safe_voltage_and_says_why():
    loop, _, log = make(state_bound=1.0, safe_voltage=0.25)
    loop.reference(window(0))
    (r,) = js(loop, MS, x1=2.0)
    assert r.signals is None and r.command == 0.25
    assert 'state left its bound 1' in loop.diverged
    (r,) = js(loop, 2 * MS, x1=0.0)                # latched: still safe
    assert r.command == 0.25
    level, message, _ = loop.report()
    assert level == ERROR and message.startswith('diverged')


def test_left_bounds_is_one_rule_for_node_and_simulator():
    sig = Signals(*([0.0] * 16))
    assert left_bounds(0.1, 0.1, sig, 50.0, 1e6) is None
    assert 'x1=60' in left_bounds(60.0, 0.0, sig, 50.0, 1e6)
    assert left_bounds(0.0, 0.0, sig._replace(d2_hat=-2e6), 50.0, 1e6).startswith('d2_hat')
    assert left_bounds(0.0, 0.0, sig._replace(v=math.nan), 50.0, 1e6).startswith('v ')


def test_the_end_stop_latch_engages_on_a_still_saturated_joint():
    loop, clock, log = make(lockstep=True, latch_timeout=0.05, latch_action='safe_voltage')
    loop.reference(window(0, n=200))
    results = []
    # a joint that does not move while the valve applies nothing of large commands
    for k in range(1, 120):
        loop.reference([(k * MS, [0.5], [0.0], [0.0])])
        results += loop.applied(0.0)
        results += loop.joint_state(k * MS, [JOINT], [0.0], [0.0])
    assert loop.latch.latched and 'end-stop latch' in (loop.diverged or '')
    assert results[-1].command == 0.0 and results[-1].signals is None


def test_lockstep_waits_for_the_reference_and_the_applied_input_of_each_step():
    loop, _, _ = make(lockstep=True)
    assert loop.applied(0.0) == ()                 # the u before step 0
    assert loop.joint_state(0, [JOINT], [0.0], [0.0]) == ()     # no reference sample yet
    (r0,) = loop.reference([(0, [0.0], [0.1], [0.0]), (MS, [0.0001], [0.1], [0.0])])
    assert r0.stamp_ns == 0
    assert loop.joint_state(MS, [JOINT], [0.0], [0.0]) == ()    # the u of step 0 not yet
    (r1,) = loop.applied(r0.command)
    assert r1.stamp_ns == MS and r1.signals.delta_u == pytest.approx(0.0, abs=1e-12)


def test_wall_mode_pairs_applied_values_with_their_commands():
    loop, _, _ = make()
    loop.reference(window(0, n=40))
    (r,) = js(loop, MS, x1=0.3)
    loop.applied_stamped(MS, [r.command * 0.5])    # the valve clipped it at half
    loop.applied_stamped(123, [1.0])               # not a command of ours: ignored
    loop.applied_stamped(MS, [1.0, 2.0])           # malformed: ignored
    (r2,) = js(loop, 2 * MS, x1=0.3)
    # delta_u of the next step: what the valve applies of the last command at the clip level
    assert r2.signals.u == pytest.approx(r.command * 0.5)
    _, _, values = loop.report()
    assert float(dict(values)['saturation_fraction']) == 1.0


def test_reconfigure_keeps_the_state():
    loop, _, _ = make()
    loop.reference(window(0, n=40))
    for k in range(1, 6):
        js(loop, k * MS, x1=0.01)
    c = loop.ctrl
    before = (c.r1, c.r2, c.d1_hat, c.d2_hat, c.D_hat, c.last_v)
    import dataclasses
    loop.reconfigure(dataclasses.replace(loop.cfg, gains=dataclasses.replace(loop.cfg.gains,
                                                                             c1=3.0)))
    c = loop.ctrl
    assert (c.r1, c.r2, c.d1_hat, c.d2_hat, c.D_hat, c.last_v) == before
    assert c.gains.c1 == 3.0


def test_warm_start_and_save_state(tmp_path):
    path = tmp_path / 'state.json'
    loop, _, log = make(state_file=str(path), warm_start=True)
    loop.warm_start()
    assert 'no ' in log.lines[-1][1]
    loop.ctrl.set_estimates(0.3, -0.4, 0.05)
    loop.save_state()
    again, _, log = make(state_file=str(path), warm_start=True)
    again.warm_start()
    assert (again.ctrl.d1_hat, again.ctrl.d2_hat, again.ctrl.D_hat) == (0.3, -0.4, 0.05)
    path.write_text('{"d1_hat": "nan"')
    bad, _, log = make(state_file=str(path), warm_start=True)
    bad.warm_start()
    assert log.lines[-1][0] == 'error' and 'not a valid state file' in log.lines[-1][1]


def test_a_period_learnt_from_two_samples_in_a_burst_is_learnt_again():
    # a plant's timer that catches up publishes two samples 0.2 ms apart; learnt from them,
    # the period made every later 5 ms sample a gap (200 input gaps a second at 200 Hz, seen
    # over DDS on a loaded machine). Longer steps in a row are a longer period, not gaps
    loop, clock, log = make(gap_periods=5.0)
    five = 5 * MS
    loop.reference(window(0, n=300, period_ns=five))
    stamps = [five, five + MS // 5] + [five * k for k in range(2, 200)]
    for ns in stamps:
        clock.t = ns * 1e-9
        js(loop, ns, x1=0.001)
    assert loop.gap.count <= 2, loop.gap.count
    assert loop.gap.period == pytest.approx(0.005, rel=0.05), loop.gap.period
    assert any('period' in m for _, m in log.lines), log.lines
