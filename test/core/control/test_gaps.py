"""GapWatch: the period learnt from the stamps, input gaps and the hold of u after them."""

from fakes import Clock, Log

from pam_control.core.config.settings import ControllerNodeSettings
from pam_control.core.control.gaps import LONG_STEPS, GapWatch


def watch(lockstep=False):
    log, clock = Log(), Clock()
    return GapWatch(ControllerNodeSettings(), lockstep, log, clock), log, clock


def test_the_period_is_a_running_mean_of_the_stamps_spacing():
    g, log, _ = watch()
    assert g.dt(0.005, 0.0, False) == (0.005, False) and g.period == 0.005
    assert g.dt(0.006, 0.0, False) == (0.006, False)
    assert g.period == 0.99 * 0.005 + 0.01 * 0.006 and not log.lines


def test_a_long_step_is_a_gap_said_once_and_u_is_held_after_it():
    g, log, clock = watch()
    g.dt(0.005, 0.0, False)
    gp = ControllerNodeSettings().gap_periods
    assert g.dt(1.0, clock.t, False) == (0.005, True)          # integrated over one period
    assert g.count == g.window == 1 and 'input gap: joint_states stamps 1.000 s apart' \
        in log.lines[-1][1]
    # u unknown for gap_periods steps and twice that in time
    held = [g.held(clock.t) for _ in range(int(gp) + 2)]
    assert held[:int(gp)] == [True] * int(gp)
    clock.t += 2.0 * gp * 0.005 + 1e-6
    assert not g.held(clock.t) and g.hold_until == 0.0
    # a gap that watch() saw while it lasted is not counted again at its end
    g2, log2, _ = watch()
    g2.dt(0.005, 0.0, False)
    assert g2.dt(1.0, 0.0, True) == (0.005, True) and g2.count == 0


def test_long_steps_in_a_row_are_a_longer_period_learnt_again():
    g, log, _ = watch()
    g.dt(0.005, 0.0, False)
    out = [g.dt(0.05, 0.0, False) for _ in range(LONG_STEPS)]
    assert [gap for _, gap in out] == [True] * (LONG_STEPS - 1) + [False]
    assert g.period == 0.05 and 'learnt again' in log.lines[-1][1]


def test_watch_says_a_gap_when_it_starts_and_what_it_lacks():
    g, log, clock = watch()
    g.watch(None)                                  # no period yet: nothing to judge
    assert not g.in_gap
    g.dt(0.005, 0.0, False)
    g.back(clock.t)
    g.last_js = clock.t
    clock.t += 0.5
    g.watch(5_000_000)
    assert g.in_gap and g.count == 1 and 'input gap: no joint_states for 0.500 s' \
        in log.lines[-1][1]
    g.last_js = clock.t                            # joint states again, no step runs
    g.watch(5_000_000)
    assert 'goes on: no current reference (joint_states arrive)' in log.lines[-1][1]
    assert g.count == 1 and g.open_gap(clock.t).startswith('no current reference')
    assert g.back(clock.t) is True and not g.in_gap and 'inputs back' in log.lines[-1][1]
    assert g.open_gap(clock.t) is None


def test_a_resume_holds_u_and_lockstep_holds_by_steps_only():
    g, _, clock = watch(lockstep=True)
    g.dt(0.001, 0.0, False)
    g.resume()
    assert g.hold > 0 and g.hold_until == 0.0
