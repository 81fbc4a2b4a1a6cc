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
The process tests' probe reads the node's 500 Hz topics as bytes: what it decodes is rclpy's.

Every field the probe keeps, against ``deserialize_message`` of the same bytes, for messages
with every alignment the CDR layout has (frame ids and joint names of each length modulo 8,
empty arrays, arrays of unequal length).
"""

from geometry_msgs.msg import PoseStamped
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import serialize_message
from ros_probe import joint_state_from_cdr, pose_from_cdr, stamp_ns
from sensor_msgs.msg import JointState

names = st.text(alphabet='abcxyz_0123456789', max_size=11)
doubles = st.lists(st.floats(allow_nan=False, width=64), max_size=6)
stamps = st.tuples(st.integers(0, 2**31 - 1), st.integers(0, 999_999_999))


@settings(max_examples=300, deadline=None)
@given(stamps, names, st.lists(names, max_size=4), doubles, doubles, doubles)
def test_a_joint_state_is_read_as_rclpy_reads_it(stamp, frame, joint_names, pos, vel, eff):
    msg = JointState(name=joint_names, position=pos, velocity=vel, effort=eff)
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
    msg.header.frame_id = frame
    got = joint_state_from_cdr(serialize_message(msg))
    assert got == (stamp_ns(msg.header.stamp), tuple(pos), tuple(vel))


@settings(max_examples=300, deadline=None)
@given(stamps, names, st.lists(st.floats(allow_nan=False, width=64), min_size=7, max_size=7))
def test_a_pose_is_read_as_rclpy_reads_it(stamp, frame, values):
    msg = PoseStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
    msg.header.frame_id = frame
    p, q = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z, q.x, q.y, q.z, q.w = values
    got = pose_from_cdr(serialize_message(msg))
    assert got == (stamp_ns(msg.header.stamp), tuple(values[:3]), tuple(values[3:]))
