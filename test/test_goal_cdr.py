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
Goals as the node's raw subscriptions hand them over: serialized bytes, decoded when taken.

The reference is rclpy's own ``serialize_message`` / ``deserialize_message`` (rmw_fastrtps'
type support): every field, bit for bit, for frames of every length (each alignment of the
doubles), any UTF-8, any double (NaN with its payload, infinities, -0.0); big-endian CDR built
by hand from the little-endian bytes; and data that is no PoseStamped refused with a reason.
"""

import math
import struct

from geometry_msgs.msg import PoseStamped
from hypothesis import example, given, settings, strategies as st
from node_harness import cycles, make_node
from prs3_ros import conversions as conv
import pytest
import rclpy
from rclpy.context import Context
from rclpy.serialization import deserialize_message, serialize_message


def fields(msg):
    """Every field of a PoseStamped, doubles as their bits (NaN compares by payload)."""
    h, p, q = msg.header, msg.pose.position, msg.pose.orientation
    doubles = (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
    return (h.stamp.sec, h.stamp.nanosec, h.frame_id, struct.pack('<7d', *doubles))


def decoded(data):
    """Return what the node reads from bytes, laid out as :func:`fields` (a flat tuple first)."""
    got = conv.pose_fields_from_cdr(data)
    assert len(got) == 10 and all(type(v) is float for v in got[3:])
    return (got[0], got[1], got[2], struct.pack('<7d', *got[3:]))


def message(sec, nanosec, frame, doubles):
    msg = PoseStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = sec, nanosec, frame
    p, q = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z, q.x, q.y, q.z, q.w = doubles
    return msg


def big_endian(data: bytes) -> bytes:
    """Return the same message in big-endian CDR: each field's bytes swapped, the layout kept."""
    sec, nanosec, size = struct.unpack_from('<iII', data, 4)
    end = 16 + size
    start = 4 + ((end - 4 + 7) & ~7)
    doubles = struct.unpack_from('<7d', data, start)
    out = bytearray(data)
    out[:2] = b'\x00\x00'
    struct.pack_into('>iII', out, 4, sec, nanosec, size)
    struct.pack_into('>7d', out, start, *doubles)
    return bytes(out)


DOUBLES = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=300, deadline=None)
@given(
    sec=st.integers(-(2**31), 2**31 - 1),
    nanosec=st.integers(0, 2**32 - 1),
    frame=st.text(max_size=40),
    doubles=st.tuples(*[DOUBLES] * 7),
)
@example(sec=0, nanosec=0, frame='', doubles=(0.0,) * 7)
@example(sec=1, nanosec=2, frame='prs3_base', doubles=(-0.0, math.inf, -math.inf) + (0.5,) * 4)
def test_decoded_as_rclpy_decodes_it_bit_for_bit(sec, nanosec, frame, doubles):
    msg = message(sec, nanosec, frame, doubles)
    data = serialize_message(msg)
    reference = fields(deserialize_message(data, PoseStamped))
    assert decoded(data) == reference
    assert decoded(big_endian(data)) == reference
    as_given = conv.pose_fields(msg)  # a goal handed over in process: the message's fields
    assert (*as_given[:3], struct.pack('<7d', *as_given[3:])) == fields(msg)
    # either way in, through the one dispatch the node and the bridge use: each as above
    of_msg = conv.pose_fields_of(msg)
    assert (*of_msg[:3], struct.pack('<7d', *of_msg[3:])) == fields(msg)
    of_bytes = conv.pose_fields_of(data)
    assert (*of_bytes[:3], struct.pack('<7d', *of_bytes[3:])) == reference


@pytest.mark.parametrize('length', range(0, 17))
def test_every_alignment_of_the_pose_after_the_frame(length, monkeypatch):
    """
    Frames of 0..16 bytes put the doubles after 0..7 bytes of padding (NaN payload kept).

    Plain CDR, either byte order, is read without rclpy (its deserializer, 20 times the cost,
    is what a goal of any other encoding costs): made to fail here, it is never called.
    """
    nan = struct.unpack('<d', struct.pack('<Q', 0x7FF8_0000_0000_1234))[0]
    msg = message(7, 8, 'f' * length, (1.5, -2.5, nan, 0.0, 0.0, 0.6, 0.8))
    data = serialize_message(msg)

    def refused(*args):
        raise AssertionError('plain CDR went to rclpy')

    monkeypatch.setattr('rclpy.serialization.deserialize_message', refused)
    assert decoded(data) == fields(msg)
    assert decoded(big_endian(data)) == fields(msg)


