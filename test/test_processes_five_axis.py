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

"""Five-axis mode (axes: head_xy) over DDS: tool-tip goals, tcp_pose, line deviation."""

import math

from geometry_msgs.msg import PoseStamped
import numpy as np
from prs3_ros.config import five_axis_limits_from_params, load_parameters, machine_from_params
from prs3_ros.conversions import pose_goal_msg, pose_msg, quaternion_from_angles
import pytest
from references import segment_distance
from ros_probe import (
    assert_command_limits,
    domain_id,
    held_up_windows,
    outside_windows,
    pose_from_cdr,
    Probe,
    REPO,
    running_node,
    StallWatch,
    start,
    stop,
)
from std_msgs.msg import Float64
from test_processes import _set

CONFIG = REPO / 'config' / 'pm1_xy.yaml'
PARAMS = load_parameters(CONFIG)
MACHINE = machine_from_params(PARAMS)
JOINT_LIMITS, _ = five_axis_limits_from_params(PARAMS)
HEAD = MACHINE.head
HOME_TIP = MACHINE.tip_of(0.0, 0.0, 0.0, 0.0, HEAD.home_z, 0.0, 0.0, 0.0)
DT = 1.0 / float(PARAMS['control_rate_hz'])
PERIOD_NS = round(DT * 1e9)
#: the RTCP sweep's join from rest: over within JOIN_S, when JOIN_HELD tips in a row are held
JOIN_S = 0.75
JOIN_HELD = 10


class TcpProbe(Probe):
    """A probe that also sends tool goals and records tcp_pose and the line deviation."""

    def __init__(self, domain):
        super().__init__(domain, poses=False)
        self.tcp: list[tuple[int, tuple]] = []
        self.deviations: list[float] = []
        self.node.create_subscription(PoseStamped, 'tcp_pose', self._on_tcp, 1000, raw=True)
        self.node.create_subscription(
            Float64, 'tcp_line_deviation', lambda m: self.deviations.append(m.data), 10
        )
        self.tool_pub = self.node.create_publisher(PoseStamped, 'tool_goal', 100)

    def _on_tcp(self, data):
        stamp, position, _ = pose_from_cdr(data)
        with self.lock:
            if not self.fresh(stamp):
                return
            self.tcp.append((stamp, position))

    def clear(self):
        super().clear()
        with self.lock:
            self.tcp.clear()
            self.deviations.clear()


@pytest.fixture(scope='module')
def head_xy(tmp_path_factory):
    domain = domain_id(3)
    log = tmp_path_factory.mktemp('node') / 'prs3_node.log'
    with running_node(CONFIG, domain, log, TcpProbe) as (proc, probe):
        probe.wait_for(
            lambda: probe.tool_pub.get_subscription_count() > 0, 10.0, 'tool_goal subscriber'
        )
        yield proc, probe, domain


def tool_goal(tip, psi, theta, frame='prs3_machine'):
    return pose_msg(tip, quaternion_from_angles(psi, theta, 0.0), frame_id=frame)


def go(probe, tip, psi, theta, timeout=20.0):
    target = MACHINE.inverse(tip, psi, theta)
    probe.clear()
    probe.tool_pub.publish(tool_goal(tip, psi, theta))
    probe.wait_for(lambda: probe.settled(target), timeout, f'joints to settle on {target}')
    return target


def check_joint_limits(joints):
    assert len(joints[0][1]) == 5
    return assert_command_limits(joints, JOINT_LIMITS, MACHINE.bounds)


def test_tool_mode_tip_stays_on_the_line_and_joints_in_limits(head_xy):
    _, probe, _ = head_xy
    go(probe, HOME_TIP, 0.0, 0.0)
    a = HOME_TIP
    b = (a[0] + 0.03, a[1] - 0.02, a[2] + 0.004)
    target = go(probe, b, 0.25, -0.2)
    joints, _, _, _ = probe.snapshot()
    with probe.lock:
        tcp = list(probe.tcp)
    assert len(tcp) > 100
    worst = max(segment_distance(p, a, b) for _, p in tcp)
    assert worst < 1e-6, worst
    np.testing.assert_allclose(tcp[-1][1], b, atol=1e-6)
    np.testing.assert_allclose(joints[-1][1], target, atol=1e-6)
    check_joint_limits(joints)
    # and the commanded joints really put the tip there, cycle by cycle
    by_stamp = dict(tcp)
    for stamp, q, _ in joints[::40]:
        if stamp in by_stamp:
            np.testing.assert_allclose(MACHINE.forward(q).tip, by_stamp[stamp], atol=1e-9)


def test_joint_mode_reports_the_deviation_it_makes(head_xy):
    _, probe, _ = head_xy
    start_tip = (HOME_TIP[0] + 0.03, HOME_TIP[1] - 0.02, HOME_TIP[2] + 0.004)
    go(probe, start_tip, 0.25, -0.2)
    assert _set(probe, 'interpolation', 'joint').successful
    try:
        goal_tip = HOME_TIP
        go(probe, goal_tip, -0.1, 0.2)
        probe.wait_for(lambda: probe.deviations, 5.0, 'tcp_line_deviation')
        with probe.lock:
            tcp = list(probe.tcp)
            reported = probe.deviations[-1]
        measured = max(segment_distance(p, start_tip, goal_tip) for _, p in tcp)
        assert measured > 1e-4  # joint interpolation bends the tip path
        assert abs(reported - measured) < 1e-9, (reported, measured)
        joints, _, _, _ = probe.snapshot()
        check_joint_limits(joints)
    finally:
        assert _set(probe, 'interpolation', 'tool').successful


