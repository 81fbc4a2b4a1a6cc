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

import numpy as np
from prs3_ros.config import build_settings, load_parameters
from prs3_ros.controller import SpindleHeadController
from prs3_ros.five_axis import FiveAxisController
from prs3_ros.mock_cnc import build_parser, MockCnc, pattern_start, pattern_value, random_walk
import pytest
from references import MALFORMED_REFUSALS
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


class MockClock:
    """The mock's clock: ROS time that advances only when the test says so."""

    def __init__(self, ns: int = 1_000_000_000_000) -> None:
        self.ns = ns

    def now(self):
        """Return the clock's time as rclpy's clocks do."""
        from rclpy.time import Time

        return Time(nanoseconds=self.ns)


def mock_from_main(context, monkeypatch, *argv: str):
    """
    Build the node ``prs3_mock_cnc argv`` runs, as its ``main`` builds it, on a clock of the test.

    Returns the node, its clock and the list its publisher appends each message to.
    """
    from prs3_ros import mock_cnc

    built = []
    monkeypatch.setattr(mock_cnc, 'MockCnc', lambda *a: MockCnc(*a, context=context))

    def run(name, ros_args, make_node, until=None):
        built.append(make_node())
        return 0

    monkeypatch.setattr(mock_cnc, 'run', run)
    assert mock_cnc.main(list(argv)) == 0
    node = built[0]
    clock = MockClock()
    node.get_clock = lambda: clock
    sent = []
    node.pub.publish = sent.append
    return node, clock, sent


def ticked(node, clock, count: int, step_ns: int) -> list[int]:
    """Advance the clock by ``step_ns`` and tick, ``count`` times; destroy the node; the times."""
    ticks = []
    try:
        for _ in range(count):
            clock.ns += step_ns
            node.tick()
            ticks.append(clock.ns)
    finally:
        node.destroy_node()
    return ticks


def stamp_ns(msg) -> int:
    """Return a message's header stamp in nanoseconds."""
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def test_the_mocks_circle_is_its_start_alone_then_the_circle_of_its_period_from_rest(
    context, monkeypatch
):
    """
    The approach's goal alone, ``--approach-s`` of silence, then the circle from its start.

    The circle is judged by its own definition: after the ramp the tilt turns at ``2 pi /
    period`` on a circle of the amplitude, and each goal is stamped with its tick's time.
    """
    from prs3_ros.conversions import goal_from_pose

    a, period, rate = 0.2, 2.0, 100.0
    node, clock, sent = mock_from_main(
        context,
        monkeypatch,
        *('--config', str(REPO / 'config' / 'pm1.yaml'), '--pattern', 'circle'),
        *('--amplitude-rad', str(a), '--period-s', str(period), '--rate-hz', str(rate)),
        *('--approach-s', '0.5', '--ramp-s', '0.4'),
    )
    try:
        assert node.pub.topic_name == '/pose_goal'
        assert node.timer.timer_period_ns == round(1e9 / rate)
        start_ns = clock.ns
        ticks = []  # the clock time of each tick that sent a goal
        for k in range(400):
            clock.ns = start_ns + k * 10_000_000
            before = len(sent)
            node.tick()
            ticks += [clock.ns] * (len(sent) - before)
    finally:
        node.destroy_node()
    assert [stamp_ns(m) for m in sent] == ticks  # each goal stamped with its tick's time
    goals = [goal_from_pose(m, base_frame='prs3_base') for m in sent]
    z = node.mech.home_z
    assert all(g[2] == pytest.approx(z, abs=1e-12) for g in goals)
    # the approach: the circle's start alone, then nothing until 0.5 s later
    assert goals[0][:2] == pytest.approx((0.0, a), abs=1e-12)
    assert ticks[1] - ticks[0] == 500_000_000
    assert goals[1][:2] == pytest.approx((0.0, a), abs=1e-12)  # the circle begins there
    # every goal after it 10 ms apart, on the circle
    assert all(t1 - t0 == 10_000_000 for t0, t1 in zip(ticks[1:], ticks[2:]))
    assert all(math.hypot(*g[:2]) == pytest.approx(a, abs=1e-9) for g in goals)
    angles = [math.atan2(g[0], g[1]) for g in goals[1:]]
    steps = [(b - c + math.pi) % (2 * math.pi) - math.pi for c, b in zip(angles, angles[1:])]
    w = 2 * math.pi / period * 0.01  # per goal at full speed
    assert steps[0] < 0.01 * w  # from rest
    assert all(s >= -1e-12 for s in steps)  # the tilt turns one way only
    assert all(s == pytest.approx(w, rel=1e-9) for s in steps[45:])  # the ramp (0.4 s) is over
    assert max(steps[:40]) < w