@pytest.mark.parametrize(
    'data',
    [
        b'',
        b'\x00\x01\x00\x00',  # the encapsulation alone
        b'\x00\x01\x00\x00' + b'\xff' * 20,  # a frame longer than the data
        # a frame whose length leaves no room for the pose
        b'\x00\x01\x00\x00' + struct.pack('<iII', 1, 2, 4) + b'abc\x00',
    ],
    ids=['empty', 'encapsulation', 'frame too long', 'truncated pose'],
)
def test_data_that_is_no_pose_stamped_is_refused_with_a_reason(data):
    with pytest.raises(conv.InvalidMessage, match=r'undecodable goal message \(\d+ bytes\)') as e:
        conv.pose_fields_from_cdr(data)
    assert e.value.limit == 'encoding'


def test_a_truncated_message_is_refused():
    data = serialize_message(message(1, 2, 'prs3_base', (0.0,) * 7))
    for cut in (len(data) - 1, len(data) - 8, 20):
        with pytest.raises(conv.InvalidMessage):
            conv.pose_fields_from_cdr(data[:cut])


def test_a_frame_without_its_nul_is_read_as_rclpy_reads_it():
    """Our reading requires the NUL; what lacks it is rclpy's to judge, and its answer is ours."""
    data = bytearray(serialize_message(message(1, 2, 'abc', (0.25,) * 7)))
    data[16 + 3] = ord('d')  # the NUL of 'abc'
    data = bytes(data)
    reference = deserialize_message(data, PoseStamped)
    assert decoded(data) == fields(reference)


@pytest.fixture
def node():
    context = Context()
    rclpy.init(context=context, args=['--ros-args', '--params-file', 'config/pm1.yaml'])
    node = make_node(context)
    yield node
    node.destroy_node()
    rclpy.shutdown(context=context)


def test_the_node_refuses_undecodable_bytes_and_takes_the_next_goal(node):
    """Bytes on pose_goal that are no PoseStamped: refused with the reason, nothing moves."""
    cycles(node, 5)
    before = node._last_out.state.position
    node._on_goal(b'\x00\x01\x00\x00\xff\xff')
    cycles(node)
    assert node.controller.goals_rejected == 1
    assert node._rejection.limit == 'encoding'
    assert 'undecodable goal message (6 bytes)' in node._rejection.reason
    assert node._last_out.state.position == before
    good = conv.pose_goal_msg(0.05, -0.02, node.controller.mechanism.home_z, frame_id='prs3_base')
    good.header.stamp = node.get_clock().now().to_msg()
    node._on_goal(serialize_message(good))
    cycles(node, 400)
    target = node.controller.mechanism.inverse_tuple(0.05, -0.02, node.controller.mechanism.home_z)
    assert node._last_out.state.position == pytest.approx(target, abs=1e-9)
    assert node.controller.goals_rejected == 1


@pytest.mark.parametrize('kind', [b'\x00\x02', b'\x00\x03', b'\x00\x06', b'\x00\x07', b'\x01\x01'])
def test_any_other_encapsulation_is_rclpys_to_read(kind):
    """Not plain CDR: what rclpy reads we read the same, what it refuses we refuse."""
    little = serialize_message(message(1, 2, 'abc', (1.5, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)))
    for body in (little, big_endian(little)):  # either byte order under the unknown kind
        data = bytes(kind) + body[2:]
        try:
            reference = fields(deserialize_message(data, PoseStamped))
        except Exception:  # noqa: B902 - rclpy's own error types
            with pytest.raises(conv.InvalidMessage, match='undecodable goal message'):
                conv.pose_fields_from_cdr(data)
        else:
            assert decoded(data) == reference


@pytest.mark.parametrize('frame', [b'base\x00junk', b'\x00base', b'a\x00'])
def test_a_nul_inside_the_frame_is_read_as_rclpy_reads_it(frame):
    """Read a frame as rclpy does: a C string, up to its first NUL (by leaving it to rclpy)."""
    data = bytearray(serialize_message(message(1, 2, 'x' * len(frame), (0.5,) * 7)))
    data[16:16 + len(frame)] = frame
    data = bytes(data)
    reference = fields(deserialize_message(data, PoseStamped))
    assert decoded(data) == reference
    assert '\x00' not in reference[2]
