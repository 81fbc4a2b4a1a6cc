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
Every conversion at its edges: each branch, each refusal word for word, each field it fills.

Rotations against scipy's, messages against the numbers the test put in, the status copy
against the :class:`~prs3_ros.status.Status` given, descriptors against the schema entry.
"""

import math
import struct

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from hypothesis import given, settings, strategies as st
import numpy as np
from prs3_ros import conversions as conv
from prs3_ros.datatypes import SliderState
from prs3_ros.kinematics import pm1, pm2, rotation
from prs3_ros.markers import head_geometry
from prs3_ros.parameters import ParamSpec
from prs3_ros.status import Status
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import Marker


def same_rotation(q, reference):
    """Return how far apart two quaternions are as rotations (q and -q are one)."""
    q, reference = np.asarray(q), np.asarray(reference)
    return min(np.abs(q - reference).max(), np.abs(q + reference).max())


# ---------------------------------------------------------------- rotations
@pytest.mark.parametrize(
    'axis, angle',
    [
        ((1e-8, 0.0, 1.0), math.pi),  # m22 the largest, m00 above m11: only m22's branch is exact
        ((0.0, 1e-8, 1.0), math.pi),
        ((1.0, 1e-8, 0.0), math.pi),
        ((0.0, 0.0, 1.0), 0.3),  # trace > 0
        ((1.0, 0.0, 0.0), 3.0),  # m00 the largest
        ((0.0, 1.0, 0.0), 3.0),  # m11
        ((0.0, 0.0, 1.0), 3.0),  # m22
        ((1.0, 0.2, -0.1), 2.9),
        ((0.1, -1.0, 0.3), 2.95),
        ((-0.2, 0.1, 1.0), 3.1),
        ((1.0, 1.0, 1.0), math.pi),
    ],
)
def test_quaternion_of_a_matrix_in_each_branch_is_scipys(axis, angle):
    rot = Rotation.from_rotvec(np.asarray(axis) / np.linalg.norm(axis) * angle)
    q = conv.quaternion_from_matrix(rot.as_matrix())
    assert same_rotation(q, rot.as_quat()) < 1e-14
    assert math.isclose(sum(v * v for v in q), 1.0, abs_tol=1e-14)


@pytest.mark.parametrize('psi, theta, phi', [(0.3, -0.2, 0.1), (-1.2, 0.9, 2.5), (0.0, 0.0, 0.0)])
def test_quaternion_of_the_angles_is_ry_rx_rz(psi, theta, phi):
    reference = Rotation.from_euler('YXZ', [theta, psi, phi]).as_quat()
    assert same_rotation(conv.quaternion_from_angles(psi, theta, phi), reference) < 1e-15
    assert np.allclose(
        Rotation.from_quat(conv.quaternion_from_angles(psi, theta, phi)).as_matrix(),
        rotation(psi, theta, phi),
        atol=1e-15,
    )


def test_refused_quaternions_say_what_is_wrong():
    cases = [
        ((math.nan, 0.0, 0.0, 1.0), 'non_finite', 'non-finite quaternion (nan, 0, 0, 1)'),
        ((0.0, math.inf, 0.0, 1.0), 'non_finite', 'non-finite quaternion (0, inf, 0, 1)'),
        ((0.0, 0.0, -math.inf, 1.0), 'non_finite', 'non-finite quaternion (0, 0, -inf, 1)'),
        ((0.0, 0.0, 0.0, math.nan), 'non_finite', 'non-finite quaternion (0, 0, 0, nan)'),
        (
            (0.0, 0.0, 0.0, 1.5),
            'quaternion',
            'quaternion norm 1.5 is not close to 1 (tolerance 0.01)',
        ),
        (
            (0.0, 0.0, 0.0, 0.0),
            'quaternion',
            'quaternion norm 0 is not close to 1 (tolerance 0.01)',
        ),
    ]
    for q, limit, message in cases:
        with pytest.raises(conv.InvalidMessage) as err:
            conv.tilt_from_quaternion(*q)
        assert (err.value.limit, str(err.value)) == (limit, message)
    # the tool axis at 90 degrees from the vertical or beyond is the kinematics' refusal
    from prs3_ros.kinematics import tilt_from_axis, WorkspaceError

    for angle in (1.6, 2.0, 3.0):
        q = Rotation.from_rotvec([angle, 0.0, 0.0]).as_quat()
        with pytest.raises(conv.InvalidMessage) as err:
            conv.tilt_from_quaternion(*q)
        with pytest.raises(WorkspaceError) as expected:
            tilt_from_axis(Rotation.from_quat(q).as_matrix()[:, 2])
        assert (err.value.limit, str(err.value)) == ('tilt', str(expected.value))


def test_the_tilt_is_the_tool_axis_of_the_normalised_quaternion():
    for psi, theta in ((0.2, -0.1), (-0.45, 0.3), (0.0, 0.7)):
        q = np.asarray(Rotation.from_euler('YXZ', [theta, psi, 0.9]).as_quat()) * 1.008
        assert conv.tilt_from_quaternion(*q) == pytest.approx((psi, theta), abs=1e-14)


# ---------------------------------------------------------------- goals
def goal(frame='prs3_base', position=(0.001, -0.002, 0.3), tilt=(0.1, -0.2)):
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = position
    q = Rotation.from_euler('YXZ', [tilt[1], tilt[0], 0.4]).as_quat()
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in q)
    return msg


def test_a_pose_goal_is_its_tilt_and_height_and_must_be_finite_everywhere():
    assert conv.goal_from_pose(goal(), base_frame='prs3_base') == pytest.approx(
        (0.1, -0.2, 0.3), abs=1e-14
    )
    for i, name in enumerate('xyz'):
        position = [0.001, -0.002, 0.3]
        position[i] = math.nan
        with pytest.raises(conv.InvalidMessage) as err:
            conv.goal_from_pose(goal(position=tuple(position)), base_frame='prs3_base')
        assert err.value.limit == 'non_finite', name
        shown = ', '.join(f'{v:.6g}' for v in position)
        assert str(err.value) == f'non-finite goal position ({shown})'
    with pytest.raises(conv.InvalidMessage) as err:
        conv.goal_from_pose(goal(frame='tool0'), base_frame='prs3_base')
    assert (err.value.limit, str(err.value)) == (
        'frame',
        "goal frame 'tool0' is not the base frame 'prs3_base'",
    )


def test_a_tool_goal_is_its_tip_and_tilt_in_the_machine_frame():
    tip, psi, theta = conv.tool_goal_from_pose(goal(frame='m'), machine_frame='m')
    assert tip == (0.001, -0.002, 0.3) and (psi, theta) == pytest.approx((0.1, -0.2), abs=1e-14)
    with pytest.raises(conv.InvalidMessage) as err:
        conv.tool_goal_from_pose(goal(frame='prs3_base'), machine_frame='m')
    assert str(err.value) == "tool goal frame 'prs3_base' is not the machine frame 'm'"
    with pytest.raises(conv.InvalidMessage) as err:
        conv.tool_goal_from_pose(goal(frame='m', position=(math.inf, 0, 0.3)), machine_frame='m')
    assert str(err.value) == 'non-finite tool tip (inf, 0, 0.3)'


def test_a_pose_goal_message_is_the_pose_and_with_a_head_its_true_pose():
    msg = conv.pose_goal_msg(0.2, -0.1, 0.31)
    assert msg.header.frame_id == 'prs3_base'
    p, o = msg.pose.position, msg.pose.orientation
    assert (p.x, p.y, p.z) == (0.0, 0.0, 0.31)
    reference = Rotation.from_euler('YX', [-0.1, 0.2]).as_quat()
    assert same_rotation((o.x, o.y, o.z, o.w), reference) < 1e-15
    from conftest import skewed_mechanism

    for mech in (pm1(), pm2(), skewed_mechanism()):  # the general head's depends on z
        x, y, phi = mech.parasitic(0.2, -0.1, 0.31)
        msg = conv.pose_goal_msg(0.2, -0.1, 0.31, frame_id='f', mechanism=mech)
        p, o = msg.pose.position, msg.pose.orientation
        assert (p.x, p.y, p.z) == (x, y, 0.31) and msg.header.frame_id == 'f'
        reference = Rotation.from_euler('YXZ', [-0.1, 0.2, phi]).as_quat()
        assert same_rotation((o.x, o.y, o.z, o.w), reference) < 1e-15
    assert skewed_mechanism().parasitic(0.2, -0.1, 0.31) != skewed_mechanism().parasitic(
        0.2, -0.1, 0.25
    )
    # stamped, and filled in place
    stamp = PoseStamped().header.stamp
    stamp.sec, stamp.nanosec = 8, 9
    out = PoseStamped()
    msg = conv.pose_goal_msg(0.1, 0.0, 0.3, stamp=stamp, out=out)
    assert msg is out and (msg.header.stamp.sec, msg.header.stamp.nanosec) == (8, 9)
    assert msg.pose.position.z == 0.3


def test_pose_and_offset_messages_fill_what_they_are_given():
    out = PoseStamped()
    out.header.stamp.sec = 7
    msg = conv.pose_msg((1, 2, 3), (0.0, 0.0, 0.0, 1.0), frame_id='a', out=out)
    assert msg is out and out.header.stamp.sec == 7  # no stamp given: kept
    assert (msg.pose.position.x, msg.pose.position.y, msg.pose.position.z) == (1.0, 2.0, 3.0)
    stamp = PoseStamped().header.stamp
    stamp.sec, stamp.nanosec = 5, 6
    off = conv.offset_msg(0.001, -0.002, -0.3, frame_id='b', stamp=stamp, out=out)
    assert off is out
    o = off.pose.orientation
    assert (off.pose.position.x, off.pose.position.y, off.pose.position.z) == (0.001, -0.002, 0.0)
    assert (o.x, o.y, o.z, o.w) == (0.0, 0.0, math.sin(-0.15), math.cos(-0.15))
    assert (off.header.frame_id, off.header.stamp.sec, off.header.stamp.nanosec) == ('b', 5, 6)


# ---------------------------------------------------------------- joints
def test_measured_joints_refusals_word_for_word():
    names = ['a', 'b', 'c']
    parse = conv.positions_from_joint_state
    cases = [
        (
            JointState(name=['a', 'b', 'c'], position=[1.0, 2.0]),
            'joint_states',
            'joint_states names 3 joints but has 2 positions',
        ),
        (
            JointState(name=['a', 'b', 'a'], position=[1.0, 2.0, 1.5]),
            'joint_states',
            "joint_states lists 'a' twice with different positions (1 and 1.5 m)",
        ),
        (JointState(name=['b'], position=[2.0]), 'joint_states', 'joint_states lacks a, c'),
        (
            JointState(name=['c', 'a', 'b'], position=[3.0, math.inf, 2.0]),
            'non_finite',
            'non-finite measured position (inf, 2.0, 3.0)',
        ),
    ]
    for msg, limit, message in cases:
        with pytest.raises(conv.InvalidMessage) as err:
            parse(msg, names)
        assert (err.value.limit, str(err.value)) == (limit, message)
    # joints of others are skipped, even past the end of the positions
    mixed = JointState(name=['x', 'c', 'a', 'b', 'y'], position=[9.0, 3.0, 1.0, 2.0])
    assert parse(mixed, names) == (1.0, 2.0, 3.0)
    assert parse(JointState(name=['x'], position=[]), names) is None


def test_joint_state_and_array_messages_are_filled_in_place():
    state = SliderState((0.1, 0.2, 0.3), (0.01, -0.02, 0.03), (1.0, 2.0, 3.0))
    stamp = PoseStamped().header.stamp
    stamp.sec = 3
    msg = conv.joint_state_msg(['a', 'b', 'c'], state, stamp=stamp)
    assert (list(msg.name), list(msg.position), list(msg.velocity)) == (
        ['a', 'b', 'c'],
        [0.1, 0.2, 0.3],
        [0.01, -0.02, 0.03],
    )
    assert msg.header.stamp.sec == 3
    names = msg.name
    again = conv.joint_state_msg(['a', 'b', 'c'], state, stamp=stamp, out=msg)
    assert again is msg and msg.name is names  # the same names are not set again
    conv.joint_state_msg(['x', 'y', 'z'], state, stamp=stamp, out=msg)
    assert list(msg.name) == ['x', 'y', 'z']
    array = conv.float64_array_msg(['a', 'b', 'c'], [1, 2, 3])
    dim = array.layout.dim[0]
    assert (dim.label, dim.size, dim.stride, list(array.data)) == ('joints', 3, 3, [1.0, 2.0, 3.0])
    out = Float64MultiArray()
    assert conv.float64_array_msg(['a', 'b'], [4.0, 5.0], out) is out
    assert list(out.data) == [4.0, 5.0] and out.layout.dim[0].size == 2


def test_a_joint_trajectory_carries_every_state_at_its_time():
    states = [
        SliderState((0.1 * k, 0.2, 0.3), (0.01 * k, 0.0, -0.01), (0.5 * k, 0.0, 0.1))
        for k in range(1, 5)
    ]
    times = [0.01, 1.0, 1.9999999999, 2.5000000004]
    stamp = PoseStamped().header.stamp
    stamp.sec = 11
    msg = conv.joint_trajectory_msg(['a', 'b', 'c'], list(zip(times, states)), stamp=stamp)
    assert msg.header.stamp.sec == 11 and list(msg.joint_names) == ['a', 'b', 'c']
    assert [(p.time_from_start.sec, p.time_from_start.nanosec) for p in msg.points] == [
        (0, 10_000_000),
        (1, 0),
        (1, 999_999_999),  # rounded up to a full second it would not be a valid Duration
        (2, 500_000_000),
    ]
    for point, state in zip(msg.points, states):
        assert tuple(point.positions) == state.position
        assert tuple(point.velocities) == state.velocity
        assert tuple(point.accelerations) == state.acceleration


# ---------------------------------------------------------------- per-cycle messages
class Out:
    """A cycle output with numbers of the test's choice."""

    def __init__(self, tip=None):
        self.state = SliderState((0.11, 0.12, 0.13), (0.01, 0.02, -0.03), (0.0,) * 3)
        self.psi, self.theta, self.z = 0.1, -0.2, 0.33
        self.x, self.y, self.phi = 1e-4, -2e-4, 3e-3
        if tip is not None:
            self.tip = tip


