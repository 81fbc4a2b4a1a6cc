# Copyright 2026 prs3_ros developers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
The spindle-head node, optionally with the mock CNC command stream, optionally in a namespace.

    ros2 launch prs3_ros spindle_head.launch.py                       # PM I, no command stream
    ros2 launch prs3_ros spindle_head.launch.py config:=/path/pm2.yaml mock:=true
    mock_pattern:=circle ros2 launch prs3_ros spindle_head.launch.py namespace:=head1 mock:=true

Arguments: config (parameter YAML, default the installed config/pm1.yaml), namespace (default
none), mock (true|false), mock_pattern (step|circle|random), mock_rate_hz, mock_malformed_every (0
= never).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _nodes(context):
    from prs3_ros.config import load_parameters

    config = LaunchConfiguration('config').perform(context)
    namespace = LaunchConfiguration('namespace').perform(context)
    # The YAML's 'prs3_kinematics:' key would not match a namespaced node: pass the values instead.
    params = load_parameters(config)
    return [
        Node(
            package='prs3_ros',
            executable='prs3_node',
            name='prs3_kinematics',
            namespace=namespace,
            parameters=[params],
            output='screen',
            emulate_tty=True,
        ),
        Node(
            package='prs3_ros',
            executable='prs3_mock_cnc',
            name='prs3_mock_cnc',
            namespace=namespace,
            arguments=[
                '--config',
                config,
                '--pattern',
                LaunchConfiguration('mock_pattern').perform(context),
                '--rate-hz',
                LaunchConfiguration('mock_rate_hz').perform(context),
                '--malformed-every',
                LaunchConfiguration('mock_malformed_every').perform(context),
            ],
            condition=IfCondition(LaunchConfiguration('mock')),
            output='screen',
        ),
    ]


def generate_launch_description():
    default_config = os.path.join(get_package_share_directory('prs3_ros'), 'config', 'pm1.yaml')
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                'config', default_value=default_config, description='parameter YAML'
            ),
            DeclareLaunchArgument(
                'namespace', default_value='', description='namespace of the head'
            ),
            DeclareLaunchArgument(
                'mock', default_value='false', description='start prs3_mock_cnc too'
            ),
            DeclareLaunchArgument(
                'mock_pattern', default_value='circle', description='step | circle | random'
            ),
            DeclareLaunchArgument(
                'mock_rate_hz', default_value='200.0', description='mock goals per second'
            ),
            DeclareLaunchArgument(
                'mock_malformed_every',
                default_value='0',
                description='break every N-th mock message (0 = never)',
            ),
            OpaqueFunction(function=_nodes),
        ]
    )