def test_the_mocks_step_is_one_goal_a_hold_at_its_height_and_once_is_one_goal(
    context, monkeypatch
):
    """``--hold-s`` is the time between step goals, ``--z`` their height, ``--once`` one goal."""
    from prs3_ros.conversions import goal_from_pose

    config = str(REPO / 'config' / 'pm1.yaml')
    node, clock, sent = mock_from_main(
        context, monkeypatch, '--config', config, '--pattern', 'step', '--hold-s', '1.5'
    )
    try:
        assert node.timer.timer_period_ns == 1_500_000_000
    finally:
        node.destroy_node()
    node, clock, sent = mock_from_main(
        context,
        monkeypatch,
        *('--config', config, '--pattern', 'step', '--once', '--z', '0.33'),
        *('--psi', '0.1', '--theta', '0.05'),
    )
    ticked(node, clock, 4, 2_000_000_000)
    assert node.done
    assert len(sent) == 1
    assert goal_from_pose(sent[0], base_frame='prs3_base') == pytest.approx((0.1, 0.05, 0.33))


def test_the_mocks_random_walk_is_seeded_and_stays_reachable_at_its_height(context, monkeypatch):
    """
    At a height where the tilts reach less far than at home, every goal of the walk is reachable.

    At 0.37 m PM I reaches about 0.24 rad (0.52 at home): a walk of 50 mrad steps runs into
    that edge many times in 2000 goals. The same seed gives the same walk, another another.
    """
    from prs3_ros.conversions import goal_from_pose
    from prs3_ros.kinematics import WorkspaceError

    s = build_settings(load_parameters(REPO / 'config' / 'pm1.yaml'))
    mech, z, step = s.mechanism, 0.37, 0.05
    with pytest.raises(WorkspaceError):
        mech.inverse_tuple(0.3, 0.0, z)  # the edge is nearer than at home
    mech.inverse_tuple(0.3, 0.0, mech.home_z)
    walk = random_walk(mech, seed=4, step_rad=step, z=z)
    tilts = [(0.0, 0.0)] + [next(walk) for _ in range(2000)]
    for psi, theta in tilts:
        mech.inverse_tuple(psi, theta, z)  # reachable: no WorkspaceError
    assert max(max(abs(psi), abs(theta)) for psi, theta in tilts) > 0.15  # it went to the edge
    for (p0, t0), (p1, t1) in zip(tilts, tilts[1:]):
        assert abs(p1 - p0) <= step and abs(t1 - t0) <= step
    assert sum(t != tilts[0] for t in tilts) > 1900  # it does wander
    again = random_walk(mech, seed=4, step_rad=step, z=z)
    assert [next(again) for _ in range(2000)] == tilts[1:]
    other = random_walk(mech, seed=5, step_rad=step, z=z)
    assert [next(other) for _ in range(50)] != tilts[1:51]
    # the mock's own walk: at its --z, seeded by --seed
    runs = []
    for seed in ('4', '4', '5'):
        node, clock, sent = mock_from_main(
            context,
            monkeypatch,
            *('--config', str(REPO / 'config' / 'pm1.yaml'), '--pattern', 'random'),
            *('--z', str(z), '--step-rad', str(step), '--seed', seed, '--approach-s', '0'),
        )
        ticked(node, clock, 300, 5_000_000)
        goals = [goal_from_pose(m, base_frame='prs3_base') for m in sent]
        assert len(goals) == 300 and all(g[2] == pytest.approx(z, abs=1e-12) for g in goals)
        runs.append([g[:2] for g in goals])
    np.testing.assert_allclose(runs[0], tilts[1:301], rtol=0, atol=1e-12)
    assert runs[1] == runs[0] and runs[2] != runs[0]


