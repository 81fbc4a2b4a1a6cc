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
``prs3_mock_cnc``: the pose-goal streams a CNC controller would send, for demos and tests.

Patterns (all SI units), each goal stamped with the time its tilt belongs to:

* ``step``: one goal (``--psi``, ``--theta``, ``--z``), repeated every ``--hold-s`` with
  alternating sign.
* ``circle``: ``psi = A sin(w t), theta = A cos(w t)`` at ``--rate-hz`` goals per second (period
  ``--period-s``), starting from rest over ``--ramp-s`` as a CNC's interpolator would.
* ``random``: a random walk inside the reachable workspace (checked with the kinematics), seeded.

A CNC program moves to where a contour starts before it follows it: so does the mock. Its first
goal is the pattern's start, alone; the pattern begins ``--approach-s`` later, from rest there
(``0``: at once, for a head already at the start; the step pattern has no approach).

With a head_xy configuration (``axes: head_xy``) the goals are tool-tip goals on ``tool_goal`` in
the machine frame: the tip held at ``--tip`` (default: under the head at home) while the tool axis
follows the pattern, the classic RTCP check. With ``--malformed-every N`` every N-th message is
broken (NaN, inf, zero quaternion, wrong frame, out-of-range tilt, unreachable z, in turn), for
tests of the node's input checks.
"""

from __future__ import annotations

import argparse
import math
import random
import sys
from typing import Iterator, Sequence

from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from .config import machine_from_params, mechanism_from_params
from .conversions import pose_goal_msg, pose_msg, quaternion_from_angles
from .kinematics import Mechanism, WorkspaceError
from .parameters import ConfigError, DEFAULTS, load_parameters
from .runtime import EXIT_CONFIG, run, split_ros_args

MALFORMED_KINDS = ('nan', 'inf', 'zero_quaternion', 'wrong_frame', 'tilt', 'unreachable_z')


def ramped_time(t: float, ramp_s: float) -> float:
    """
    Return the pattern's own time at clock time ``t``: it starts from rest, as a CNC's would.

    Its rate rises from 0 to 1 over ``ramp_s`` as a smoothstep, so position, velocity and
    acceleration are continuous; after the ramp it runs ``ramp_s / 2`` behind the clock.
    """
    if ramp_s <= 0.0 or t >= ramp_s:
        return t - 0.5 * ramp_s if ramp_s > 0.0 else t
    x = max(0.0, t / ramp_s)
    return ramp_s * (x * x * x - 0.5 * x * x * x * x)


def circle(t: float, amplitude: float, period: float, ramp_s: float = 0.0) -> tuple[float, float]:
    """Return the circular tilt sweep at time t: ``(A sin(w t'), A cos(w t'))``, t' ramped."""
    w = 2.0 * math.pi / period * ramped_time(t, ramp_s)
    return amplitude * math.sin(w), amplitude * math.cos(w)


def random_walk(
    mech: Mechanism, *, seed: int, step_rad: float, z: float
) -> Iterator[tuple[float, float]]:
    """Tilts that wander by at most ``step_rad`` per goal and stay reachable at height ``z``."""
    rng = random.Random(seed)
    psi = theta = 0.0
    while True:
        for _ in range(50):
            cand = (
                psi + rng.uniform(-step_rad, step_rad),
                theta + rng.uniform(-step_rad, step_rad),
            )
            try:
                mech.inverse_tuple(cand[0], cand[1], z)
            except WorkspaceError:
                continue
            psi, theta = cand
            break
        yield psi, theta


def pattern_start(args: argparse.Namespace) -> tuple[float, float]:
    """Return the tilt a circle or random pattern starts at (where the mock's approach goes)."""
    if args.pattern == 'circle':
        return circle(0.0, args.amplitude_rad, args.period_s, args.ramp_s)
    return 0.0, 0.0  # the random walk starts at zero tilt


