"""Configuration: scenario files, the registry of every node's parameters and modes, and
the nodes' settings.

What other code imports from its modules, from the package too (core.base.lazy_exports).
"""

from pam_control.core.base import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    'registry': (
        'float_parameter_names', 'FOLLOWERS', 'follows_lockstep', 'mode_parameters',
        'node_records', 'parameter_names', 'SCENARIO_FREE',
    ),
    'scenario': (
        'changed_plant', 'DEFAULT_SCENARIO', 'limit_warning', 'load_dict', 'load_scenario',
        'params_file_overrides', 'parse_override', 'resolve_b0', 'Scenario', 'scenario_names',
        'variant_overrides', 'VARIANTS', 'yaml_load',
    ),
    'settings': (
        'ControllerNodeSettings', 'DriverSettings', 'ERROR', 'ExcitationNodeSettings',
        'LOOP_TOPICS', 'OK', 'PlantSimSettings', 'RecorderSettings', 'ReferenceNodeSettings',
        'WARN',
    ),
})
