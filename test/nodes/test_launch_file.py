"""launch/pam_loop.launch.py without a launch install (no wheel of launch/launch_ros exists).

``launch`` and ``launch_ros`` are replaced by recording stand-ins, so what is checked is the
file's own logic: the arguments it declares (with descriptions and the scenario list), the
scenario check, the three nodes with their parameters, and one exit handler per node that
logs which node ended and emits Shutdown. How launch itself runs them is not checked here.
"""

import importlib.util
import sys
import types
from pathlib import Path

import pytest

from pam_control.core.config.scenario import scenario_names

FILE = Path(__file__).resolve().parents[2] / 'launch' / 'pam_loop.launch.py'


class Recorded:
    """Any launch object: remembers how it was made."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class Config:
    def __init__(self, name):
        self.name = name

    def perform(self, context):
        return context[self.name] if self.name != 'autostart' else context.get(self.name, 'true')


@pytest.fixture
def launch_file(monkeypatch, tmp_path):
    mods = {}
    for name in ('launch', 'launch.actions', 'launch.event_handlers', 'launch.events',
                 'launch.substitutions', 'launch_ros', 'launch_ros.actions',
                 'ament_index_python', 'ament_index_python.packages'):
        mods[name] = types.ModuleType(name)
        monkeypatch.setitem(sys.modules, name, mods[name])
    for cls in ('LaunchDescription',):
        setattr(mods['launch'], cls, type(cls, (Recorded,), {}))
    for cls in ('DeclareLaunchArgument', 'EmitEvent', 'LogInfo', 'OpaqueFunction',
                'RegisterEventHandler'):
        setattr(mods['launch.actions'], cls, type(cls, (Recorded,), {}))
    mods['launch.event_handlers'].OnProcessExit = type('OnProcessExit', (Recorded,), {})
    mods['launch.events'].Shutdown = type('Shutdown', (Recorded,), {})
    mods['launch.substitutions'].LaunchConfiguration = Config
    mods['launch_ros.actions'].Node = type('Node', (Recorded,), {})
    share = tmp_path / 'share'
    (share / 'config').mkdir(parents=True)
    (share / 'config' / 'case1_sin.yaml').write_text('{}')
    mods['ament_index_python.packages'].get_package_share_directory = lambda pkg: str(share)
    spec = importlib.util.spec_from_file_location('pam_loop_launch', FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module, share


def test_arguments_are_described(launch_file):
    module, _ = launch_file
    desc = module.generate_launch_description()
    args = {a.args[0]: a.kwargs for a in desc.args[0] if type(a).__name__ ==
            'DeclareLaunchArgument'}
    assert set(args) == {'scenario', 'mode', 'params_file', 'composed', 'autostart'}
    assert all(a.get('description') for a in args.values())
    assert all(name in args['scenario']['description'] for name in scenario_names())
    assert args['mode']['choices'] == ['', 'wall', 'lockstep']
    # left out, an argument does not override the params file
    assert args['scenario']['default_value'] == '' and args['mode']['default_value'] == ''


def test_nodes_and_exit_handlers(launch_file):
    module, share = launch_file
    actions = module._nodes({'scenario': 'case1_sin', 'mode': 'lockstep', 'params_file': '',
                             'composed': 'false'})
    nodes = [a for a in actions if type(a).__name__ == 'Node']
    handlers = [a for a in actions if type(a).__name__ == 'RegisterEventHandler']
    assert [n.kwargs['executable'] for n in nodes] == ['plant_sim', 'adaptive_controller',
                                                        'reference']
    for n in nodes:
        assert n.kwargs['parameters'][0] == str(share / 'config' / 'case1_sin.yaml')
    assert {'node.sync': 'lockstep', 'use_sim_time': True} in nodes[1].kwargs['parameters']
    assert [h.args[0].kwargs['target_action'] for h in handlers] == nodes
    # a node that exits: one line naming it and its code, then Shutdown
    event = types.SimpleNamespace(process_name='plant_sim-1', returncode=1)
    log, emit = handlers[0].args[0].kwargs['on_exit'](event, None)
    assert 'plant_sim-1 exited with code 1' in log.kwargs['msg']
    assert type(emit.kwargs['event']).__name__ == 'Shutdown'


def test_unknown_scenario_stops_the_launch(launch_file):
    module, _ = launch_file
    with pytest.raises(RuntimeError, match="scenario 'nope' is not one of case1_exp"):
        module._nodes({'scenario': 'nope', 'mode': 'wall', 'params_file': '', 'composed': 'false'})
    # a scenario without a shipped params file runs on its defaults
    actions = module._nodes({'scenario': 'physical_sin', 'mode': 'wall', 'params_file': '',
                             'composed': 'false'})
    assert actions[0].kwargs['parameters'][0] == {'scenario': 'physical_sin'}


def test_autostart_false_leaves_the_controller_to_be_armed_by_hand(launch_file):
    module, _ = launch_file
    ctx = {'scenario': 'case1_sin', 'mode': 'wall', 'params_file': '', 'composed': 'false',
           'autostart': 'false'}
    nodes = [a for a in module._nodes(ctx) if type(a).__name__ == 'Node']
    assert {'node.autostart': False} in nodes[1].kwargs['parameters']
    assert all({'node.autostart': False} not in n.kwargs['parameters'] for n in nodes[::2])
    with pytest.raises(RuntimeError, match='autostart:=false needs composed:=false'):
        module._nodes({**ctx, 'composed': 'true'})
    ctx['autostart'] = 'true'
    nodes = [a for a in module._nodes(ctx) if type(a).__name__ == 'Node']
    assert {'node.autostart': False} not in nodes[1].kwargs['parameters']


def test_composed_is_one_loop_process(launch_file):
    module, _ = launch_file
    actions = module._nodes({'scenario': 'case1_sin', 'mode': 'lockstep', 'params_file': '',
                             'composed': 'true'})
    (node,) = [a for a in actions if type(a).__name__ == 'Node']
    assert node.kwargs['executable'] == 'loop' and 'name' not in node.kwargs
    assert {'node.mode': 'lockstep'} in node.kwargs['parameters']
    assert len(actions) == 2


def test_an_argument_left_out_does_not_override_the_params_file(launch_file, tmp_path):
    # seen with ros2 launch: params_file:=config/physical_sin.yaml ran case1_sin, because the
    # launch file appended scenario:=<its default> after the file
    module, _ = launch_file
    f = tmp_path / 'physical_sin.yaml'
    f.write_text('/**:\n  ros__parameters:\n    scenario: physical_sin\n'
                 'plant_sim:\n  ros__parameters:\n    node.mode: lockstep\n')
    actions = module._nodes({'scenario': '', 'mode': '', 'params_file': str(f),
                             'composed': 'false'})
    plant, ctrl, ref = [a for a in actions if type(a).__name__ == 'Node']
    assert plant.kwargs['parameters'] == [str(f)]          # the file's scenario and mode
    # the mode rule follows the file's node.mode
    assert ctrl.kwargs['parameters'] == [str(f), {'node.sync': 'lockstep', 'use_sim_time': True}]
    assert ref.kwargs['parameters'] == [str(f), {'use_sim_time': True}]
    # typed by the user, they win over the file
    actions = module._nodes({'scenario': 'case2_sin', 'mode': 'wall', 'params_file': str(f),
                             'composed': 'true'})
    assert actions[0].kwargs['parameters'] == [str(f), {'scenario': 'case2_sin'},
                                               {'node.mode': 'wall'}]
    # neither the file nor the user: the default scenario, wall mode
    actions = module._nodes({'scenario': '', 'mode': '', 'params_file': '', 'composed': 'false'})
    plant, ctrl, _ = [a for a in actions if type(a).__name__ == 'Node']
    assert plant.kwargs['parameters'][1:] == [{'scenario': 'case1_sin'}]
    assert {'node.sync': 'latest', 'use_sim_time': False} in ctrl.kwargs['parameters']


def test_a_launch_that_is_shutting_down_logs_no_exit(launch_file):
    # every clean Ctrl-C logged "exited with code 0; shutting the loop down" once per node
    module, _ = launch_file
    (_, handler, *_) = [a for a in module._nodes({'scenario': 'case1_sin', 'mode': 'wall',
                                                  'params_file': '', 'composed': 'false'})
                        if type(a).__name__ == 'RegisterEventHandler']
    event = types.SimpleNamespace(process_name='reference-3', returncode=0)
    on_exit = handler.args[0].kwargs['on_exit']
    assert on_exit(event, types.SimpleNamespace(is_shutdown=True)) is None
    assert len(on_exit(event, types.SimpleNamespace(is_shutdown=False))) == 2
