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
    ros2 launch prs3_ros spindle_head.launch.py mock_drive:=true   # + mock drive: goals by hand
    ros2 launch prs3_ros spindle_head.launch.py config:=/path/pm2.yaml namespace:=head1 mock:=true
    ros2 launch prs3_ros spindle_head.launch.py managed:=true     # then: ros2 lifecycle set ...
    ros2 launch prs3_ros spindle_head.launch.py mock:=true rviz:=true

Arguments: config (parameter YAML, default the installed config/pm1.yaml; its '/**/prs3_kinematics'
key reaches the node in any namespace), namespace (default none), mock (true|false: start
prs3_mock_drive, which publishes joint_states as a drive would, and prs3_mock_cnc), mock_drive
(true: the mock drive alone, for goals sent by hand), frame_prefix (prepended to the config's
base_frame and machine_frame, e.g. head1/, so two heads' poses and markers stay apart in RViz
and TF), mock_pattern (step|circle|random),
mock_rate_hz, mock_malformed_every (0 = never), managed (true: the lifecycle node
prs3_lifecycle_node, unconfigured until `ros2 lifecycle set /prs3_kinematics configure` and
`activate`), rviz (true: RViz with the package's rviz/prs3.rviz, the head's markers).

A config that is missing, unreadable, not YAML or without a section for the node is refused
before anything starts (launch_ros would only warn and the node would run on built-in defaults:
another head's geometry). A process of ours that exits with an error (a configuration the node
refuses: exit code 2) ends the launch, with exit code 1.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch_ros.actions import LifecycleNode, Node


class LaunchRefused(RuntimeError):
    """A launch that must not go on (ros2 launch prints it and exits 1)."""


def checked_config(path: str, namespace: str) -> dict:
    """Return the node's parameters in ``path`` if it is a usable parameter file; else refuse."""
    from prs3_ros.parameters import ConfigError, load_parameters

    namespace = namespace.strip('/')
    try:
        return load_parameters(path, namespace=f'/{namespace}' if namespace else '')
    except ConfigError as exc:
        raise LaunchRefused(f'config:={path} refused, nothing started: {exc}') from None


def _failed(event, context) -> None:
    """End the launch with an error when one of our processes exits with one."""
    code = event.returncode
    if code != 0:
        why = ' (a configuration it refuses: see its error above)' if code == 2 else ''
        raise LaunchRefused(f'{event.action.name} exited with code {code}{why}')


def _setup(context):
    share = get_package_share_directory('prs3_ros')

    def arg(name: str) -> str:
        return context.launch_configurations[name]

    def yes(name: str) -> bool:
        value = arg(name).strip().lower()
        if value not in ('true', 'false', '1', '0'):
            raise LaunchRefused(f'{name}:={arg(name)}: expected true or false')
        return value in ('true', '1')

    from prs3_ros.parameters import DEFAULTS

    namespace = arg('namespace')
    config = os.path.abspath(os.path.expanduser(arg('config')))
    params = checked_config(config, namespace)
    prefix = arg('frame_prefix')
    frames = {
        name: prefix + str(params.get(name, DEFAULTS[name]))
        for name in ('base_frame', 'machine_frame')
    }
    managed = yes('managed')
    ours = []
    head = (LifecycleNode if managed else Node)(
        package='prs3_ros',
        executable='prs3_lifecycle_node' if managed else 'prs3_node',
        name='prs3_kinematics',
        namespace=namespace,
        parameters=[config, frames] if prefix else [config],
        output='screen',
        emulate_tty=True,
    )
    ours.append(head)
    if yes('mock') or yes('mock_drive'):
        ours.append(
            Node(
                package='prs3_ros',
                executable='prs3_mock_drive',
                name='prs3_mock_drive',
                namespace=namespace,
                arguments=['--config', config],
                output='screen',
            )
        )
    if yes('mock'):
        ours.append(
            Node(
                package='prs3_ros',
                executable='prs3_mock_cnc',
                name='prs3_mock_cnc',
                namespace=namespace,
                output='screen',
                arguments=[
                    '--config',
                    config,
                    '--pattern',
                    arg('mock_pattern'),
                    '--rate-hz',
                    arg('mock_rate_hz'),
                    '--malformed-every',
                    arg('mock_malformed_every'),
                    '--frame',
                    frames['base_frame'],
                    '--machine-frame',
                    frames['machine_frame'],
                    '--wait-for-subscriber',
                ],
            )
        )
    actions = list(ours)
    if yes('rviz'):
        actions.append(
            Node(
                package='rviz2',
                executable='rviz2',
                name='rviz2',
                namespace=namespace,
                arguments=['-d', os.path.join(share, 'rviz', 'prs3.rviz')],
                remappings=[('/markers', 'markers')],  # the head's, in its namespace
                output='screen',
            )
        )
    for action in ours:
        actions.append(
            RegisterEventHandler(OnProcessExit(target_action=action, on_exit=_failed))
        )
    return actions


def generate_launch_description():
    """Return the launch description (see the module docstring for the arguments)."""
    share = get_package_share_directory('prs3_ros')
    arguments = (
        ('config', os.path.join(share, 'config', 'pm1.yaml'), 'parameter YAML'),
        ('namespace', '', 'namespace of the head'),
        ('frame_prefix', '', "prepended to the config's frames (e.g. head1/)"),
        ('mock', 'false', 'start prs3_mock_drive and prs3_mock_cnc too'),
        ('mock_drive', 'false', 'start prs3_mock_drive alone (goals by hand)'),
        ('mock_pattern', 'circle', 'step | circle | random'),
        ('mock_rate_hz', '200.0', 'mock goals per second'),
        ('mock_malformed_every', '0', 'break every N-th mock message (0 = never)'),
        ('managed', 'false', 'the lifecycle node (configure and activate it to command)'),
        ('rviz', 'false', 'RViz with the head markers'),
    )
    return LaunchDescription(
        [
            DeclareLaunchArgument(name, default_value=default, description=text)
            for name, default, text in arguments
        ]
        + [OpaqueFunction(function=_setup)]
    )
