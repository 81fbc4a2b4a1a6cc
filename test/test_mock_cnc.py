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
The mock CNC's own streams, fed to the controllers in process on exact stamps.

The mock's circle once began with a jump of its full amplitude (0.2 rad: 24 mm at the tip of the
five-axis head's 120 mm tool): the node planned that goal to rest and the second setpoint then
engaged the stream tracker far from its reference, where no command within the joint limits could
follow, and every five-axis start showed ``stream braked``. A CNC moves to where a contour starts
first; so does the mock now, and no stream it sends brakes.
"""

import math

from prs3_ros.config import build_settings, load_parameters
from prs3_ros.controller import SpindleHeadController
from prs3_ros.five_axis import FiveAxisController
from prs3_ros.mock_cnc import build_parser, pattern_start, pattern_value, random_walk
import pytest
from ros_probe import REPO


def controller(config: str):
    """Return the controller the node builds from ``config`` and a goal function for it."""
    s = build_settings(load_parameters(REPO / 'config' / config))
    cycle = 1.0 / s.control_rate_hz
    if s.five_axis:
        ctl = FiveAxisController(
            s.machine,
            *s.five_axis_limits,
            cycle_time_s=cycle,
            interpolation=s.interpolation,
            tracking=s.tracking,
            stream=s.stream,
        )
        tip = s.machine.forward(ctl.home_joints()).tip
        return ctl, lambda psi, theta, t: ctl.submit(tip, psi, theta, stamp_s=t), s
    ctl = SpindleHeadController(
        s.mechanism, s.limits, cycle_time_s=cycle, tracking=s.tracking, stream=s.stream
    )
    z = s.mechanism.home_z
    return ctl, lambda psi, theta, t: ctl.submit(psi, theta, z, stamp_s=t), s


def run_mock_stream(config: str, *mock_args: str, seconds: float = 5.0):
    """Feed what ``prs3_mock_cnc mock_args`` sends (on exact stamps) at the node's rate."""
    args = build_parser().parse_args(list(mock_args))
    ctl, submit, s = controller(config)
    walk = random_walk(
        ctl.mechanism, seed=args.seed, step_rad=args.step_rad, z=ctl.mechanism.home_z
    )
    cycle = 1.0 / s.control_rate_hz
    start = args.approach_s
    if start > 0.0:  # the mock's approach: the pattern's start alone
        submit(*pattern_start(args), 0.0)
    sent, outputs, distance = 0, [], []
    target = None
    for k in range(1, int(seconds / cycle)):
        now = k * cycle
        while start + sent / args.rate_hz <= now + 1e-12:
            t = sent / args.rate_hz
            target = submit(*pattern_value(args, t, walk), start + t)
            sent += 1
        outputs.append(ctl.step(now))
        if target is not None:  # how far the command is from the newest setpoint's joints
            distance.append(max(abs(a - b) for a, b in zip(outputs[-1].state.position, target)))
    return ctl, outputs, distance


@pytest.mark.parametrize('config', ['pm1.yaml', 'pm2.yaml', 'pm1_xy.yaml'])
def test_the_mocks_circle_is_followed_as_a_stream_without_a_brake(config):
    ctl, outputs, distance = run_mock_stream(
        config, '--pattern', 'circle', '--amplitude-rad', '0.2', '--period-s', '4'
    )
    status = ctl.stream_status()
    assert status['stream_brakes'] == 0, status['stream_last_brake']
    assert ctl.tracker.linear_cycles > 1000  # the stream was tracked, not planned point by point
    assert all(math.isfinite(v) for out in outputs for v in out.state.position)
    assert max(distance) < 1e-3  # a setpoint is 5 ms of the circle away at most


@pytest.mark.parametrize('config', ['pm1.yaml', 'pm2.yaml', 'pm1_xy.yaml'])
def test_the_mocks_random_walk_is_followed_without_drifting_off_it(config):
    """
    Each goal of the walk moves up to 4 mrad in 5 ms: noise no smooth stream explains.

    The noise limit used to take the loop's bandwidth to 0.2 Hz: the command no longer came back
    to the stream, drifted 46 mm off it and braked at the stroke 42 times. Its floor (1 Hz)
    keeps it on the walk, within every limit.
    """
    ctl, outputs, distance = run_mock_stream(config, '--pattern', 'random', seconds=8.0)
    status = ctl.stream_status()
    assert status['stream_brakes'] == 0, status['stream_last_brake']
    tr = ctl.tracker
    assert tr.linear_cycles + tr.damped_cycles + tr.ruckig_cycles > 3000  # followed as a stream
    assert max(distance[600:]) < 15e-3, max(distance)
    assert all(math.isfinite(v) for out in outputs for v in out.state.position)


def test_a_circle_that_jumps_at_its_start_is_caught_up_within_limits_without_a_brake():
    """
    Without its approach the mock's circle starts 0.2 rad from the head: what it used to do.

    That used to brake the head (the tracker's correction of such an error left the limits);
    now the error is planned away in the joints' own frame (counted as fallbacks) and the
    circle is followed from there, every cycle within every limit.
    """
    ctl, outputs, distance = run_mock_stream(
        'pm1_xy.yaml', '--pattern', 'circle', '--amplitude-rad', '0.2', '--approach-s', '0'
    )
    status = ctl.stream_status()
    assert status['stream_brakes'] == 0, status['stream_last_brake']
    assert status['stream_fallbacks'] >= 1
    assert distance[0] > 0.02  # it did start far from the circle
    assert max(distance[-500:]) < 1e-3  # caught up: a setpoint is 5 ms of the circle away
    limits = ctl.joint_limits
    for out in outputs:
        state = out.state
        for v, a, v_max, a_max in zip(
            state.velocity, state.acceleration, limits.max_velocity, limits.max_acceleration
        ):
            assert abs(v) <= v_max * (1 + 1e-9) and abs(a) <= a_max * (1 + 1e-9)
