"""The nodes' health rules as pure functions: diagnostic level and message from plain numbers."""

import pytest

from pam_control.core.errors import ConfigError
from pam_control.core.config.settings import (ERROR, OK, WARN, PlantSimSettings, PlantWindow,
                                              plant_health)

S = PlantSimSettings()
P = 0.001        # 1 kHz


def window(**kw):
    base = dict(commanded=True, watchdog_engaged=False, trips_window=0, trips_total=0,
                received=1000, rejected=0, delay_p50=0.0012, ignored_total=0)
    base.update(kw)
    return PlantWindow(**base)


def test_a_healthy_loaded_loop_is_ok():
    # what a quiet 1 kHz loop on this 2-core machine shows in a second: a median delay of a
    # period or two, single commands near max_command_age, a few percent rejected. It was WARN
    # in 24 of 28 reports when the worst sample and any rejection were judged
    assert plant_health(window(delay_p50=0.0019, rejected=46), S, P) == (OK, 'running')


def test_many_rejected_commands_warn():
    level, msg = plant_health(window(rejected=305), S, P)
    assert level == WARN and msg == '305 of 1000 commands rejected (too old or out of order)'


def test_a_late_loop_warns_then_errors():
    assert plant_health(window(delay_p50=0.004), S, P)[0] == WARN
    level, msg = plant_health(window(delay_p50=0.012), S, P)
    assert level == ERROR and '12.0 ms (median) > 10 control periods' in msg


def test_the_watchdog_message_counts_what_it_says():
    # seen: "(0 trips in the last report)" while watchdog_trips=1: engaged since an earlier one
    level, msg = plant_health(window(watchdog_engaged=True, trips_window=0, trips_total=1), S, P)
    assert level == WARN
    assert msg == ('watchdog engaged: safe voltage applied (0 trips since the last report, '
                   '1 in all)')
    assert 'tripped' in plant_health(window(trips_window=2, trips_total=3), S, P)[1]


def test_before_the_first_command_is_ok():
    assert plant_health(window(commanded=False, rejected=500), S, P) == (
        OK, 'waiting for the first command')


def test_a_command_to_ros2_control_must_be_bounded():
    import math

    import pytest

    from pam_control.core.errors import ConfigError
    from pam_control.core.config.settings import ControllerNodeSettings
    for out in ('forward_command_controller', 'both'):
        with pytest.raises(ConfigError, match=r'v_limit.*u_M.*is 0\.75 V.*unbounded_command'):
            ControllerNodeSettings(command_output=out).check_command_bound(math.inf, 0.75)
        with pytest.raises(ConfigError, match=r'range in V, or node\.unbounded'):  # u_M unknown
            ControllerNodeSettings(command_output=out).check_command_bound(math.inf, math.inf)
        ControllerNodeSettings(command_output=out).check_command_bound(10.0, 0.75)
        ControllerNodeSettings(command_output=out,
                               unbounded_command=True).check_command_bound(math.inf, 0.75)
    # valve_driver and plant_sim bound their own input
    ControllerNodeSettings().check_command_bound(math.inf, math.inf)


def test_the_recorders_settings_are_a_core_record_with_its_checks():
    from pam_control.core.config.registry import node_records, parameter_names
    from pam_control.core.config.settings import LOOP_TOPICS, RecorderSettings
    from pam_control.core.params import build
    s = build(RecorderSettings, {'output': 'bag', 'hold': 'joint_states',
                                 'hold_until': ['reference'], 'custom_data': '{"a": 1}'})
    assert s.topics == tuple(LOOP_TOPICS) and s.hold_until == ('reference',)
    assert s.custom() == {'a': '1'}                     # metadata.yaml stores strings
    for data, why in [({}, 'output: the bag directory is required'),
                      ({'output': 'b', 'custom_data': '[1]'}, 'custom_data: must be a JSON'),
                      ({'output': 'b', 'custom_data': '{'}, 'custom_data: must be a JSON object'),
                      ({'output': 'b', 'hold_until': ['x']}, 'hold_until: given without hold'),
                      ({'output': 'b', 'hold_timeout': 0.0}, 'hold_timeout: must be > 0 s'),
                      ({'output': 'b', 'flush_period': 0.0}, 'flush_period'),
                      ({'output': 'b', 'storage': 'zip'}, 'storage')]:
        with pytest.raises(ConfigError, match=why):
            build(RecorderSettings, data)
    # declared from the registry's table like every node's, and known to the unknown-name check
    from pam_control.core.config.scenario import load_scenario
    sc = load_scenario('case1_sin')
    assert [r.cls for r in node_records(sc)['recorder']] == [RecorderSettings]
    assert {'output', 'topics', 'hold', 'hold_until', 'hold_timeout'} <= parameter_names(sc)