def pattern_value(
    args: argparse.Namespace, t: float, walk: Iterator[tuple[float, float]]
) -> tuple[float, float]:
    """Return the circle's tilt at pattern time ``t`` (s), or the random walk's next one."""
    if args.pattern == 'circle':
        return circle(t, args.amplitude_rad, args.period_s, args.ramp_s)
    return next(walk)


def malformed(kind: str, good: PoseStamped, mech: Mechanism) -> PoseStamped:
    """Return a broken copy of ``good`` of the named kind."""
    msg = PoseStamped()
    msg.header.frame_id = good.header.frame_id
    msg.header.stamp = good.header.stamp
    msg.pose = good.pose
    if kind == 'nan':
        msg.pose.position.z = math.nan
    elif kind == 'inf':
        msg.pose.orientation.x = math.inf
    elif kind == 'zero_quaternion':
        msg.pose.orientation.x = msg.pose.orientation.y = msg.pose.orientation.z = 0.0
        msg.pose.orientation.w = 0.0
    elif kind == 'wrong_frame':
        msg.header.frame_id = 'not_' + good.header.frame_id
    elif kind == 'tilt':
        return pose_goal_msg(
            mech.tilt_max[0] + 0.2,
            0.0,
            good.pose.position.z,
            frame_id=good.header.frame_id,
            stamp=good.header.stamp,
        )
    elif kind == 'unreachable_z':
        msg.pose.position.z = good.pose.position.z + 10.0 * (mech.stroke[1] - mech.stroke[0])
    else:
        raise ValueError(f'unknown malformed kind {kind!r}')
    return msg