def test_every_cycle_message_gets_the_outputs_numbers_and_one_stamp():
    msgs = conv.CycleMessages(['a', 'b', 'c'], base_frame='base', machine_frame='machine')
    assert list(msgs.joints.name) == ['a', 'b', 'c']
    assert msgs.joints.header.frame_id == msgs.offset.header.frame_id == 'base'
    assert msgs.pose.header.frame_id == 'base' and msgs.tcp.header.frame_id == 'machine'
    assert msgs.raw  # rmw_fastrtps' CDR: every message goes out as bytes
    # before any cycle: everything zero, the rotations the identity
    for m in (msgs.joints, msgs.offset, msgs.pose, msgs.tcp):
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (0, 0)
    assert list(msgs.joints.position) == list(msgs.joints.velocity) == [0.0] * 3
    for m in (msgs.offset, msgs.pose, msgs.tcp):
        p, q = m.pose.position, m.pose.orientation
        assert (p.x, p.y, p.z, q.x, q.y, q.z, q.w) == (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    assert list(msgs.commands.data) == [0.0] * 3
    msgs.fill(Out(), 12_345_678_901_234)
    for m in (msgs.joints, msgs.offset, msgs.pose):
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (12_345, 678_901_234)
    assert list(msgs.joints.position) == [0.11, 0.12, 0.13]
    assert list(msgs.joints.velocity) == [0.01, 0.02, -0.03]
    off = msgs.offset.pose
    assert (off.position.x, off.position.y, off.position.z) == (1e-4, -2e-4, 0.0)
    assert (off.orientation.x, off.orientation.y) == (0.0, 0.0)
    assert (off.orientation.z, off.orientation.w) == (math.sin(1.5e-3), math.cos(1.5e-3))
    pose = msgs.pose.pose
    assert (pose.position.x, pose.position.y, pose.position.z) == (1e-4, -2e-4, 0.33)
    q = (pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w)
    assert same_rotation(q, Rotation.from_euler('YXZ', [-0.2, 0.1, 3e-3]).as_quat()) < 1e-15
    assert list(msgs.commands.data) == [0.0, 0.0, 0.0]  # not asked for
    assert (msgs.tcp.pose.position.x, msgs.tcp.pose.position.z) == (0.0, 0.0)  # no tip
    msgs.fill(Out(tip=(0.5, -0.6, 0.7)), 1, commands=True)
    assert list(msgs.commands.data) == [0.11, 0.12, 0.13]
    tcp = msgs.tcp.pose
    assert (tcp.position.x, tcp.position.y, tcp.position.z) == (0.5, -0.6, 0.7)
    assert (tcp.orientation.x, tcp.orientation.w) == (pose.orientation.x, pose.orientation.w)
    for m in (msgs.joints, msgs.tcp):
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (0, 1)
    assert msgs.tcp.header.frame_id == 'machine'


# no NUL (rclpy reads strings as C strings: such a message falls back, the test below) and
# no lone surrogate (no UTF-8 for it)
TEXT = st.characters(blacklist_categories=('Cs',), blacklist_characters='\x00')
NAMES = st.lists(st.text(TEXT, max_size=12), min_size=1, max_size=6)
FRAMES = st.text(TEXT, max_size=30)
ANY_DOUBLE = st.floats(allow_nan=True, allow_infinity=True, width=64)
SEC, NANOSEC = st.integers(-(2**31), 2**31 - 1), st.integers(0, 2**32 - 1)


def joint_fields(msg: JointState):
    """Every field of a JointState, doubles as their bits (NaN compares by payload)."""
    h = msg.header
    bits = [struct.pack(f'<{len(v)}d', *v) for v in (msg.position, msg.velocity, msg.effort)]
    return (h.stamp.sec, h.stamp.nanosec, h.frame_id, list(msg.name), *bits)


def pose_fields(msg: PoseStamped):
    h, p, q = msg.header, msg.pose.position, msg.pose.orientation
    doubles = struct.pack('<7d', p.x, p.y, p.z, q.x, q.y, q.z, q.w)
    return (h.stamp.sec, h.stamp.nanosec, h.frame_id, doubles)


def same_message(got: bytes, reference, fields) -> bool:
    """
    Tell whether bytes are rclpy's serialization of ``reference``: as long, and decoding to it.

    Not bit for bit: rclpy leaves the alignment padding uninitialised, so two serializations
    of one message differ there.
    """
    expected = serialize_message(reference)
    decoded = deserialize_message(got, type(reference))
    return len(got) == len(expected) and fields(decoded) == fields(reference)


@settings(max_examples=150, deadline=None)
@given(names=NAMES, frame=FRAMES, data=st.data())
def test_a_joint_state_image_writes_the_bytes_rclpy_serializes(names, frame, data):
    """Every name list and frame (each alignment), any doubles, repeated writes on one image."""
    msgs = conv.CycleMessages(names, base_frame=frame, machine_frame='m')
    n = len(names)
    for _ in range(3):
        sec, nanosec = data.draw(SEC), data.draw(NANOSEC)
        values = data.draw(st.lists(ANY_DOUBLE, min_size=2 * n, max_size=2 * n))
        got = msgs._joints.write((sec, nanosec, *values))
        assert type(got) is bytes
        reference = JointState(name=list(names), position=values[:n], velocity=values[n:])
        reference.header.frame_id = frame
        reference.header.stamp.sec, reference.header.stamp.nanosec = sec, nanosec
        assert same_message(got, reference, joint_fields)


@settings(max_examples=150, deadline=None)
@given(frame=FRAMES, sec=SEC, nanosec=NANOSEC, doubles=st.tuples(*[ANY_DOUBLE] * 7))
def test_a_pose_image_writes_the_bytes_rclpy_serializes(frame, sec, nanosec, doubles):
    msgs = conv.CycleMessages(['a'], base_frame=frame, machine_frame=frame)
    msg = PoseStamped()
    msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec = frame, sec, nanosec
    p, q = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z, q.x, q.y, q.z, q.w = doubles
    for image in (msgs._offset, msgs._pose, msgs._tcp):
        assert same_message(image.write((sec, nanosec, *doubles)), msg, pose_fields)


def test_a_command_array_image_writes_the_bytes_rclpy_serializes():
    msgs = conv.CycleMessages(['a', 'b', 'c'], base_frame='b', machine_frame='m')
    msgs.fill(Out(), 5, commands=True)
    reference = conv.float64_array_msg(['a', 'b', 'c'], [0.11, 0.12, 0.13])
    expected = serialize_message(reference)
    assert len(msgs.commands_out) == len(expected)
    assert deserialize_message(msgs.commands_out, Float64MultiArray) == reference


def test_a_message_that_cannot_be_imaged_is_published_as_a_message():
    """A layout the image cannot account for falls back to the message, filled in place."""

    def place_twice(msg, values):  # one value in two places: not found once
        msg.header.stamp.sec, msg.header.stamp.nanosec = values[0], values[1]
        msg.pose.position.x = msg.pose.position.y = values[2]

    def place_reversed(msg, values):  # values not in serialized order
        msg.header.stamp.sec, msg.header.stamp.nanosec = values[0], values[1]
        msg.pose.position.y, msg.pose.position.x = values[2], values[3]

    def place_lossy(msg, values):  # a value changed on the way: the check finds it
        msg.header.stamp.sec, msg.header.stamp.nanosec = values[0], values[1]
        msg.pose.position.x = values[2] if values[2] > 1e299 else 0.0
        msg.pose.position.y = 1.0  # and the image cannot know (nothing of it in values)

    for place, count, why, x in (
        (place_twice, 1, r'^value 2 is not found once in the serialization$', 0.5),
        (place_reversed, 2, r'^the values are not in serialized order$', 0.25),
        (place_lossy, 1, r'^the image does not serialize as rclpy does$', 0.0),
    ):
        with pytest.raises(ValueError, match=why):
            conv.CdrImage(PoseStamped(), place, count)
        image = conv.message_image(PoseStamped(), place, count)
        assert isinstance(image, conv.MessageImage)
        out = image.write((3, 4, 0.5, 0.25)[: 2 + count])
        assert isinstance(out, PoseStamped)
        assert (out.header.stamp.sec, out.header.stamp.nanosec, out.pose.position.x) == (3, 4, x)
        assert image.write((5, 6, 0.5, 0.25)[: 2 + count]) is out  # the one message, reused
    assert isinstance(conv.message_image(PoseStamped(), conv._place_pose, 7), conv.CdrImage)
    assert len(conv.message_image(PoseStamped(), conv._place_pose, 7)._runs) == 2  # stamp, pose
    nul = conv.CycleMessages(['a\x00b'], base_frame='b', machine_frame='m')  # decodes as 'a'
    assert not nul.raw and isinstance(nul._joints, conv.MessageImage)
    nul.fill(Out(), 7)
    assert list(nul.joints_out.name) == ['a\x00b'] and nul.joints_out.position[0] == 0.11


def test_an_image_writes_each_run_of_adjacent_numbers_with_one_struct():
    """JointState: the stamp, the positions, the velocities; the array: its data."""
    msgs = conv.CycleMessages(['a', 'bb', 'ccc'], base_frame='base', machine_frame='m')
    runs = [(offset, a, b) for _, offset, a, b in msgs._joints._runs]
    assert [(a, b) for _, a, b in runs] == [(0, 2), (2, 5), (5, 8)]
    assert runs[0][0] == 4  # after the encapsulation
    # three doubles, then the next sequence's length (and the doubles' alignment)
    assert runs[2][0] - (runs[1][0] + 3 * 8) in (4, 8)
    assert [(a, b) for _, _, a, b in msgs._commands._runs] == [(0, 3)]


def test_an_encapsulation_the_image_does_not_know_is_refused(monkeypatch):
    """A serialization that is no plain CDR (XCDR2, 0x0007 here): the message is published."""
    from rclpy import serialization

    real = serialization.serialize_message
    monkeypatch.setattr(
        serialization, 'serialize_message', lambda msg: b'\x00\x07' + real(msg)[2:]
    )
    with pytest.raises(ValueError, match=r"^unknown CDR encapsulation b'\\x00\\x07'$"):
        conv.CdrImage(PoseStamped(), conv._place_pose, 7)
    assert isinstance(conv.message_image(PoseStamped(), conv._place_pose, 7), conv.MessageImage)


def test_set_stamp_splits_nanoseconds():
    stamp = PoseStamped().header.stamp
    conv.set_stamp(stamp, 3_000_000_007)
    assert (stamp.sec, stamp.nanosec) == (3, 7)
    conv.set_stamp(stamp, 999_999_999)
    assert (stamp.sec, stamp.nanosec) == (0, 999_999_999)


# ---------------------------------------------------------------- /diagnostics
def test_a_status_is_copied_into_its_diagnostic_status_reusing_each_key():
    diag = conv.DiagnosticsMessage('/h/prs3_kinematics: spindle head', '/h/prs3_kinematics')
    status = diag.msg.status[0]
    assert (status.name, status.hardware_id) == (
        '/h/prs3_kinematics: spindle head',
        '/h/prs3_kinematics',
    )
    for level, expected in (
        (0, DiagnosticStatus.OK),
        (1, DiagnosticStatus.WARN),
        (2, DiagnosticStatus.ERROR),
    ):
        msg = diag.fill(Status(level, f'm{level}', {'a': '1', 'b': '2'}), 5_000_000_001)
        assert msg is diag.msg and msg.status[0].level == expected
        assert msg.status[0].message == f'm{level}'
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (5, 1)
    first = {kv.key: kv for kv in status.values}
    diag.fill(Status(0, 'x', {'b': '3', 'c': '4'}), 0)
    assert [(kv.key, kv.value) for kv in status.values] == [('b', '3'), ('c', '4')]
    assert status.values[0] is first['b']  # the same KeyValue, rewritten
    diag.fill(Status(0, 'x', {'a': '9'}), 0)
    assert status.values[0] is first['a'] and status.values[0].value == '9'


def test_a_parameter_descriptor_says_the_range_and_the_constraints():
    d = conv.parameter_descriptor(ParamSpec(1.5, 'a rate [Hz]', (0.5, 2.5)))
    assert (d.description, d.read_only, d.additional_constraints) == ('a rate [Hz]', False, '')
    (r,) = d.floating_point_range
    assert (r.from_value, r.to_value, r.step) == (0.5, 2.5, 0.0) and not d.integer_range
    d = conv.parameter_descriptor(ParamSpec(3, 'a priority', (1, 99), read_only=True))
    (r,) = d.integer_range
    assert (r.from_value, r.to_value, r.step, d.read_only) == (1, 99, 1, True)
    assert not d.floating_point_range
    d = conv.parameter_descriptor(ParamSpec([0.1, 0.2], 'stroke', (-10.0, 10.0), 2))
    assert d.additional_constraints == 'each value in [-10, 10]; 2 values'
    assert not d.floating_point_range and not d.integer_range
    d = conv.parameter_descriptor(ParamSpec('a', 'mode', choices=('a', 'b', 'c')))
    assert d.additional_constraints == 'one of: a, b, c'
    d = conv.parameter_descriptor(ParamSpec(['x'], 'names'))
    assert d.additional_constraints == '' and not d.floating_point_range


# ---------------------------------------------------------------- markers
def test_markers_are_added_upright_arrows_sized_and_the_base_closed():
    mech = pm1()
    d = mech.inverse(0.1, 0.05, mech.home_z)
    res = mech.forward_solve(d, (0.1, 0.05, mech.home_z))
    g = head_geometry(mech, d, (res.psi, res.theta, res.z, res.x, res.y, res.phi))
    stamp = Marker().header.stamp
    stamp.sec = 4
    msg = conv.marker_array_msg(g, frame_id='base', stamp=stamp)
    by_ns = {m.ns: m for m in msg.markers}
    assert [m.id for m in msg.markers] == list(range(8))
    for m in msg.markers:
        assert m.action == Marker.ADD and m.header.stamp.sec == 4
        assert (m.pose.orientation.x, m.pose.orientation.w) == (0.0, 1.0)
    for ns in ('tool', 'parasitic_offset'):
        m = by_ns[ns]
        assert m.type == Marker.ARROW
        assert (m.scale.y, m.scale.z) == (2.0 * m.scale.x, 3.0 * m.scale.x)
    rails = by_ns['rails']
    assert rails.scale.x == rails.scale.y == rails.scale.z > 0.0
    base = [(p.x, p.y, p.z) for p in by_ns['base'].points]
    assert len(base) == 4 and base[0] == base[-1]
    assert np.allclose(base[:3], g.rail_origins)
    assert np.allclose([[p.x, p.y, p.z] for p in by_ns['rails'].points], g.rails.reshape(-1, 3))
    arrow = by_ns['parasitic_offset'].points
    shown = conv.marker_array_msg(g, frame_id='base', stamp=stamp, offset_scale=3.0)
    end = {m.ns: m for m in shown.markers}['parasitic_offset'].points[1]
    assert (end.x - arrow[0].x) == pytest.approx(3.0 * (g.centre[0] - g.offset[0][0]), abs=1e-15)
    assert (arrow[1].x - arrow[0].x) == pytest.approx(10.0 * g.centre[0], abs=1e-15)
