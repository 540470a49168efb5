"""Launch plant_sim, adaptive_controller and reference (ROS 2 installs with launch_ros).

    ros2 launch pam_control pam_loop.launch.py scenario:=case1_sin mode:=lockstep
    ros2 launch pam_control pam_loop.launch.py mode:=lockstep composed:=true
    ros2 launch pam_control pam_loop.launch.py autostart:=false    # a rig armed by hand
    ros2 launch pam_control pam_loop.launch.py --show-args

``params_file`` defaults to config/<scenario>.yaml. An argument left out never overrides the
params file: without ``scenario:=`` the file's ``scenario`` applies, without ``mode:=`` the
file's ``node.mode`` of plant_sim (``case1_sin`` and ``wall`` when neither says). In lockstep
mode the controller and the reference run on /clock (use_sim_time) and the controller
synchronises per step. ``autostart:=false`` leaves the (managed) controller unconfigured until
``ros2 lifecycle set /adaptive_controller configure`` and ``activate`` (wall mode; not with
``composed:=true``, whose nodes are wired together at start). An unknown scenario fails the
launch at once with one line. When any node of the loop exits, the launch logs which one (and
its exit code) and shuts the others down: a loop with a node missing is not a loop.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, EmitEvent, LogInfo, OpaqueFunction,
                            RegisterEventHandler)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from pam_control.core.config.registry import mode_parameters
from pam_control.core.config.scenario import DEFAULT_SCENARIO, scenario_names


def _check_scenario(scenario):
    """A scenario name, or a path to a scenario YAML file; anything else stops the launch."""
    if scenario in scenario_names() or (scenario.endswith(('.yaml', '.yml'))
                                        and os.path.isfile(scenario)):
        return
    raise RuntimeError(f'scenario {scenario!r} is not one of {", ".join(scenario_names())} '
                       'nor a scenario YAML file')


def _on_exit(event, context):
    """A node of the loop ended: say which (its process name, e.g. plant_sim-1), and end the
    launch; nothing when the launch is already shutting down (Ctrl-C: every node exits)."""
    if getattr(context, 'is_shutdown', False):
        return None
    why = f'{event.process_name} exited with code {event.returncode}'
    return [LogInfo(msg=f'pam_loop: {why}; shutting the loop down'),
            EmitEvent(event=Shutdown(reason=why))]


def _file_value(params_file, node, key):
    """``key`` of ``node`` (or of the wildcard ``/**``) in a ROS 2 params file, else None."""
    import yaml
    with open(params_file) as fh:
        data = yaml.safe_load(fh) or {}
    value = None
    for name in ('/**', node, '/' + node):      # the node's own entry wins over the wildcard
        section = data.get(name)
        if isinstance(section, dict) and key in (section.get('ros__parameters') or {}):
            value = section['ros__parameters'][key]
    return value


def _nodes(context):
    scenario = LaunchConfiguration('scenario').perform(context)
    mode = LaunchConfiguration('mode').perform(context)
    params_file = LaunchConfiguration('params_file').perform(context)
    if scenario or not params_file:
        scenario = scenario or DEFAULT_SCENARIO
        _check_scenario(scenario)
    if not params_file:
        shipped = os.path.join(get_package_share_directory('pam_control'), 'config',
                               f'{scenario}.yaml')
        params_file = shipped if os.path.isfile(shipped) else None
    # what the user typed goes after the params file; what they left out is the file's
    common = ([params_file] if params_file else []) + ([{'scenario': scenario}] if scenario
                                                        else [])
    plant = [{'node.mode': mode}] if mode else []
    if not mode:
        mode = (params_file and _file_value(params_file, 'plant_sim', 'node.mode')) or 'wall'
    follow = mode_parameters(mode)     # what the plant's mode implies for the other nodes
    armed = LaunchConfiguration('autostart').perform(context) != 'false'
    if not armed and LaunchConfiguration('composed').perform(context) == 'true':
        raise RuntimeError('autostart:=false needs composed:=false: the composed loop wires its '
                           'nodes together when they start')
    if LaunchConfiguration('composed').perform(context) == 'true':
        # one process, one executor: the loop executable sets the controller's sync and every
        # node's use_sim_time from the plant's node.mode
        nodes = [Node(package='pam_control', executable='loop', output='screen',
                      parameters=common + plant)]
        return nodes + [RegisterEventHandler(OnProcessExit(target_action=nodes[0],
                                                           on_exit=_on_exit))]
    nodes = [
        Node(package='pam_control', executable='plant_sim', name='plant_sim', output='screen',
             parameters=common + plant),
        Node(package='pam_control', executable='adaptive_controller',
             name='adaptive_controller', output='screen',
             parameters=common + [follow['adaptive_controller']]
             + ([] if armed else [{'node.autostart': False}])),
        Node(package='pam_control', executable='reference', name='reference', output='screen',
             parameters=common + [follow['reference']]),
    ]
    return nodes + [RegisterEventHandler(OnProcessExit(target_action=n, on_exit=_on_exit))
                    for n in nodes]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument(
            'scenario', default_value='',
            description='scenario whose values are the defaults of every parameter: one of '
                        f'{", ".join(scenario_names())}, or a path to a scenario YAML file; '
                        f"empty: the params file's, else {DEFAULT_SCENARIO}"),
        DeclareLaunchArgument(
            'mode', default_value='', choices=['', 'wall', 'lockstep'],
            description='wall: the plant runs against the wall clock at node.publish_rate; '
                        'lockstep: the plant publishes /clock and advances one control period '
                        'per command (deterministic, equals pam-sim); empty: the params '
                        "file's node.mode of plant_sim, else wall"),
        DeclareLaunchArgument(
            'composed', default_value='false', choices=['true', 'false'],
            description='true: the three nodes in one process on one executor (the loop '
                        'executable; same nodes, topics and parameters, faster lockstep); '
                        'false: one process per node'),
        DeclareLaunchArgument(
            'autostart', default_value='true', choices=['true', 'false'],
            description='true: the managed controller configures and activates at start '
                        '(commands at once); false: it waits unconfigured for ros2 lifecycle '
                        'set /adaptive_controller configure, then activate (a rig armed by '
                        'hand; wall mode)'),
        DeclareLaunchArgument(
            'params_file', default_value='',
            description='ROS 2 params file for the three nodes; empty: the shipped '
                        'config/<scenario>.yaml when there is one'),
        OpaqueFunction(function=_nodes),
    ])
