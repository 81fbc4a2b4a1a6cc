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
Stream tracking over DDS: the mock CNC's stamped circle, followed by the node process.

The same node follows the same stream twice, ``tracking: point`` and ``tracking: stream``; the
error is the tilt of the stamped ``platform_pose`` against the mock's circle at that stamp
(the mock stamps each goal with the time its tilt belongs to; its first goal is t = 0). Judged by
stamps only, so a loaded machine delays messages without changing the result.
"""

import math

from geometry_msgs.msg import PoseStamped
import numpy as np
from prs3_ros.config import load_parameters, mechanism_from_params
from prs3_ros.conversions import pose_goal_msg
import pytest
from ros_probe import domain_id, REPO, running_node, stamp_ns, start, stop

CONFIG = REPO / 'config' / 'pm1.yaml'
MECH = mechanism_from_params(load_parameters(CONFIG))
A, PERIOD, RATE = 0.15, 2.0, 200.0


def tilt(q) -> tuple[float, float]:
    """Return (psi, theta) of the tool axis of a quaternion: its rotation's third column."""
    x, y, z, w = q.x, q.y, q.z, q.w
    ax, ay, az = 2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)
    return math.atan2(-ay, math.hypot(ax, az)), math.atan2(ax, az)


def circle(t: float) -> tuple[float, float]:
    w = 2.0 * math.pi / PERIOD
    return A * math.sin(w * t), A * math.cos(w * t)


@pytest.fixture(scope='module')
def node(tmp_path_factory):
    domain = domain_id(90)
    log = tmp_path_factory.mktemp('stream') / 'node.log'
    with running_node(CONFIG, domain, log) as (proc, probe):
        yield proc, probe, domain, log


def follow(probe, domain, tmp_path, mode: str):
    """Run the mock's circle with the node in ``mode``; return the steady-state tilt errors."""
    assert probe.set_param('/prs3_kinematics', 'tracking', mode).successful
    target = MECH.inverse(*circle(0.0), MECH.home_z)
    probe.goal_pub.publish(pose_goal_msg(*circle(0.0), MECH.home_z, frame_id='prs3_base'))
    probe.wait_for(lambda: probe.settled(target), 20.0, 'the circle start')
    goals = []  # (stamp, psi, theta) of what the mock sent

    def on_goal(m):
        goals.append((stamp_ns(m.header.stamp), *tilt(m.pose.orientation)))

    sub = probe.node.create_subscription(PoseStamped, 'pose_goal', on_goal, 1000)
    probe.clear()
    mock = start(
        'prs3_ros.mock_cnc',
        [
            '--config',
            str(CONFIG),
            '--pattern',
            'circle',
            '--rate-hz',
            str(RATE),
            '--amplitude-rad',
            str(A),
            '--period-s',
            str(PERIOD),
            '--duration-s',
            '3.0',
            '--approach-s',
            '0',  # the test has put the head at the start
            '--wait-for-subscriber',
            '2',
        ],  # the node and this probe
        domain,
        tmp_path / f'{mode}.log',
    )
    try:
        assert mock.wait(60) == 0, (tmp_path / f'{mode}.log').read_text()
        # everything the mock sent has been taken in (it sends for 3 s), and poses beyond it
        probe.wait_for(
            lambda: (
                goals
                and goals[-1][0] - goals[0][0] > 2.9e9
                and probe.poses
                and max(probe.poses) > goals[-1][0] + 100_000_000
            ),
            30.0,
            'all goals, and poses stamped after the last one',
        )
        _, _, poses, _ = probe.snapshot()
    finally:
        probe.node.destroy_subscription(sub)
        stop(mock)
    # The circle's origin from the goals themselves: each one's phase atan2(psi, theta) is
    # w (stamp - t0). Goals this probe missed (it may subscribe after the mock starts) do not
    # matter, and the median is indifferent to a late one.
    w = 2.0 * math.pi / PERIOD
    sent = np.array(sorted(g[0] for g in goals))
    first = sent[0]
    t0_s = np.median(
        [
            ((s - first) * 1e-9 - (math.atan2(p, q) % (2 * math.pi)) / w + PERIOD / 2) % PERIOD
            - PERIOD / 2
            for s, p, q in goals
        ]
    )
    t0 = first + int(round(t0_s * 1e9))
    t_end = sent[-1]
    # where the mock's own stream had a hole (the machine starved it), the error is the hole's:
    # poses from a hole's start to 0.2 s after its end do not count
    gap = np.diff(sent)
    holes = [(a, b + 200_000_000) for a, b, g in zip(sent[:-1], sent[1:], gap) if g > 3.0e9 / RATE]
    errors = []
    for stamp, msg in poses.items():
        t = (stamp - t0) * 1e-9
        if not 1.0 <= t <= (t_end - t0) * 1e-9 - 0.05:  # past the start from rest, not the end
            continue
        if any(a <= stamp <= b for a, b in holes):
            continue
        errors.append(math.dist(tilt(msg.pose.orientation), circle(t)))
    return np.array(errors), len(holes)


def test_the_mock_circle_is_followed_ten_times_closer_in_stream_than_in_point(node, tmp_path):
    _, probe, domain, _ = node
    point, holes_p = follow(probe, domain, tmp_path, 'point')
    stream, holes_s = follow(probe, domain, tmp_path, 'stream')
    assert len(point) > 200 and len(stream) > 200  # most of the 1.9 s window counted
    rms_p, rms_s = (float(np.sqrt(np.mean(e**2))) for e in (point, stream))
    assert rms_p > 0.01, rms_p  # point lags the 0.47 rad/s circle by ~50 ms
    assert 10.0 * rms_s < rms_p, (
        f'stream rms {rms_s:.2e} rad vs point {rms_p:.2e} rad '
        f'(holes in the mock stream: {holes_p}, {holes_s})'
    )
    diags = probe.snapshot()[3]
    values = [d[3] for d in diags if 'stream_rate_hz' in d[3]]
    assert any(float(v['stream_rate_hz']) > 0.5 * RATE for v in values)
