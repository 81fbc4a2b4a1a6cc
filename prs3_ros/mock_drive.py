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
``prs3_mock_drive``: what the head's position-controlled drives publish, for demos and tests.

It publishes ``joint_states`` (sensor_msgs/JointState) every ``1 / --rate-hz``: the joints'
measured positions and velocities, in the order and with the names of the config's
``joint_names``. Before any command it reports its start position (``--start``, default the
configured head's home, with X = Y = 0 in ``axes: head_xy``), which is where a node with
``start_from: joint_states`` begins; afterwards each ``joint_commands`` message becomes the
measured state, as an ideal drive that follows its commands would report it.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from .config import machine_from_params, mechanism_from_params
from .parameters import ConfigError, DEFAULTS, load_parameters
from .runtime import EXIT_CONFIG, run, split_ros_args


class MockDrive(Node):
    """Echoes the latest joint command as the measured joint state, at a fixed rate."""

    def __init__(self, names: Sequence[str], start: Sequence[float], rate_hz: float) -> None:
        super().__init__('prs3_mock_drive')
        self.names = list(names)
        self.position = [float(v) for v in start]
        self.velocity = [0.0] * len(self.names)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.pub = self.create_publisher(JointState, 'joint_states', qos)
        self.create_subscription(JointState, 'joint_commands', self.on_command, qos)
        self.msg = JointState(name=self.names)
        self.create_timer(1.0 / rate_hz, self.publish)

    def on_command(self, msg: JointState) -> None:
        """Take a command's positions (and velocities) for the joints it names."""
        index = {name: i for i, name in enumerate(msg.name)}
        for k, name in enumerate(self.names):
            i = index.get(name)
            if i is not None and i < len(msg.position):
                self.position[k] = float(msg.position[i])
                self.velocity[k] = float(msg.velocity[i]) if i < len(msg.velocity) else 0.0

    def publish(self) -> None:
        """Publish the measured state, stamped now."""
        self.msg.header.stamp = self.get_clock().now().to_msg()
        self.msg.position = self.position
        self.msg.velocity = self.velocity
        self.pub.publish(self.msg)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``prs3_mock_drive``; exit code 0 on SIGINT/SIGTERM, 2 for a bad config."""
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog='prs3_mock_drive',
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument('--config', default=None, help='parameter YAML of the head')
    parser.add_argument('--rate-hz', type=float, default=250.0, help='joint_states per second')
    parser.add_argument(
        '--start',
        type=float,
        nargs='+',
        default=None,
        metavar='Q',
        help='start joint positions [m] (default: the home pose)',
    )
    args = parser.parse_args(own)
    if not args.rate_hz > 0.0:
        parser.error('--rate-hz must be positive')
    try:
        params = load_parameters(args.config) if args.config else {}
        mech = mechanism_from_params(params)
        names = list(params.get('joint_names', DEFAULTS['joint_names']))
        if params.get('axes') == 'head_xy':
            machine = machine_from_params(params, mech)
            xy = [
                0.0 if lo <= 0.0 <= hi else 0.5 * (lo + hi)
                for lo, hi in (machine.x_travel, machine.y_travel)
            ]
            home = xy + list(mech.inverse_tuple(*mech.home))
        else:
            home = list(mech.inverse_tuple(*mech.home))
    except ConfigError as exc:
        print(f'prs3_mock_drive: error: {exc}', file=sys.stderr)
        return EXIT_CONFIG
    start = home if args.start is None else args.start
    if len(start) != len(names):
        parser.error(f'--start needs {len(names)} values ({", ".join(names)})')
    return run('prs3_mock_drive', ros_args, lambda: MockDrive(names, start, args.rate_hz))


if __name__ == '__main__':
    sys.exit(main())
