"""The nodes' settings records (core.config.settings) and their checks."""

import math

import pytest

from pam_control.core.config.settings import ControllerNodeSettings
from pam_control.core.errors import ConfigError


def test_a_command_to_ros2_control_must_be_bounded():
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
