"""The reference node's rules without ROS (core.plant.windows): the windows, their timing in
sim time, the limits and their report."""

import math

from pam_control.core.config.settings import ReferenceNodeSettings
from pam_control.core.plant.reference import SinReference, make_reference
from pam_control.core.plant.windows import ReferenceWindows

SIN = make_reference(SinReference())


def test_a_window_on_the_grid_holds_the_offline_simulators_floats():
    w = ReferenceWindows(SIN, ReferenceNodeSettings(points=4, point_period=0.001))
    t = 0.1 + 0.2                   # 0.30000000000000004: k0 = 300 all the same
    samples, why = w.samples(t, on_grid=True)
    assert samples == [SIN((300 + i) * 0.001) for i in range(4)] and why == ''
    off, _ = w.samples(0.3005, on_grid=True)        # not on the grid: t + i h
    assert off == [SIN(0.3005 + i * 0.001) for i in range(4)]
    assert w.offsets == [(0, 0), (0, 1_000_000), (0, 2_000_000), (0, 3_000_000)]


def test_a_window_is_due_each_period_of_sim_time_and_again_for_a_repeated_clock():
    w = ReferenceWindows(SIN, ReferenceNodeSettings(rate=100.0))
    ms = 1_000_000
    assert w.on_clock(0) == (False, True)           # the first /clock: a window
    assert w.on_clock(1 * ms) == (False, False)
    assert w.on_clock(1 * ms) == (False, True)      # the same /clock again: sent again
    assert w.on_clock(10 * ms - 999) == (False, True)   # a stamp rounded short of 10 ms
    assert w.on_clock(11 * ms) == (False, False)
    assert w.on_clock(1000 * ms) == (True, True)    # a whole second: the limits' report too
    assert w.on_clock(1001 * ms)[0] is False


def test_the_limits_clamp_say_each_excursion_once_and_report_the_window():
    w = ReferenceWindows(SIN, ReferenceNodeSettings(points=3, position_limits=(-0.5, 0.5)))
    samples, why = w.samples(math.pi / 2)           # y_r = 1 > 0.5
    assert [s[0] for s in samples] == [0.5, 0.5, 0.5] and 'position limit' in why
    assert w.samples(math.pi / 2 + 0.01)[1] == ''   # the same excursion: said once
    assert w.report() == (True, 'y_r beyond the joint limits: 2 samples clamped in the last '
                                'second', [('position_limits', [-0.5, 0.5]),
                                           ('velocity_limit', math.inf),
                                           ('reference_clamped_samples', 2),
                                           ('reference_clamped_window', 2),
                                           ('reference_excursions', 1)])
    assert w.report()[:2] == (False, 'y_r within the joint limits')
    w.set_settings(ReferenceNodeSettings(points=3))                 # limits lifted at run time
    assert w.samples(math.pi / 2)[0][0][0] == 1.0


def test_wall_time_counts_from_the_first_command_and_a_short_window_is_said():
    w = ReferenceWindows(SIN, ReferenceNodeSettings())
    assert w.wall_t(5_000_000_000) == 0.0           # no first command yet: y_r(0)
    w.t0_ns = 2_000_000_000
    assert w.wall_t(1_000_000_000) == 0.0 and w.wall_t(2_500_000_000) == 0.5
    assert w.short_window() == ''                   # 12 x 1 ms covers 10 ms
    assert '5 x 0.001 s does not cover' in ReferenceWindows(
        SIN, ReferenceNodeSettings(points=5)).short_window()