class MockCnc(Node):
    """Publishes one pattern of pose goals on ``pose_goal``."""

    def __init__(
        self,
        args: argparse.Namespace,
        mech: Mechanism,
        machine=None,
        machine_frame: str = '',
        **node_options,
    ) -> None:
        super().__init__('prs3_mock_cnc', **node_options)
        self.args = args
        self.mech = mech
        self.machine = machine
        self.machine_frame = machine_frame
        self.frame = args.frame if args.frame is not None else DEFAULTS['base_frame']
        self.z = mech.home_z if args.z is None else args.z
        if machine is not None:
            self.tip = (
                tuple(args.tip)
                if args.tip
                else machine.tip_of(0.0, 0.0, 0.0, 0.0, self.z, 0.0, 0.0, 0.0)
            )
        self.pub = self.create_publisher(
            PoseStamped,
            'tool_goal' if machine is not None else 'pose_goal',
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE),
        )
        self.sent = 0
        self.t0 = None
        self.approach_until = None  # clock time the pattern starts at, once the approach is sent
        self.walk = random_walk(mech, seed=args.seed, step_rad=args.step_rad, z=self.z)
        period = args.hold_s if args.pattern == 'step' else 1.0 / args.rate_hz
        self.timer = self.create_timer(period, self.tick)
        self.done = False

    def tick(self) -> None:
        now = self.get_clock().now()
        a = self.args
        if self.t0 is None:
            if self.pub.get_subscription_count() < a.wait_for_subscriber:
                return
            if a.pattern != 'step' and a.approach_s > 0.0:
                if self.approach_until is None:  # the pattern's start, alone, planned to rest
                    self.approach_until = now.nanoseconds + round(a.approach_s * 1e9)
                    self._publish(*pattern_start(a), now)
                    return
                if now.nanoseconds < self.approach_until:
                    return
            self.t0 = now
        t = (now - self.t0).nanoseconds * 1e-9
        if a.duration_s > 0 and t > a.duration_s:
            self.done = True
            return
        if a.pattern == 'step':
            sign = -1.0 if self.sent % 2 else 1.0
            psi, theta = sign * a.psi, sign * a.theta
            if a.once and self.sent:
                self.done = True
                return
        else:
            psi, theta = pattern_value(a, t, self.walk)
        self._publish(psi, theta, now)

    def _publish(self, psi: float, theta: float, now) -> None:
        a = self.args
        if self.machine is not None:
            msg = pose_msg(
                self.tip,
                quaternion_from_angles(psi, theta, 0.0),
                frame_id=self.machine_frame,
                stamp=now.to_msg(),
            )
        else:
            msg = pose_goal_msg(
                psi, theta, self.z, frame_id=self.frame, stamp=now.to_msg(), mechanism=self.mech
            )
        self.sent += 1
        if a.malformed_every and self.sent % a.malformed_every == 0:
            kind = MALFORMED_KINDS[(self.sent // a.malformed_every - 1) % len(MALFORMED_KINDS)]
            msg = malformed(kind, msg, self.mech)
        self.pub.publish(msg)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='prs3_mock_cnc',
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument('--pattern', choices=('step', 'circle', 'random'), default='circle')
    p.add_argument(
        '--config', default=None, help='parameter YAML of the head (default: PM I defaults)'
    )
    p.add_argument(
        '--frame', default=None, help="pose goals' frame (default: the config's base_frame)"
    )
    p.add_argument(
        '--machine-frame',
        default=None,
        help="head_xy: tool goals' frame (default: the config's machine_frame)",
    )
    p.add_argument(
        '--rate-hz', type=float, default=200.0, help='goals per second (circle, random)'
    )
    p.add_argument(
        '--ramp-s',
        type=float,
        default=0.5,
        help='circle: it starts from rest and reaches its speed in this long (0: at once)',
    )
    p.add_argument('--amplitude-rad', type=float, default=0.2)
    p.add_argument('--period-s', type=float, default=4.0)
    p.add_argument('--psi', type=float, default=0.15, help='step goal psi [rad]')
    p.add_argument('--theta', type=float, default=-0.1, help='step goal theta [rad]')
    p.add_argument('--z', type=float, default=None, help='platform height [m] (default: home)')
    p.add_argument(
        '--tip',
        type=float,
        nargs=3,
        default=None,
        metavar=('X', 'Y', 'Z'),
        help='head_xy: tool tip to hold in the machine frame [m]',
    )
    p.add_argument(
        '--approach-s',
        type=float,
        default=1.0,
        help='circle, random: the first goal is the start, alone; the pattern begins this much '
        'later, from rest there (0: at once)',
    )
    p.add_argument('--hold-s', type=float, default=2.0, help='time between step goals [s]')
    p.add_argument('--once', action='store_true', help='step: send one goal only')
    p.add_argument(
        '--step-rad', type=float, default=0.004, help='random walk: largest change per goal'
    )
    p.add_argument('--seed', type=int, default=1)
    p.add_argument(
        '--duration-s',
        type=float,
        default=0.0,
        help='stop after this long (0 = run until stopped)',
    )
    p.add_argument(
        '--malformed-every', type=int, default=0, help='break every N-th message (0 = never)'
    )
    p.add_argument(
        '--wait-for-subscriber',
        type=int,
        nargs='?',
        const=1,
        default=0,
        metavar='N',
        help='start the clock once N subscribers (default 1: the node) listen',
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``prs3_mock_cnc``; exit code 0 on SIGINT/SIGTERM or at the end, 2 for a bad config."""
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(own)
    try:
        params = load_parameters(args.config) if args.config else {}
        mech = mechanism_from_params(params)
        machine = machine_from_params(params, mech) if params.get('axes') == 'head_xy' else None
    except ConfigError as exc:
        print(f'prs3_mock_cnc: error: {exc}', file=sys.stderr)
        return EXIT_CONFIG
    if args.frame is None:
        args.frame = str(params.get('base_frame', DEFAULTS['base_frame']))
    frame = args.machine_frame or str(params.get('machine_frame', DEFAULTS['machine_frame']))
    return run(
        'prs3_mock_cnc',
        ros_args,
        lambda: MockCnc(args, mech, machine, frame),
        until=lambda node: node.done,
    )


if __name__ == '__main__':
    sys.exit(main())