@pytest.mark.parametrize('own_tip', [False, True])
def test_the_mocks_tool_goals_hold_the_tip_in_the_machine_frame_and_follow_the_circle(
    context, monkeypatch, own_tip
):
    """With head_xy, each tool goal: the tip held, in the machine frame, the circle's tilt."""
    from prs3_ros.conversions import tool_goal_from_pose

    a, period = 0.12, 3.0
    extra = ['--tip', '0.01', '-0.02', '0.2', '--machine-frame', 'cell'] if own_tip else []
    node, clock, sent = mock_from_main(
        context,
        monkeypatch,
        *('--config', str(REPO / 'config' / 'pm1_xy.yaml'), '--pattern', 'circle'),
        *('--amplitude-rad', str(a), '--period-s', str(period), '--ramp-s', '0'),
        *('--approach-s', '0', '--rate-hz', '200', *extra),
    )
    try:
        assert node.pub.topic_name == '/tool_goal'
        start_ns = clock.ns
        for k in range(300):
            clock.ns = start_ns + k * 5_000_000
            node.tick()
        machine = node.machine
    finally:
        node.destroy_node()
    frame = 'cell' if own_tip else 'prs3_machine'
    home_tip = machine.tip_of(0.0, 0.0, 0.0, 0.0, node.mech.home_z, 0.0, 0.0, 0.0)
    tip = (0.01, -0.02, 0.2) if own_tip else home_tip
    assert len(sent) == 300
    for k, msg in enumerate(sent):
        t = k * 0.005
        assert stamp_ns(msg) == start_ns + k * 5_000_000
        got_tip, psi, theta = tool_goal_from_pose(msg, machine_frame=frame)
        assert got_tip == pytest.approx(tip, abs=1e-12)
        w = 2 * math.pi * t / period
        assert (psi, theta) == pytest.approx((a * math.sin(w), a * math.cos(w)), abs=1e-9)


def test_every_nth_mock_message_is_broken_in_turn_and_keeps_its_stamp(context, monkeypatch):
    """
    ``--malformed-every 3``: messages 3, 6, 9, ... broken, NaN first, each kind in turn.

    The others are the walk's good goals; a broken one keeps its goal's stamp (and its frame,
    but for the wrong frame): it is the goal it replaced with one flaw.
    """
    from prs3_ros.conversions import goal_from_pose, InvalidMessage
    from prs3_ros.controller import GoalRejected
    from prs3_ros.mock_cnc import MALFORMED_KINDS

    node, clock, sent = mock_from_main(
        context,
        monkeypatch,
        *('--config', str(REPO / 'config' / 'pm1.yaml'), '--pattern', 'random'),
        *('--malformed-every', '3', '--approach-s', '0'),
    )
    ticks = ticked(node, clock, 36, 5_000_000)
    ctl, _, s = controller('pm1.yaml')
    walk = random_walk(s.mechanism, seed=1, step_rad=0.004, z=s.mechanism.home_z)
    assert len(sent) == 36
    for k, (msg, tick) in enumerate(zip(sent, ticks), start=1):
        good = next(walk)
        assert stamp_ns(msg) == tick, k
        if k % 3:
            goal = goal_from_pose(msg, base_frame='prs3_base')
            assert goal == pytest.approx((*good, s.mechanism.home_z), abs=1e-12), k
            continue
        kind = MALFORMED_KINDS[(k // 3 - 1) % len(MALFORMED_KINDS)]
        assert (msg.header.frame_id != 'prs3_base') == (kind == 'wrong_frame'), k
        with pytest.raises((InvalidMessage, GoalRejected)) as err:
            ctl.submit(*goal_from_pose(msg, base_frame='prs3_base'))
        assert err.value.limit == MALFORMED_REFUSALS[kind], (k, kind)
    assert MALFORMED_KINDS[0] == 'nan'
    assert [math.isnan(m.pose.position.z) for m in sent[2::3]] == [j % 6 == 0 for j in range(12)]
