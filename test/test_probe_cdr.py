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

Every field the probe keeps, against ``deserialize_message`` of the same bytes: every alignment
the CDR layout has, exhaustively (frame ids of each length modulo 8, joint names of each length
modulo 4, multi-byte UTF-8, each array empty or not), and random messages beside. And what it
keeps after a ``clear()``: only what was stamped after it, however late the rest arrives; and a
closed probe leaves no reader behind.
"""

import itertools
import os
import threading
import time

from geometry_msgs.msg import PoseStamped
from hypothesis import given, settings
from hypothesis import strategies as st
import rclpy
from rclpy.context import Context
from rclpy.serialization import serialize_message
from ros_probe import domain_id, joint_state_from_cdr, pose_from_cdr, Probe, stamp_ns
from sensor_msgs.msg import JointState

names = st.text(alphabet='abcxyz_0123456789', max_size=11)
doubles = st.lists(st.floats(allow_nan=False, width=64), max_size=6)
stamps = st.tuples(st.integers(0, 2**31 - 1), st.integers(0, 999_999_999))


def test_every_cdr_alignment_of_a_joint_state_is_read_as_rclpy_reads_it():
    arrays = ([], [0.25], [1.5, -2.0, 3.0e-9])
    for frame_len, names_len, pos, vel, eff in itertools.product(
        range(9), range(5), arrays, arrays, arrays
    ):
        frame = 'f' * frame_len
        joint_names = ['n' * names_len, 'é' * names_len][: names_len % 3]
        msg = JointState(name=joint_names, position=pos, velocity=vel, effort=eff)
        msg.header.stamp.sec, msg.header.stamp.nanosec = 7, 123
        msg.header.frame_id = frame
        got = joint_state_from_cdr(serialize_message(msg))
        assert got == (7_000_000_123, tuple(pos), tuple(vel)), (frame_len, names_len)


def test_every_cdr_alignment_of_a_pose_is_read_as_rclpy_reads_it():
    for frame in ['', 'a', 'ab', 'abc', 'abcd', 'é', 'éé', 'abcdefg', 'abcdefgh']:
        msg = PoseStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = 3, 999_999_999
        msg.header.frame_id = frame
        p, q = msg.pose.position, msg.pose.orientation
        p.x, p.y, p.z, q.x, q.y, q.z, q.w = 0.1, -0.2, 0.3, 0.0, 0.6, 0.0, 0.8
        got = pose_from_cdr(serialize_message(msg))
        assert got == (3_999_999_999, (0.1, -0.2, 0.3), (0.0, 0.6, 0.0, 0.8)), frame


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


def test_clear_drops_what_was_stamped_before_it_and_keeps_what_comes_after():
    # a namespace of its own: no other run sharing the domain can publish on its topics
    probe = Probe(domain_id(93), namespace=f'probe_cdr_{os.getpid()}')
    try:

        def joint_state(stamp):
            msg = JointState(name=['a'], position=[0.1], velocity=[0.0])
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            return serialize_message(msg)

        def pose(stamp):
            msg = PoseStamped()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            msg.pose.orientation.w = 1.0
            return serialize_message(msg)

        before = time.time_ns() - 1_000_000
        probe._on_joints(joint_state(before))
        probe._on_pose(pose(before))
        assert len(probe.joints) == 1 and len(probe.poses) == 1
        probe.clear()
        after = time.time_ns() + 1_000_000
        for stamp in (before, after):  # a late arrival of the old, then the new
            probe._on_joints(joint_state(stamp))
            probe._on_offset(pose(stamp))
            probe._on_pose(pose(stamp))
        joints, offsets, poses, _ = probe.snapshot()
        assert [j[0] for j in joints] == [after]
        assert list(offsets) == [after] and list(poses) == [after]
        assert poses[after].pose.orientation.w == 1.0
    finally:
        probe.close()


def test_a_closed_probe_leaves_no_reader_on_the_topics_it_took():
    """
    Each close() takes its readers with it, while commands flow (one in three once stayed).

    A publisher at about 500 Hz, as the node's; after each probe's close() the publisher must
    count no reader: the old close() left the EventsExecutor's thread to remove the node's
    entities after the context had ended, which it then never did.
    """
    ns = f'probe_close_{os.getpid()}'
    context = Context()
    rclpy.init(context=context, domain_id=domain_id(94))
    node = rclpy.create_node('probe_close_publisher', namespace=ns, context=context)
    pub = node.create_publisher(JointState, 'joint_commands', 10)
    stop = threading.Event()

    def publish():
        msg = JointState(name=['a'], position=[0.1], velocity=[0.0])
        while not stop.is_set():
            msg.header.stamp = node.get_clock().now().to_msg()
            pub.publish(msg)
            time.sleep(0.002)

    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    try:
        for k in range(8):
            probe = Probe(domain_id(94), namespace=ns, poses=False)
            probe.wait_for(lambda: len(probe.joints) > 5, 20.0, 'commands')
            probe.clear()
            probe.wait_for(lambda: len(probe.joints) > 5, 20.0, 'commands after clear()')
            probe.close()
            end = time.monotonic() + 10.0
            while pub.get_subscription_count() and time.monotonic() < end:
                time.sleep(0.05)
            assert pub.get_subscription_count() == 0, f'close {k + 1} left its reader'
    finally:
        stop.set()
        thread.join()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
