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
The spindle-head node, optionally with the mock CNC command stream and a mock drive.

    ros2 launch prs3_ros spindle_head.launch.py                    # PM I, waits for joint_states
    ros2 launch prs3_ros spindle_head.launch.py mock:=true         # + mock drive + mock CNC
    ros2 launch prs3_ros spindle_head.launch.py config:=/path/pm2.yaml namespace:=head1 mock:=true
    ros2 launch prs3_ros spindle_head.launch.py managed:=true     # then: ros2 lifecycle set ...
    ros2 launch prs3_ros spindle_head.launch.py mock:=true rviz:=true

Arguments: config (parameter YAML, default the installed config/pm1.yaml; its '/**/prs3_kinematics'
key reaches the node in any namespace), namespace (default none), mock (true|false: start
prs3_mock_drive, which publishes joint_states as a drive would, and prs3_mock_cnc), mock_pattern
(step|circle|random), mock_rate_hz, mock_malformed_every (0 = never), managed (true: the lifecycle
node prs3_lifecycle_node, unconfigured until `ros2 lifecycle set /prs3_kinematics configure` and
`activate`), rviz (true: RViz with the package's rviz/prs3.rviz, the head's markers).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node


def generate_launch_description():
    """Return the launch description (see the module docstring for the arguments)."""
    share = get_package_share_directory('prs3_ros')
    default_config = os.path.join(share, 'config', 'pm1.yaml')
    config = LaunchConfiguration('config')
    namespace = LaunchConfiguration('namespace')
    mock = IfCondition(LaunchConfiguration('mock'))
    head = {
        'package': 'prs3_ros',
        'name': 'prs3_kinematics',
        'namespace': namespace,
        'parameters': [config],
        'output': 'screen',
        'emulate_tty': True,
    }
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                'config', default_value=default_config, description='parameter YAML'
            ),
            DeclareLaunchArgument(
                'namespace', default_value='', description='namespace of the head'
            ),
            DeclareLaunchArgument(
                'mock',
                default_value='false',
                description='start prs3_mock_drive and prs3_mock_cnc too',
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
            DeclareLaunchArgument(
                'managed',
                default_value='false',
                description='the lifecycle node (configure and activate it to command)',
            ),
            DeclareLaunchArgument(
                'rviz', default_value='false', description='RViz with the head markers'
            ),
            Node(
                executable='prs3_node',
                condition=UnlessCondition(LaunchConfiguration('managed')),
                **head,
            ),
            LifecycleNode(
                executable='prs3_lifecycle_node',
                condition=IfCondition(LaunchConfiguration('managed')),
                **head,
            ),
            Node(
                package='rviz2',
                executable='rviz2',
                name='rviz2',
                namespace=namespace,
                arguments=['-d', os.path.join(share, 'rviz', 'prs3.rviz')],
                remappings=[('/markers', 'markers')],  # the head's, in its namespace
                condition=IfCondition(LaunchConfiguration('rviz')),
                output='screen',
            ),
            Node(
                package='prs3_ros',
                executable='prs3_mock_drive',
                name='prs3_mock_drive',
                namespace=namespace,
                arguments=['--config', config],
                condition=mock,
                output='screen',
            ),
            Node(
                package='prs3_ros',
                executable='prs3_mock_cnc',
                name='prs3_mock_cnc',
                namespace=namespace,
                condition=mock,
                output='screen',
                arguments=[
                    '--config',
                    config,
                    '--pattern',
                    LaunchConfiguration('mock_pattern'),
                    '--rate-hz',
                    LaunchConfiguration('mock_rate_hz'),
                    '--malformed-every',
                    LaunchConfiguration('mock_malformed_every'),
                    '--wait-for-subscriber',
                ],
            ),
        ]
    )
