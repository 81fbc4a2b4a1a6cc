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

"""Message conversions: tilt from the tool axis, quaternion checks, message builders."""

import math

from geometry_msgs.msg import PoseStamped
import numpy as np
from prs3_ros import conversions as conv
from prs3_ros.kinematics import pm1, rotation
from prs3_ros.trajectory import SliderState
import pytest
from sensor_msgs.msg import JointState


@pytest.mark.parametrize('psi,theta,phi', [(0.3, -0.2, 0.1), (-0.7, 0.9, -1.2), (0.0, 0.0, 2.0)])
def test_tilt_from_tool_axis_ignores_phi(psi, theta, phi):
    q = conv.quaternion_from_angles(psi, theta, phi)
    np.testing.assert_allclose(
        q, conv.quaternion_from_matrix(rotation(psi, theta, phi)), atol=1e-15
    )
    assert conv.tilt_from_quaternion(*q) == pytest.approx((psi, theta), abs=1e-14)


def test_slightly_non_unit_quaternion_is_normalised_far_one_refused():
    q = np.array(conv.quaternion_from_angles(0.2, 0.1, 0.0))
    assert conv.tilt_from_quaternion(*(q * 1.005)) == pytest.approx((0.2, 0.1), abs=1e-14)
    # the 1 % tolerance, on both sides
    for factor in (0.991, 1.009):
        assert conv.tilt_from_quaternion(*(q * factor)) == pytest.approx((0.2, 0.1), abs=1e-14)
    for factor in (0.989, 1.011):
        with pytest.raises(conv.InvalidMessage) as err:
            conv.tilt_from_quaternion(*(q * factor))
        assert err.value.limit == 'quaternion'
    for bad, limit in [
        (q * 0.0, 'quaternion'),
        (q * 2.0, 'quaternion'),
        ((math.nan, 0, 0, 1), 'non_finite'),
        ((1.0, 0.0, 0.0, 0.0), 'tilt'),
    ]:
        with pytest.raises(conv.InvalidMessage) as err:
            conv.tilt_from_quaternion(*bad)
        assert err.value.limit == limit


def test_goal_from_pose_checks_frame_and_numbers():
    msg = conv.pose_goal_msg(0.1, -0.2, 0.3, frame_id='prs3_base', mechanism=pm1())
    assert msg.pose.position.x != 0.0  # the true pose carries the parasitic x
    assert conv.goal_from_pose(msg, base_frame='prs3_base') == pytest.approx(
        (0.1, -0.2, 0.3), abs=1e-14
    )
    with pytest.raises(conv.InvalidMessage, match='frame'):
        conv.goal_from_pose(msg, base_frame='other')
    empty = PoseStamped()
    empty.pose.orientation.w = 1.0
    with pytest.raises(conv.InvalidMessage, match='frame'):
        conv.goal_from_pose(empty, base_frame='prs3_base')
    msg.pose.position.z = math.inf
    with pytest.raises(conv.InvalidMessage) as err:
        conv.goal_from_pose(msg, base_frame='prs3_base')
    assert err.value.limit == 'non_finite'


def test_builders_and_joint_state_reordering():
    state = SliderState((0.1, 0.2, 0.3), (0.01, 0.02, 0.03), (0.0, 0.0, 0.0))
    js = conv.joint_state_msg(['a', 'b', 'c'], state, stamp=None or PoseStamped().header.stamp)
    assert list(js.position) == [0.1, 0.2, 0.3] and list(js.velocity) == [0.01, 0.02, 0.03]
    measured = JointState(name=['c', 'a', 'b'], position=[3.0, 1.0, 2.0])
    assert conv.positions_from_joint_state(measured, ['a', 'b', 'c']) == (1.0, 2.0, 3.0)
    traj = conv.joint_trajectory_msg(
        ['a', 'b', 'c'], [(0.01, state), (1.5, state)], stamp=js.header.stamp
    )
    assert [(p.time_from_start.sec, p.time_from_start.nanosec) for p in traj.points] == [
        (0, 10_000_000),
        (1, 500_000_000),
    ]
    off = conv.offset_msg(0.001, -0.002, 0.3, frame_id='f', stamp=js.header.stamp)
    assert 2 * math.atan2(off.pose.orientation.z, off.pose.orientation.w) == pytest.approx(0.3)
    assert off.pose.position.z == 0.0


def test_joint_states_that_cannot_be_trusted_are_refused_with_the_reason():
    names = ['a', 'b', 'c']
    parse = conv.positions_from_joint_state
    assert parse(JointState(name=['x', 'y'], position=[1.0, 2.0]), names) is None  # not ours
    same_twice = JointState(name=['a', 'b', 'c', 'a'], position=[1.0, 2.0, 3.0, 1.0])
    assert parse(same_twice, names) == (1.0, 2.0, 3.0)
    cases = [
        (JointState(name=['a', 'b', 'c', 'a'], position=[1.0, 2.0, 3.0, 1.5]), 'twice'),
        (JointState(name=['a', 'b'], position=[1.0, 2.0]), 'lacks c'),
        (JointState(name=['a', 'b', 'c'], position=[1.0, 2.0]), '2 positions'),
        (JointState(name=['a', 'b', 'c'], position=[1.0, math.nan, 3.0]), 'non-finite'),
    ]
    for msg, reason in cases:
        with pytest.raises(conv.InvalidMessage) as err:
            parse(msg, names)
        assert reason in str(err.value)