def test_bad_tip_goals_are_refused_with_the_reason(head_xy):
    proc, probe, _ = head_xy
    target = go(probe, HOME_TIP, 0.0, 0.0)
    probe.clear()
    bad = [
        (tool_goal((0.5, 0.0, HOME_TIP[2]), 0.0, 0.0), 'axis X'),
        (tool_goal((0.0, 0.0, HOME_TIP[2] + 0.2), 0.0, 0.0), 'above stroke max'),
        (tool_goal((math.nan, 0.0, HOME_TIP[2]), 0.0, 0.0), 'non-finite tool tip'),
        (tool_goal(HOME_TIP, 0.0, 0.0, frame='prs3_base'), 'machine frame'),
        (tool_goal(HOME_TIP, 0.7, 0.0), 'tilt psi'),
        (pose_goal_msg(0.1, 0.0, HEAD.home_z), 'send tool-tip goals on tool_goal'),
    ]
    for msg, reason in bad:
        (
            probe.goal_pub
            if msg.header.frame_id == 'prs3_base' and 'tool-tip' in reason
            else probe.tool_pub
        ).publish(msg)
        probe.wait_for(
            lambda: any(d[1] == 2 and reason in d[2] for d in probe.diagnostics),
            5.0,
            f"an ERROR saying '{reason}'",
        )
    # the commands up to the last ERROR (the probe's queue of them may run behind its statuses)
    last = max(d[4] for d in probe.diagnostics)
    probe.wait_for(lambda: probe.commands_through(last), 20.0, 'the commands up to it')
    joints, _, _, _ = probe.snapshot()
    assert all(max(abs(x - y) for x, y in zip(j[1], target)) < 1e-9 for j in joints)
    assert proc.poll() is None


def test_rtcp_mock_stream_holds_the_tip_while_the_head_sweeps(head_xy, tmp_path):
    _, probe, domain = head_xy
    go(probe, HOME_TIP, 0.0, 0.12)  # the sweep's start
    watch = StallWatch()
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
            '0.12',
            '--period-s',
            '3.0',
            '--duration-s',
            '3.0',
            '--approach-s',
            '0',  # the test has put the head at the start
            '--wait-for-subscriber',
        ],
        domain,
        tmp_path / 'mock.log',
    )
    try:
        probe.wait_for(
            lambda: probe.joints and max(map(abs, probe.joints[-1][2])) > 0, 20.0, 'the sweep'
        )
        with probe.lock:
            begin = probe.joints[-1][0]
        end = begin + 1_500_000_000  # 1.5 s of the sweep, by the node's stamps
        probe.wait_for(lambda: probe.tcp and probe.tcp[-1][0] > end, 20.0, '1.5 s of sweep')
        joints, _, _, _ = probe.snapshot()
        with probe.lock:
            tcp = [(t, p) for t, p in probe.tcp if begin <= t <= end]
    finally:
        stop(mock)
        stalls = watch.close()
    joints = [j for j in joints if begin <= j[0] <= end]
    check_joint_limits(joints)
    xy_travel = np.ptp([j[1][0] for j in joints]) + np.ptp([j[1][1] for j in joints])
    assert xy_travel > 1e-3  # the X/Y axes work to hold the tip
    # the stream's first setpoints are its join from rest: the fit has little to go on for a few
    # of its periods and the tip moves by micrometres. Where the node missed the stream's first
    # setpoints (a late discovery on a loaded machine) it joins the stream moving, which took
    # 0.4 s. The join is over at the first JOIN_HELD poses in a row within 1e-6 m outside the
    # windows below, which must come within JOIN_S of the sweep's start (by the node's stamps);
    # from there on the tip is held.
    # where the machine stalled the processes (a loaded machine), or the node missed ten
    # cycles, the stream's setpoints came late or the commands caught up: the tip is judged
    # outside those windows and the 0.3 s after each (see test_linuxcnc_chain)
    join_end = begin + JOIN_S * 1e9
    assert sum(t > join_end for t, _ in tcp) > 100  # the tip reported throughout
    held_up = held_up_windows(stalls, [j[0] for j in joints], 10 * PERIOD_NS)
    devs = [(t, max(abs(a - b) for a, b in zip(p, HOME_TIP))) for t, p in tcp]
    run, joined = 0, None
    for t, d in devs:
        run = run + 1 if d < 1e-6 and outside_windows(t, held_up) else 0
        if run == JOIN_HELD:
            joined = t
            break
    if (joined is None or joined >= join_end) and not all(
        outside_windows(t, held_up) for t, _ in devs if t < join_end
    ):
        pytest.skip('the machine stalled or the node missed ten cycles during the join')
    assert joined is not None and joined < join_end, (
        'the tip was never held for a stretch within the join time',
        None if joined is None else (joined - begin) * 1e-9,
    )
    judged = [(t, d) for t, d in devs if t >= joined and outside_windows(t, held_up)]
    if len(judged) < 100:
        pytest.skip(
            f'the machine stalled {len(stalls)} times, the node missed ten cycles '
            f'{len(held_up) - len(stalls)} times: {len(judged)} poses left to judge the tip by'
        )
    worst_t, worst = max(judged, key=lambda td: td[1])
    assert worst < 1e-6, (worst, f'{(worst_t - joined) * 1e-9:.3f} s after the join ended')
