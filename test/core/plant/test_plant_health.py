"""plant_sim's health rule (core.plant.health) as a pure function: diagnostic level and
message from plain numbers."""

from pam_control.core.config.settings import ERROR, OK, WARN, PlantSimSettings
from pam_control.core.plant.health import PlantWindow, plant_health

S = PlantSimSettings()
P = 0.001        # 1 kHz


def window(**kw):
    base = dict(commanded=True, watchdog_engaged=False, trips_window=0, trips_total=0,
                received=1000, rejected=0, delay_p50=0.0012, ignored_total=0, period=P)
    base.update(kw)
    return PlantWindow(**base)


def test_a_healthy_loaded_loop_is_ok():
    # what a quiet 1 kHz loop on this 2-core machine shows in a second: a median delay of a
    # period or two, single commands near max_command_age, a few percent rejected. It was WARN
    # in 24 of 28 reports when the worst sample and any rejection were judged
    assert plant_health(window(delay_p50=0.0019, rejected=46), S) == (OK, 'running')


def test_many_rejected_commands_warn():
    level, msg = plant_health(window(rejected=305), S)
    assert level == WARN and msg == '305 of 1000 commands rejected (too old or out of order)'


def test_a_late_loop_warns_then_errors():
    assert plant_health(window(delay_p50=0.004), S)[0] == WARN
    level, msg = plant_health(window(delay_p50=0.012), S)
    assert level == ERROR and '12.0 ms (median) > 10 control periods' in msg


def test_the_watchdog_message_counts_what_it_says():
    # seen: "(0 trips in the last report)" while watchdog_trips=1: engaged since an earlier one
    level, msg = plant_health(window(watchdog_engaged=True, trips_window=0, trips_total=1), S)
    assert level == WARN
    assert msg == ('watchdog engaged: safe voltage applied (0 trips since the last report, '
                   '1 in all)')
    assert 'tripped' in plant_health(window(trips_window=2, trips_total=3), S)[1]


def test_before_the_first_command_is_ok():
    assert plant_health(window(commanded=False, rejected=500), S) == (
        OK, 'waiting for the first command')
