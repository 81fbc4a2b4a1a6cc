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
``prs3_echo``: a compact live view of the head's compensated joint commands and parasitic offsets.

One line every ``--every`` control cycles: the commanded sliders (mm), their velocities (mm/s), the
predicted parasitic x, y (um) and phi (mrad), the goals refused so far, and the head's
/diagnostics level with its whole message (and the control loop's, when it warns). A stand-in for
``ros2 topic echo`` on machines without ros2cli.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Sequence

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState

from .runtime import run, split_ros_args

LEVELS = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}


class Monitor(Node):
    """Subscribes the head's outputs and prints one line every ``every`` joint commands."""

    def __init__(self, every: int, **node_options) -> None:
        super().__init__('prs3_echo', **node_options)
        self.every = every
        self.count = 0
        self.offset = None
        self.level = '-'
        self.reason = ''
        self.refused = None  # goals the head refused so far (its /diagnostics)
        self.loop = ''  # the control loop's warning, if any
        self.first: float | None = None  # when the first joint command came (monotonic s)
        qos = QoSProfile(depth=10)
        self.create_subscription(JointState, 'joint_commands', self.on_joints, qos)
        self.create_subscription(PoseStamped, 'parasitic_offset', self.on_offset, qos)
        self.create_subscription(DiagnosticArray, '/diagnostics', self.on_diag, qos)

    def on_offset(self, msg: PoseStamped) -> None:
        self.offset = msg

    def on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            level = (
                status.level
                if isinstance(status.level, int)
                else int.from_bytes(status.level, 'little')
            )
            text = f'{LEVELS.get(level, str(level))}: {status.message}' if level else 'OK'
            if status.name.endswith(': control loop'):
                self.loop = '' if not level else f'loop {text}'
            elif status.name.endswith(': spindle head'):
                self.level = LEVELS.get(level, str(level))
                self.reason = status.message if level else ''
                for kv in status.values:
                    if kv.key == 'goals_rejected':
                        self.refused = kv.value

    def on_joints(self, msg: JointState) -> None:
        if self.first is None:
            self.first = time.monotonic()
        self.count += 1
        if self.count % self.every:
            return
        pos = ' '.join(f'{v * 1e3:8.3f}' for v in msg.position)
        vel = ' '.join(f'{v * 1e3:7.2f}' for v in msg.velocity)
        label = 'd[mm]' if len(msg.position) == 3 else 'X Y d[mm]'  # five-axis: the axes first
        line = f'#{self.count:6d} {label} {pos} | v[mm/s] {vel}'
        if self.offset is not None:
            p, q = self.offset.pose.position, self.offset.pose.orientation
            phi = 2.0 * math.atan2(q.z, q.w)
            line += (
                f' | parasitic x {p.x * 1e6:8.1f} um y {p.y * 1e6:8.1f} um '
                f'phi {phi * 1e3:7.3f} mrad'
            )
        if self.refused is not None:
            line += f' | refused {self.refused}'
        line += f' | {self.level}'
        if self.reason:  # whole: a cut message says less than none
            line += f': {self.reason}'
        if self.loop:
            line += f' | {self.loop}'
        print(line, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``prs3_echo``; exit code 0 on SIGINT/SIGTERM or after ``--duration-s``."""
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog='prs3_echo', description=__doc__)
    parser.add_argument(
        '--every', type=int, default=50, help='print one line every N joint commands'
    )
    parser.add_argument(
        '--duration-s',
        type=float,
        default=0.0,
        help='stop this long after the first joint command (0 = never)',
    )
    args = parser.parse_args(own)

    def done(node: Monitor) -> bool:
        return args.duration_s > 0 and (
            node.first is not None and time.monotonic() >= node.first + args.duration_s
        )

    return run('prs3_echo', ros_args, lambda: Monitor(max(1, args.every)), until=done)


if __name__ == '__main__':
    sys.exit(main())
