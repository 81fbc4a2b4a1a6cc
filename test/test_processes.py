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
The node and the mock CNC as separate processes talking over real DDS (runs everywhere).

The same behaviour as the launch test, without launch_testing: the node is started with the repo's
config/pm1.yaml, a probe node in this process publishes goals and records every published topic.
"""

import functools
import math
import os

from geometry_msgs.msg import PoseStamped
import numpy as np
from prs3_ros.config import load_parameters, mechanism_from_params, motion_limits_from_params
from prs3_ros.conversions import pose_goal_msg, tilt_from_quaternion
import pytest
from rcl_interfaces.srv import GetParameters
from ros_probe import (
    assert_command_limits,
    domain_id,
    Probe,
    REPO,
    running_node,
    stamp_ns,
    start,
    stop,
)
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

CONFIG = REPO / 'config' / 'pm1.yaml'
PARAMS = load_parameters(CONFIG)
MECH = mechanism_from_params(PARAMS)
LIMITS = motion_limits_from_params(PARAMS)
RATE_HZ = float(PARAMS['control_rate_hz'])
DT = 1.0 / RATE_HZ


@pytest.fixture(scope='module')
def head(tmp_path_factory):
    """One node process for the module and a probe connected to it."""
    domain = domain_id(1)
    log = tmp_path_factory.mktemp('node') / 'prs3_node.log'
    with running_node(CONFIG, domain, log) as (proc, probe):
        yield proc, probe, domain, log


def send_goal(probe, psi, theta, z, **kw):
    probe.goal_pub.publish(pose_goal_msg(psi, theta, z, frame_id='prs3_base', **kw))


def go_and_settle(probe, goal, timeout=15.0):
    target = MECH.inverse(*goal)
    probe.clear()
    send_goal(probe, *goal)
    probe.wait_for(lambda: probe.settled(target), timeout, f'sliders to settle on {target}')
    return target


def check_limits(joints, limits=LIMITS):
    return assert_command_limits(joints, limits, [MECH.stroke] * 3)


def test_step_goal_settles_on_inverse_within_limits(head):
    _, probe, _, _ = head
    go_and_settle(probe, MECH.home)
    goal = (0.2, -0.12, MECH.home_z + 0.004)
    target = go_and_settle(probe, goal)
    # the cycle's other topics may still be on their way: wait for the last cycle's
    last = probe.joints[-1][0]
    probe.wait_for(lambda: last in probe.offsets and last in probe.poses, 5.0, 'the last cycle')
    joints, offsets, poses, _ = probe.snapshot()
    np.testing.assert_allclose(joints[-1][1], target, atol=1e-6)
    pos, vel = check_limits(joints)
    assert np.abs(vel).max() > 0.5 * min(LIMITS.max_velocity)  # it really moved
    # settled: the parasitic offset is the closed form at the goal
    last_stamp = max(stamp for stamp, _, _ in joints if stamp in offsets)
    np.testing.assert_allclose(offsets[last_stamp], MECH.parasitic(goal[0], goal[1]), atol=1e-9)
    # during motion: the forward kinematics of that very cycle's commanded sliders
    moving = [
        j for j in joints if max(map(abs, j[2])) > 1e-3 and j[0] in offsets and j[0] in poses
    ]
    assert len(moving) > 50
    guess = None
    for stamp, d, _ in moving:
        res = MECH.forward_solve(d, guess)
        guess = (res.psi, res.theta, res.z)
        np.testing.assert_allclose(offsets[stamp], (res.x, res.y, res.phi), atol=1e-9)
        p = poses[stamp].pose.position
        np.testing.assert_allclose((p.x, p.y, p.z), (res.x, res.y, res.z), atol=1e-9)


def test_circle_sweep_from_mock_cnc_is_followed_without_stopping(head, tmp_path):
    """
    The mock's stamped circle stream is followed without a stop while goals keep coming.

    Judged by message stamps and values only: a 2-core machine may starve the mock, the node or
    this probe for a while, and a point-mode head then rightly comes to rest on the last goal it
    got. So a stop is wrong unless it is exactly on the target of a goal sent shortly before.
    """
    _, probe, domain, _ = head
    go_and_settle(probe, (0.0, 0.15, MECH.home_z))  # the circle's start point
    goals = []  # (stamp, slider targets) of every goal the mock sent

    def on_goal(m):
        q = m.pose.orientation
        goals.append(
            (
                stamp_ns(m.header.stamp),
                MECH.inverse(*tilt_from_quaternion(q.x, q.y, q.z, q.w), m.pose.position.z),
            )
        )

    sub = probe.node.create_subscription(PoseStamped, 'pose_goal', on_goal, 1000)
    mock = start(
        'prs3_ros.mock_cnc',
        [
            '--config',
            str(CONFIG),
            '--pattern',
            'circle',
            '--rate-hz',
            '200',
            '--amplitude-rad',
            '0.15',
            '--period-s',
            '2.0',
            '--duration-s',
            '4.0',
            '--approach-s',
            '0',  # the test has put the head at the start
            '--wait-for-subscriber',
            '2',
        ],  # the node and this probe: the stream must not start before the node hears it
        domain,
        tmp_path / 'mock.log',
    )
    try:
        probe.wait_for(lambda: goals, 20.0, 'the first goal')
        first = goals[0][0]
        # 2 s of commands, from 0.3 s after the first goal (the start from rest)
        window = (first + 300_000_000, first + 2_300_000_000)
        probe.wait_for(
            lambda: probe.commands_through(window[1] + 1),
            30.0,
            'commands stamped 2.3 s after the first goal',
        )
        assert mock.wait(30) == 0
        joints, _, poses, _ = probe.snapshot()
    finally:
        stop(mock)
        probe.node.destroy_subscription(sub)
    joints = [j for j in joints if window[0] <= j[0] <= window[1]]
    # enough commands to judge, over the whole window: judged by their stamps, not by how many
    # arrived (a starved probe or node gets fewer of the 1000 the window has on a quiet machine)
    seen = [j[0] for j in joints]
    assert len(joints) > 100, len(joints)
    assert seen[0] - window[0] < 200_000_000 and window[1] - seen[-1] < 200_000_000
    check_limits(joints)
    # at rest = every velocity exactly zero (a reversal after a starved stream's overshoot passes
    # through slow speeds, but it is no stop)
    stops = [j for j in joints if max(map(abs, j[2])) == 0.0]
    for stamp, position, _ in stops:
        # (a starved stream ends after stream.timeout_s and the head then brakes: the goal it
        # rests on can be most of a second older than the rest)
        recent = [q for t, q in goals if t <= stamp]
        assert any(np.abs(np.subtract(position, q)).max() < 1e-6 for q in recent), (
            f'the head stopped at {stamp} ns on no goal it was sent'
        )
    stamps = np.array([t for t, _ in goals])
    gaps = np.diff(stamps[(stamps >= window[0] - 500_000_000) & (stamps <= window[1])])
    assert len(stops) < 0.2 * len(joints), (
        f'{len(stops)} of {len(joints)} commands at rest, from {stops[0][0] - first} to '
        f'{stops[-1][0] - first} ns after the first goal; goal gaps max {gaps.max()} ns'
    )  # and it mostly moved
    # and it goes round: the commanded tilt covers the circle
    tilts = []
    for stamp, _, _ in joints:
        if stamp in poses:
            q = poses[stamp].pose.orientation
            tilts.append(tilt_from_quaternion(q.x, q.y, q.z, q.w))
    tilts = np.array(tilts)
    assert np.ptp(tilts[:, 0]) > 0.2 and np.ptp(tilts[:, 1]) > 0.2
    assert np.abs(np.hypot(tilts[:, 0], tilts[:, 1]) - 0.15).max() < 0.03


def test_bad_input_is_rejected_with_a_reason_and_the_next_good_goal_works(tmp_path):
    """
    Each bad goal is refused with its reason and nothing moves; after a flood a good goal works.

    On a node of its own, in a DDS domain and a namespace of its own, started at home: a node
    that another test run on this machine happens to share a domain with cannot publish on its
    topics (such a publisher once put a foreign joint command among this test's, 'nothing
    moved'), nor can what the module's other tests left behind. Judged by conditions: each
    refusal by the node's own status counting it (its pid, the refused-goal counter one up), the
    commands by every one received from the node's own topic, the goal counters unchanged.
    """
    ns = f'bad_input_{os.getpid()}'
    log = tmp_path / 'prs3_node.log'
    with running_node(
        CONFIG,
        domain_id(50),
        log,
        probe_type=functools.partial(Probe, namespace=ns),
        args=('-r', f'__ns:=/{ns}'),
    ) as (proc, probe):
        ours = str(proc.pid)

        def statuses():
            return [d for d in probe.diagnostics if d[3].get('pid') == ours]

        def latest():
            mine = statuses()
            return mine[-1] if mine else None

        start_goal = (0.05, 0.05, MECH.home_z)
        start_target = go_and_settle(probe, start_goal, timeout=30.0)
        # a status made at rest on the start target: the counts everything is judged against
        probe.clear()
        probe.wait_for(
            lambda: (
                latest() is not None
                and np.allclose(
                    [float(v) for v in latest()[3]['sliders_m'].split()], start_target, atol=1e-9
                )
            ),
            30.0,
            'a status of this node at rest on the start goal',
        )
        accepted = latest()[3]['goals_accepted']
        rejected = int(latest()[3]['goals_rejected'])
        probe.clear()
        good = pose_goal_msg(0.1, 0.0, MECH.home_z, frame_id='prs3_base')
        bad = []
        m = pose_goal_msg(0.1, 0.0, MECH.home_z, frame_id='prs3_base')
        m.pose.position.z = math.nan
        bad.append((m, 'non-finite goal position', 'non_finite'))
        m = pose_goal_msg(0.1, 0.0, MECH.home_z, frame_id='prs3_base')
        m.pose.orientation.y = math.inf
        bad.append((m, 'non-finite quaternion', 'non_finite'))
        m = pose_goal_msg(0.1, 0.0, MECH.home_z, frame_id='prs3_base')
        m.pose.orientation.x = m.pose.orientation.y = 0.0
        m.pose.orientation.z = m.pose.orientation.w = 0.0
        bad.append((m, 'quaternion norm 0', 'quaternion'))
        m = pose_goal_msg(0.1, 0.0, MECH.home_z, frame_id='tool0')
        bad.append((m, 'is not the base frame', 'frame'))
        bad.append(
            (
                pose_goal_msg(MECH.tilt_max[0] + 0.05, 0.0, MECH.home_z, frame_id='prs3_base'),
                'tilt psi',
                'tilt',
            )
        )
        bad.append(
            (
                pose_goal_msg(0.0, 0.0, MECH.home_z + 0.2, frame_id='prs3_base'),
                'above stroke max',
                'stroke',
            )
        )
        for k, (msg, reason, limit) in enumerate(bad, 1):
            probe.goal_pub.publish(msg)
            # the first status that counts this refusal: made after it, so it is about it
            probe.wait_for(
                lambda k=k: (
                    latest() is not None and int(latest()[3]['goals_rejected']) >= rejected + k
                ),
                30.0,
                f"the node's status counting the refusal '{reason}'",
            )
            level, message, values = next(
                d for d in statuses() if int(d[3]['goals_rejected']) >= rejected + k
            )[1:4]
            assert int(values['goals_rejected']) == rejected + k, values
            assert level == 2 and reason in message, (level, message)
            assert values['rejected_limit'] == limit and reason in values['goal_rejected']
        # the commands up to the last status: the probe's queue of them may run seconds behind
        last_status = statuses()[-1][4]
        probe.wait_for(
            lambda: probe.commands_through(last_status),
            30.0,
            'the commands up to the last status',
        )
        joints, _, _, _ = probe.snapshot()
        mine = statuses()
        # nothing moved: every command of this node and every status it made since kept the
        # sliders on the start goal, and it accepted no goal
        assert joints and mine
        assert all(max(abs(a - b) for a, b in zip(j[1], start_target)) < 1e-9 for j in joints)
        assert all(max(map(abs, j[2])) == 0.0 for j in joints)
        for _, _, _, values, _ in mine:
            sliders = [float(v) for v in values['sliders_m'].split()]
            assert np.allclose(sliders, start_target, atol=1e-9), values['sliders_m']
            assert values['goals_accepted'] == accepted, values
        assert probe.node.count_publishers(f'/{ns}/joint_commands') == 1
        # a flood: 1500 goals in one burst, good and bad mixed; the goal after it is taken after
        # the whole burst (one publisher: its goals arrive in order)
        for k in range(1500):
            probe.goal_pub.publish(bad[k % len(bad)][0] if k % 3 else good)
        target = go_and_settle(probe, (-0.1, 0.08, MECH.home_z), timeout=60.0)
        assert proc.poll() is None, 'the node died'
        joints, offsets, _, _ = probe.snapshot()
        check_limits(joints)
        assert offsets and all(np.isfinite(v).all() for v in offsets.values())
        np.testing.assert_allclose(joints[-1][1], target, atol=1e-6)


def test_malformed_mock_stream_does_not_hurt(head, tmp_path):
    proc, probe, domain, _ = head
    go_and_settle(probe, MECH.home)
    probe.clear()
    mock = start(
        'prs3_ros.mock_cnc',
        [
            '--config',
            str(CONFIG),
            '--pattern',
            'random',
            '--rate-hz',
            '300',
            '--malformed-every',
            '4',
            '--duration-s',
            '2.0',
            '--wait-for-subscriber',
        ],
        domain,
        tmp_path / 'mock.log',
    )
    try:
        mock.wait(20)
    finally:
        stop(mock)
    assert mock.returncode == 0

    def reasons():
        return {d[3].get('rejected_limit') for d in probe.diagnostics if d[1] == 2}

    probe.wait_for(
        lambda: {'non_finite', 'quaternion', 'frame'} <= reasons(), 10.0, 'each reason reported'
    )
    # at rest after the last refusal, by stamps (the probe's commands may run behind its
    # statuses: a command at rest before the stream's goals came is not the rest after them)
    last_refusal = max(d[4] for d in probe.diagnostics if d[1] == 2)
    probe.wait_for(
        lambda: (
            probe.commands_through(last_refusal) and max(map(abs, probe.joints[-1][2])) == 0.0
        ),
        10.0,
        'the head at rest after it',
    )
    joints, offsets, _, _ = probe.snapshot()
    assert proc.poll() is None
    assert max(max(map(abs, j[2])) for j in joints) > 0.0  # the stream's valid goals moved it
    check_limits(joints)
    assert offsets and all(np.isfinite(v).all() for v in offsets.values())
    go_and_settle(probe, MECH.home)


def _set(probe, name, value):
    return probe.set_param('/prs3_kinematics', name, value)


def _trace(joints, log) -> str:
    """Say, for a failure message, how a move went and what the node logged."""
    speeds = [max(map(abs, v)) for _, _, v in joints]
    peak = int(np.argmax(speeds)) if speeds else 0
    moving = [i for i, v in enumerate(speeds) if v > 0.0]
    lines = log.read_text(errors='replace').splitlines() if log.exists() else []
    return (
        f'{len(joints)} commands, moving from {moving[:1]} to {moving[-1:]}, '
        f'peak {speeds[peak] if speeds else 0:.4f} m/s at {peak}: '
        f'{joints[peak] if joints else None}; first {joints[:1]}; node log:\n'
        + '\n'.join(lines[-30:])
    )


def test_parameters_invalid_refused_valid_applied(head):
    _, probe, _, log = head
    go_and_settle(probe, MECH.home)
    res = _set(probe, 'limits.stroke_m', [0.2, 0.1])
    assert not res.successful and 'stroke' in res.reason
    res = _set(probe, 'limits.max_velocity_m_s', [0.02, -1.0, 0.02])
    assert not res.successful and 'max_velocity' in res.reason
    res = _set(probe, 'control_rate_hs', 100.0)  # what ros2 param set answers
    assert not res.successful
    assert "unknown parameter 'control_rate_hs' (did you mean 'control_rate_hz'?)" in res.reason
    got = probe.call(
        GetParameters,
        '/prs3_kinematics/get_parameters',
        GetParameters.Request(names=['limits.stroke_m']),
    ).values[0]
    assert list(got.double_array_value) == [0.105, 0.195]
    res = _set(probe, 'limits.max_velocity_m_s', [0.02, 0.02, 0.02])
    assert res.successful, res.reason
    try:
        # at rest first, and a status stamped after it with nothing staged: the limit is in
        # force before the move starts (a goal of an earlier test still arriving may have
        # moved the head, and a change staged then applies at rest)
        go_and_settle(probe, MECH.home)
        rested = probe.joints[-1][0]
        probe.wait_for(
            lambda: any(
                d[4] >= rested and 'pending_parameters' not in d[3] for d in probe.diagnostics
            ),
            10.0,
            'a status after the rest with no parameter staged',
        )
        go_and_settle(probe, (0.15, 0.1, MECH.home_z), timeout=20.0)
        joints, _, _, _ = probe.snapshot()
        vmax = np.abs([j[2] for j in joints]).max()
        # the new limit is in force, and reached
        assert 0.015 < vmax <= 0.02 + 1e-9, _trace(joints, log)
    finally:
        assert _set(probe, 'limits.max_velocity_m_s', list(LIMITS.max_velocity)).successful


def test_ros2_control_outputs(head):
    _, probe, _, _ = head
    go_and_settle(probe, MECH.home)
    arrays, trajectories = [], []
    probe.node.create_subscription(
        Float64MultiArray,
        'slider_position_controller/commands',
        lambda m: arrays.append(list(m.data)),
        100,
    )
    trajectory_sub = probe.node.create_subscription(
        JointTrajectory, 'slider_trajectory_controller/joint_trajectory', trajectories.append, 10
    )
    try:
        assert _set(probe, 'command_out_type', 'Float64MultiArray').successful
        probe.wait_for(lambda: len(arrays) > 20, 10.0, 'Float64MultiArray commands')
        target = go_and_settle(probe, (0.1, 0.1, MECH.home_z))
        probe.wait_for(
            lambda: np.allclose(arrays[-1], target, atol=1e-6), 5.0, 'the array at the target'
        )
        assert np.isfinite(arrays).all()
        assert _set(probe, 'command_out_type', 'JointTrajectory').successful
        probe.wait_for(
            lambda: trajectory_sub.get_publisher_count() > 0, 10.0, 'the trajectory publisher'
        )
        target = go_and_settle(probe, (-0.1, 0.05, MECH.home_z))
        probe.wait_for(lambda: len(trajectories) > 0, 5.0, 'a JointTrajectory')
        traj = trajectories[-1]
        assert traj.joint_names == ['slider_1', 'slider_2', 'slider_3']
        times = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in traj.points]
        assert all(b > a for a, b in zip(times, times[1:]))
        np.testing.assert_allclose(traj.points[-1].positions, target, atol=1e-9)
        assert max(map(abs, traj.points[-1].velocities)) < 1e-9
        for p in traj.points:
            assert len(p.positions) == len(p.velocities) == len(p.accelerations) == 3
            assert (np.abs(p.velocities) <= np.array(LIMITS.max_velocity) + 1e-9).all()
    finally:
        assert _set(probe, 'command_out_type', 'none').successful


def test_diagnostics_ok_at_rest_and_warn_near_a_limit(head):
    _, probe, _, _ = head
    go_and_settle(probe, MECH.home)
    probe.wait_for(lambda: any(d[1] == 0 for d in probe.diagnostics), 5.0, 'an OK status')
    near = (0.99 * MECH.tilt_max[0], 0.0, MECH.home_z)
    go_and_settle(probe, near)
    probe.clear()
    probe.wait_for(lambda: len(probe.diagnostics) >= 3, 5.0, 'diagnostics')
    _, _, _, diags = probe.snapshot()
    assert all(d[1] == 1 and 'tilt psi' in d[2] for d in diags), [d[2] for d in diags]
    values = diags[-1][3]
    assert float(values['psi_rad']) == pytest.approx(near[0], abs=1e-9)
    probe.wait_for(lambda: probe.loop_diagnostics, 5.0, 'the control loop status')
    loop = probe.loop_diagnostics[-1][3]
    assert float(loop['compute_p99_us']) > 0 and int(loop['cycles']) > 0
    assert float(loop['diagnostics_p99_us']) > 0 and loop['realtime'].startswith('off')
    go_and_settle(probe, MECH.home)
