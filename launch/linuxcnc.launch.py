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

r"""
The whole LinuxCNC chain, ending with the program: LinuxCNC, the bridge, the node, a mock drive.

    ros2 launch prs3_ros linuxcnc.launch.py program:=linuxcnc/programs/cone.ngc
    ros2 launch prs3_ros linuxcnc.launch.py program:=linuxcnc/programs/rtcp.ngc \\
        config:=config/pm1_xy.yaml
    ros2 launch prs3_ros linuxcnc.launch.py program:=lines.ngc compensate:=true

Starts ``prs3_node`` (``start_from: joint_states``), ``prs3_mock_drive`` (joint_states as a
drive following the commands) and ``prs3_linuxcnc --program PROGRAM`` (it waits for the node,
runs LinuxCNC's sim machine with the program, as an unprivileged user when root, and publishes
every servo sample as a stamped goal). The launch ends with the program: exit code 0 when the
bridge exits 0 (the program ran; its summary line is printed), 1 when any process fails or
the node refused goals of the program (the bridge's code 3: the head did not follow it).

Arguments: program (required; any readable path, relative to the current directory), config
(the node's parameter YAML, default the installed config/pm1.yaml: ``axes: head``, the programs
cone.ngc and lines.ngc; the five-axis programs rtcp.ngc and chamfer.ngc are written in tool-tip
coordinates and need ``config:=.../pm1_xy.yaml``: the mode is the config's, never guessed from the
program), namespace (default none: the topics are /pose_goal, /platform_pose, ...), tracking
(stream | point, default the config's), control_rate_hz (default the config's), stream_delay_s
(the node's stream.delay_s, default the config's; the summary then judges each pose against the
setpoint that much earlier: in head_xy, where the node drives every joint, 0.02 lets the head
see each acceleration step coming), compensate
(true: X/Y external offsets from parasitic_offset, head mode), record (a .npz the bridge writes
the samples, poses and summary to).

A config that is missing or unusable and a program that is not a readable file are refused
before anything starts.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    LogInfo,
    OpaqueFunction,
    RegisterEventHandler,
)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch_ros.actions import Node


class LaunchRefused(RuntimeError):
    """A launch that must not go on (ros2 launch prints it and exits 1)."""


def _failed(event, context) -> None:
    """End the launch with an error when the node or the drive exits with one."""
    code = event.returncode
    if code != 0:
        why = ' (a configuration it refuses: see its error above)' if code == 2 else ''
        raise LaunchRefused(f'{event.action.name} exited with code {code}{why}')


def _bridge_ended(event, context):
    """End the launch with the bridge: exit 0 when it ran the program, else an error."""
    code = event.returncode
    if code != 0:
        why = {
            1: 'LinuxCNC or the chain failed: see its error above',
            2: 'a configuration or argument it refuses: see its error above',
            3: 'the program ran, but the node refused some of its goals: see its error above',
        }.get(code, 'killed or crashed')
        raise LaunchRefused(f'{event.action.name} exited with code {code} ({why})')
    return [
        LogInfo(msg='prs3_linuxcnc: the program has run; shutting the chain down'),
        EmitEvent(event=Shutdown(reason='the LinuxCNC program has run')),
    ]


def _setup(context):
    from prs3_ros.parameters import ConfigError, load_parameters

    def arg(name: str) -> str:
        return context.launch_configurations[name].strip()

    namespace = arg('namespace')
    config = os.path.abspath(os.path.expanduser(arg('config')))
    try:
        params = load_parameters(
            config, namespace=f'/{namespace.strip("/")}' if namespace.strip('/') else ''
        )
    except ConfigError as exc:
        raise LaunchRefused(f'config:={config} refused, nothing started: {exc}') from None
    if not arg('program'):
        raise LaunchRefused('program:=PATH.ngc is required (e.g. linuxcnc/programs/cone.ngc)')
    program = os.path.abspath(os.path.expanduser(arg('program')))
    if not (os.path.isfile(program) and os.access(program, os.R_OK)):
        raise LaunchRefused(f'program:={arg("program")}: not a readable file, nothing started')
    compensate = arg('compensate').lower()
    if compensate not in ('true', 'false', '1', '0'):
        raise LaunchRefused(f'compensate:={arg("compensate")}: expected true or false')
    compensate = compensate in ('true', '1')
    if compensate and params.get('axes', 'head') != 'head':
        raise LaunchRefused('compensate:=true is for axes: head (head_xy drives X/Y itself)')
    overrides = {'start_from': 'joint_states'}
    if arg('tracking'):
        if arg('tracking') not in ('stream', 'point'):
            raise LaunchRefused(f'tracking:={arg("tracking")}: expected stream or point')
        overrides['tracking'] = arg('tracking')
    delay = None
    if arg('stream_delay_s'):
        try:
            delay = float(arg('stream_delay_s'))
        except ValueError:
            raise LaunchRefused(f'stream_delay_s:={arg("stream_delay_s")}: not a number') from None
        if not 0.0 <= delay <= 0.5:  # the parameter's range (nan too)
            raise LaunchRefused(f'stream_delay_s:={arg("stream_delay_s")}: expected 0 to 0.5 s')
        overrides['stream.delay_s'] = delay
    if arg('control_rate_hz'):
        try:
            overrides['control_rate_hz'] = float(arg('control_rate_hz'))
        except ValueError:
            raise LaunchRefused(
                f'control_rate_hz:={arg("control_rate_hz")}: not a number'
            ) from None
    head = Node(
        package='prs3_ros',
        executable='prs3_node',
        name='prs3_kinematics',
        namespace=namespace,
        parameters=[config, overrides],
        output='screen',
        emulate_tty=True,
    )
    drive = Node(
        package='prs3_ros',
        executable='prs3_mock_drive',
        name='prs3_mock_drive',
        namespace=namespace,
        arguments=['--config', config],
        output='screen',
    )
    bridge_args = ['--config', config, '--program', program]
    if compensate:
        bridge_args.append('--compensate')
    tracking = overrides.get('tracking', params.get('tracking', 'stream'))
    if delay is None:
        delay = float(params.get('stream.delay_s', 0.0))
    # the summary judges each pose against the setpoint that much earlier; only the stream
    # tracker follows late
    bridge_args += ['--delay-s', str(delay if tracking == 'stream' else 0.0)]
    if arg('record'):
        bridge_args += ['--record', os.path.abspath(os.path.expanduser(arg('record')))]
    bridge = Node(
        package='prs3_ros',
        executable='prs3_linuxcnc',
        name='prs3_linuxcnc',
        namespace=namespace,
        arguments=bridge_args,
        output='screen',
        emulate_tty=True,
    )
    return [
        head,
        drive,
        bridge,
        RegisterEventHandler(OnProcessExit(target_action=head, on_exit=_failed)),
        RegisterEventHandler(OnProcessExit(target_action=drive, on_exit=_failed)),
        RegisterEventHandler(OnProcessExit(target_action=bridge, on_exit=_bridge_ended)),
    ]


def generate_launch_description():
    """Return the launch description (see the module docstring for the arguments)."""
    share = get_package_share_directory('prs3_ros')
    arguments = (
        ('program', '', 'the G-code program LinuxCNC runs (any readable path)'),
        ('config', os.path.join(share, 'config', 'pm1.yaml'), "the node's parameter YAML"),
        ('namespace', '', 'namespace of the head and the bridge'),
        ('tracking', '', "stream | point (default: the config's)"),
        ('control_rate_hz', '', "the node's control rate (default: the config's)"),
        (
            'stream_delay_s',
            '',
            "the node's stream.delay_s (default: the config's): 0.02 holds an RTCP tip to a few "
            'um in head_xy',
        ),
        ('compensate', 'false', 'head mode: X/Y external offsets from parasitic_offset'),
        ('record', '', 'the bridge writes its samples, poses and summary to this .npz'),
    )
    return LaunchDescription(
        [
            DeclareLaunchArgument(name, default_value=default, description=text)
            for name, default, text in arguments
        ]
        + [OpaqueFunction(function=_setup)]
    )
