"""Launch plant_sim, adaptive_controller and reference (ROS 2 installs with launch_ros).

    ros2 launch pam_control pam_loop.launch.py scenario:=case1_sin mode:=lockstep

``params_file`` defaults to config/<scenario>.yaml; in lockstep mode the controller and the
reference run on /clock (use_sim_time) and the controller synchronises per step.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _nodes(context):
    scenario = LaunchConfiguration('scenario').perform(context)
    mode = LaunchConfiguration('mode').perform(context)
    params_file = LaunchConfiguration('params_file').perform(context) or os.path.join(
        get_package_share_directory('pam_control'), 'config', f'{scenario}.yaml')
    lock = mode == 'lockstep'
    common = [params_file, {'scenario': scenario}]
    return [
        Node(package='pam_control', executable='plant_sim', name='plant_sim', output='screen',
             parameters=common + [{'node.mode': mode}]),
        Node(package='pam_control', executable='adaptive_controller',
             name='adaptive_controller', output='screen',
             parameters=common + [{'node.sync': 'lockstep' if lock else 'latest',
                                   'use_sim_time': lock}]),
        Node(package='pam_control', executable='reference', name='reference', output='screen',
             parameters=common + [{'use_sim_time': lock}]),
    ]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('scenario', default_value='case1_sin'),
        DeclareLaunchArgument('mode', default_value='wall', choices=['wall', 'lockstep']),
        DeclareLaunchArgument('params_file', default_value=''),
        OpaqueFunction(function=_nodes),
    ])
