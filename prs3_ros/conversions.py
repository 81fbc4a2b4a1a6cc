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
The one place that turns ROS messages into plain values and back.

Goals and measured states in, every cycle's commands and poses out (:class:`CycleMessages`, built
once as serialized bytes whose numbers each cycle rewrites), statuses into ``/diagnostics``
(:class:`DiagnosticsMessage`), the parameter schema into ROS parameter descriptors, markers and
trajectories.

Pose goals: the tilt ``(psi, theta)`` comes from the tool axis, the third column of the orientation
``T = Ry(theta) Rx(psi) Rz(phi)``, which is ``(sin(theta) cos(psi), -sin(psi), cos(theta)
cos(psi))`` whatever phi is; the height from ``position.z``. ``position.x``, ``position.y`` and the
rotation about the tool axis are *outputs* of a 3-PRS head (its parasitic motion), so a goal's
values there are ignored: the node publishes what they will be on ``parasitic_offset``.
"""

from __future__ import annotations

import array
import math
import struct
from typing import Sequence

from builtin_interfaces.msg import Duration as DurationMsg
from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PoseStamped
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from .datatypes import SliderState
from .kinematics import Mechanism, rotation, tilt_from_axis, WorkspaceError
from .parameters import ParamSpec
from .status import Status

__all__ = [
    'CdrImage',
    'CycleMessages',
    'MessageImage',
    'message_image',
    'DiagnosticsMessage',
    'InvalidMessage',
    'pose_fields',
    'pose_fields_from_cdr',
    'pose_fields_of',
    'parameter_descriptor',
    'goal_from_fields',
    'goal_from_pose',
    'quaternion_from_angles',
    'tool_goal_from_fields',
    'tool_goal_from_pose',
    'joint_state_msg',
    'marker_array_msg',
    'pose_goal_msg',
    'pose_image',
    'pose_msg',
    'positions_from_joint_state',
    'quaternion_from_matrix',
    'tilt_from_quaternion',
]

#: A goal quaternion whose norm is within this of 1 is normalised; further off, it is refused.
QUATERNION_NORM_TOLERANCE = 1e-2


class InvalidMessage(ValueError):
    """
    A message that cannot be a goal.

    ``limit`` names the check (``non_finite``, ``quaternion``, ``frame``, ``tilt``).
    """

    def __init__(self, message: str, *, limit: str) -> None:
        super().__init__(message)
        self.limit = limit


def tilt_from_quaternion(qx: float, qy: float, qz: float, qw: float) -> tuple[float, float]:
    """
    ``(psi, theta)`` of the tool axis of a quaternion (radians).

    Normalises a slightly non-unit one; raises :class:`InvalidMessage` for a non-finite, zero
    or far-from-unit quaternion, or a tool axis pointing at or below the base plane (|tilt| >=
    90 degrees).
    """
    if not all(math.isfinite(v) for v in (qx, qy, qz, qw)):
        raise InvalidMessage(
            f'non-finite quaternion ({qx:.6g}, {qy:.6g}, {qz:.6g}, {qw:.6g})', limit='non_finite'
        )
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise InvalidMessage(
            f'quaternion norm {norm:.6g} is not close to 1 (tolerance '
            f'{QUATERNION_NORM_TOLERANCE:g})',
            limit='quaternion',
        )
    qx, qy, qz, qw = qx / norm, qy / norm, qz / norm, qw / norm
    # third column of the rotation matrix
    axis = (2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy))
    try:
        return tilt_from_axis(axis)
    except WorkspaceError as exc:
        raise InvalidMessage(str(exc), limit=exc.limit) from None


#: CDR encapsulations of a serialized message (the first two bytes): plain CDR, big and little
#: endian (XCDR1, what rmw_fastrtps and rmw_cyclonedds write for ROS types).
_CDR_BE, _CDR_LE = b'\x00\x00', b'\x00\x01'
_STAMP_LE, _STAMP_BE = struct.Struct('<iII').unpack_from, struct.Struct('>iII').unpack_from
_POSE_LE, _POSE_BE = struct.Struct('<7d').unpack_from, struct.Struct('>7d').unpack_from


def pose_fields(msg: PoseStamped) -> tuple:
    """
    Return a PoseStamped's fields as one flat tuple, what goal checks read.

    ``(sec, nanosec, frame_id, px, py, pz, qx, qy, qz, qw)``: the stamp, the frame, the position
    and the orientation quaternion, as :func:`pose_fields_from_cdr` reads them from bytes.
    """
    h, p, q = msg.header, msg.pose.position, msg.pose.orientation
    return (h.stamp.sec, h.stamp.nanosec, h.frame_id, p.x, p.y, p.z, q.x, q.y, q.z, q.w)


def pose_fields_from_cdr(data: bytes) -> tuple:
    """
    Return the :func:`pose_fields` of a serialized (CDR) PoseStamped.

    What a raw subscription hands over (``create_subscription(..., raw=True)``): the node takes
    goals that way and decodes only those its cycle takes, so a goal a flood brings beyond what a
    cycle works off costs no decoding at all, and one it takes costs no Python message. Plain CDR
    is read directly (the header's stamp, the frame as UTF-8 with its terminating NUL, the seven
    doubles at the next multiple of 8 from the start of the data after the 4-byte
    encapsulation): the same values as ``rclpy.serialization.deserialize_message``, in about a
    tenth of its 25 us. Any other encoding (and a frame with a NUL inside) is left to that
    function. Raises :class:`InvalidMessage` (limit ``'encoding'``) for data that is no
    PoseStamped.
    """
    data = bytes(data)
    kind = data[:2]
    if kind == _CDR_LE or kind == _CDR_BE:
        stamp, pose = (_STAMP_LE, _POSE_LE) if kind == _CDR_LE else (_STAMP_BE, _POSE_BE)
        try:
            sec, nanosec, size = stamp(data, 4)
            end = 16 + size  # the frame's bytes with their NUL
            start = 4 + ((end - 4 + 7) & ~7)
            # a NUL inside the frame: rclpy reads the frame as a C string (up to the first NUL):
            # left to it
            if size >= 1 and len(data) >= start + 56 and data.find(0, 16, end) == end - 1:
                return (sec, nanosec, data[16:end - 1].decode('utf-8')) + pose(data, start)
        except (struct.error, UnicodeDecodeError):
            pass
    from rclpy.serialization import deserialize_message

    try:
        return pose_fields(deserialize_message(data, PoseStamped))
    except Exception as exc:  # rclpy raises its own errors for data it cannot read
        raise InvalidMessage(
            f'undecodable goal message ({len(data)} bytes): {exc}', limit='encoding'
        ) from None


def pose_fields_of(msg: bytes | PoseStamped) -> tuple:
    """
    Return the :func:`pose_fields` of a PoseStamped, or of its bytes (a raw subscription's).

    :class:`InvalidMessage` for bytes that are no PoseStamped (:func:`pose_fields_from_cdr`).
    """
    if isinstance(msg, PoseStamped):
        return pose_fields(msg)
    return pose_fields_from_cdr(msg)


def _checked_pose(fields: tuple, frame: str, frame_kind: str, what: str):
    """Return ``((x, y, z), psi, theta)`` of a goal's fields in ``frame``, or InvalidMessage."""
    _, _, frame_id, x, y, z, qx, qy, qz, qw = fields
    if frame_id != frame:
        raise InvalidMessage(
            f"{what} frame '{frame_id}' is not the {frame_kind} frame '{frame}'",
            limit='frame',
        )
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise InvalidMessage(
            f'non-finite {"tool tip" if what == "tool goal" else "goal position"} '
            f'({x:.6g}, {y:.6g}, {z:.6g})',
            limit='non_finite',
        )
    psi, theta = tilt_from_quaternion(qx, qy, qz, qw)
    return (x, y, z), psi, theta


def goal_from_fields(fields: tuple, *, base_frame: str) -> tuple[float, float, float]:
    """:func:`goal_from_pose` of a goal's :func:`pose_fields` (the node's path)."""
    position, psi, theta = _checked_pose(fields, base_frame, 'base', 'goal')
    return psi, theta, position[2]


def goal_from_pose(msg: PoseStamped, *, base_frame: str) -> tuple[float, float, float]:
    """
    Return ``(psi, theta, z)`` of a pose goal.

    Raises :class:`InvalidMessage` for a wrong frame, non-finite numbers or an unusable
    quaternion.

    An empty ``frame_id`` is refused too: a goal must say its frame.
    """
    return goal_from_fields(pose_fields(msg), base_frame=base_frame)


def quaternion_from_matrix(m) -> tuple[float, float, float, float]:
    """Return the unit quaternion ``(x, y, z, w)`` of a rotation matrix (Shepperd's method)."""
    m00, m01, m02 = float(m[0][0]), float(m[0][1]), float(m[0][2])
    m10, m11, m12 = float(m[1][0]), float(m[1][1]), float(m[1][2])
    m20, m21, m22 = float(m[2][0]), float(m[2][1]), float(m[2][2])
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        return ((m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s)
    if m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        return (0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s)
    if m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        return ((m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s)
    s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
    return ((m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s)


def quaternion_from_angles(
    psi: float, theta: float, phi: float
) -> tuple[float, float, float, float]:
    """Return the quaternion ``(x, y, z, w)`` of ``Ry(theta) Rx(psi) Rz(phi)`` (plain math)."""
    cy, sy = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cx, sx = math.cos(0.5 * psi), math.sin(0.5 * psi)
    cz, sz = math.cos(0.5 * phi), math.sin(0.5 * phi)
    # q_y * q_x, then * q_z (Hamilton product)
    w1, x1, y1, z1 = cy * cx, cy * sx, sy * cx, -sy * sx
    return (x1 * cz + y1 * sz, y1 * cz - x1 * sz, w1 * sz + z1 * cz, w1 * cz - z1 * sz)


def pose_msg(
    position: Sequence[float],
    quaternion: Sequence[float],
    *,
    frame_id: str,
    stamp=None,
    out: PoseStamped | None = None,
) -> PoseStamped:
    """
    Build a ``PoseStamped`` from a position (m) and a quaternion ``(x, y, z, w)``.

    Fills ``out`` when given (the control loop reuses its messages).
    """
    msg = PoseStamped() if out is None else out
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in position)
    (
        msg.pose.orientation.x,
        msg.pose.orientation.y,
        msg.pose.orientation.z,
        msg.pose.orientation.w,
    ) = (float(v) for v in quaternion)
    return msg


def pose_goal_msg(
    psi: float,
    theta: float,
    z: float,
    *,
    frame_id: str = 'prs3_base',
    stamp=None,
    mechanism: Mechanism | None = None,
    out: PoseStamped | None = None,
) -> PoseStamped:
    """
    Build a pose goal for the node from ``(psi, theta, z)`` (radians, metres); fill ``out``.

    Without ``mechanism`` the orientation is ``Ry(theta) Rx(psi)`` and x = y = 0; with it, the
    message is the platform's true pose: the parasitic ``x, y, phi`` filled in (the node reads only
    the tilt and z).
    """
    x = y = phi = 0.0
    if mechanism is not None:
        x, y, phi = mechanism.parasitic(float(psi), float(theta), float(z))
    return pose_msg(
        (x, y, z),
        quaternion_from_matrix(rotation(psi, theta, phi)),
        frame_id=frame_id,
        stamp=stamp,
        out=out,
    )


def offset_msg(
    x: float, y: float, phi: float, *, frame_id: str, stamp, out: PoseStamped | None = None
) -> PoseStamped:
    """Build the parasitic offset as a pose: position ``(x, y, 0)``, rotation phi about Z."""
    half = 0.5 * phi
    return pose_msg(
        (x, y, 0.0),
        (0.0, 0.0, math.sin(half), math.cos(half)),
        frame_id=frame_id,
        stamp=stamp,
        out=out,
    )


def joint_state_msg(
    names: Sequence[str], state: SliderState, *, stamp, out: JointState | None = None
) -> JointState:
    """Fill a JointState with commanded positions (m) and velocities (m/s) in ``names`` order."""
    msg = JointState() if out is None else out
    msg.header.stamp = stamp
    if list(msg.name) != list(names):
        msg.name = list(names)
    msg.position = [float(v) for v in state.position]
    msg.velocity = [float(v) for v in state.velocity]
    return msg


def float64_array_msg(
    names: Sequence[str], values: Sequence[float], out: Float64MultiArray | None = None
) -> Float64MultiArray:
    """Positions for a ``JointGroupPositionController`` (``joints`` order = ``names``)."""
    msg = Float64MultiArray() if out is None else out
    if not msg.layout.dim:
        msg.layout.dim = [MultiArrayDimension(label='joints', size=len(names), stride=len(names))]
    msg.data = [float(v) for v in values]
    return msg


def joint_trajectory_msg(
    names: Sequence[str], samples: Sequence[tuple[float, SliderState]], *, stamp
) -> JointTrajectory:
    """Build a ``JointTrajectory`` from ``[(time_from_start_s, state), ...]`` (times increase)."""
    msg = JointTrajectory()
    msg.header.stamp = stamp
    msg.joint_names = list(names)
    for t, state in samples:
        point = JointTrajectoryPoint()
        point.positions = [float(v) for v in state.position]
        point.velocities = [float(v) for v in state.velocity]
        point.accelerations = [float(v) for v in state.acceleration]
        sec = int(math.floor(t))
        point.time_from_start = DurationMsg(
            sec=sec, nanosec=min(999_999_999, int(round((t - sec) * 1e9)))
        )
        msg.points.append(point)
    return msg


def tool_goal_from_pose(
    msg: PoseStamped, *, machine_frame: str
) -> tuple[tuple[float, float, float], float, float]:
    """
    Return ``(tip, psi, theta)`` of a tool goal.

    Tip position in the machine frame (m), tilt of the tool axis (the orientation's third column).

    Raises :class:`InvalidMessage` like :func:`goal_from_pose`.
    """
    return tool_goal_from_fields(pose_fields(msg), machine_frame=machine_frame)


def tool_goal_from_fields(
    fields: tuple, *, machine_frame: str
) -> tuple[tuple[float, float, float], float, float]:
    """:func:`tool_goal_from_pose` of a goal's :func:`pose_fields` (the node's path)."""
    return _checked_pose(fields, machine_frame, 'machine', 'tool goal')


def positions_from_joint_state(msg: JointState, names: Sequence[str]) -> tuple[float, ...] | None:
    """
    Return the positions of ``names`` from a ``JointState`` that may list joints in any order.

    None when the message names none of them (another joint group's state on the same topic).
    Raises :class:`InvalidMessage` (``limit="joint_states"``) when it names only some of them,
    names one twice with different positions, has fewer positions than names, or a position is
    not finite: a state that cannot be trusted is refused, not guessed.
    """
    wanted = set(names)
    values: dict[str, float] = {}
    for i, name in enumerate(msg.name):
        if name not in wanted:
            continue
        if i >= len(msg.position):
            raise InvalidMessage(
                f'joint_states names {len(msg.name)} joints but has {len(msg.position)} positions',
                limit='joint_states',
            )
        value = float(msg.position[i])
        if name in values and values[name] != value:
            raise InvalidMessage(
                f"joint_states lists '{name}' twice with different positions "
                f'({values[name]:.9g} and {value:.9g} m)',
                limit='joint_states',
            )
        values[name] = value
    if not values:
        return None
    missing = [n for n in names if n not in values]
    if missing:
        raise InvalidMessage(f'joint_states lacks {", ".join(missing)}', limit='joint_states')
    out = tuple(values[n] for n in names)
    if not all(math.isfinite(v) for v in out):
        raise InvalidMessage(f'non-finite measured position {out}', limit='non_finite')
    return out


#: Marker ids, namespaces, types, colours (r, g, b, a) and sizes (m) of the head's parts.
_MARKERS = (
    ('rails', Marker.LINE_LIST, (0.6, 0.6, 0.6, 1.0), 0.004),
    ('sliders', Marker.CUBE_LIST, (0.1, 0.4, 0.9, 1.0), 0.014),
    ('links', Marker.LINE_LIST, (0.9, 0.6, 0.1, 1.0), 0.006),
    ('spherical_joints', Marker.SPHERE_LIST, (0.9, 0.2, 0.2, 1.0), 0.012),
    ('platform', Marker.TRIANGLE_LIST, (0.3, 0.8, 0.4, 0.8), 1.0),
    ('base', Marker.LINE_STRIP, (0.4, 0.4, 0.4, 1.0), 0.004),
    ('tool', Marker.ARROW, (0.2, 0.2, 0.2, 1.0), 0.008),
    ('parasitic_offset', Marker.ARROW, (0.8, 0.1, 0.8, 1.0), 0.003),
)


def _points(rows) -> list:
    return [Point(x=float(r[0]), y=float(r[1]), z=float(r[2])) for r in rows]


def marker_array_msg(geometry, *, frame_id: str, stamp, offset_scale: float = 10.0) -> MarkerArray:
    """
    Build RViz markers of a :class:`~prs3_ros.markers.HeadGeometry` in ``frame_id``.

    One marker per part (namespace = the part): rails, sliders, links, spherical joints, the
    platform triangle, the base triangle through the rail origins, the tool (an arrow from the
    platform centre to the tip) and the parasitic offset, drawn ``offset_scale`` times its size
    (it is millimetres on a head of decimetres) from ``(0, 0, z)``.
    """
    g = geometry
    offset_end = g.offset[0] + offset_scale * (g.offset[1] - g.offset[0])
    points = {
        'rails': g.rails.reshape(-1, 3),
        'sliders': g.sliders,
        'links': g.links.reshape(-1, 3),
        'spherical_joints': g.joints,
        'platform': g.joints,
        'base': list(g.rail_origins) + [g.rail_origins[0]],
        'tool': [g.centre, g.tool_tip],
        'parasitic_offset': [g.offset[0], offset_end],
    }
    out = MarkerArray()
    for i, (ns, kind, (r, gr, b, a), size) in enumerate(_MARKERS):
        m = Marker()
        m.header.frame_id = frame_id
        m.header.stamp = stamp
        m.ns, m.id, m.type, m.action = ns, i, kind, Marker.ADD
        m.pose.orientation.w = 1.0
        m.color.r, m.color.g, m.color.b, m.color.a = r, gr, b, a
        if kind == Marker.ARROW:  # shaft diameter, head diameter, head length
            m.scale.x, m.scale.y, m.scale.z = size, 2.0 * size, 3.0 * size
        else:
            m.scale.x = m.scale.y = m.scale.z = size
        m.points = _points(points[ns])
        out.markers.append(m)
    return out


def set_stamp(stamp: TimeMsg, ns: int) -> None:
    """Write nanoseconds of the node's clock into a ``builtin_interfaces/Time`` in place."""
    stamp.sec, stamp.nanosec = divmod(ns, 1_000_000_000)


#: Stamp values no cycle writes: an image finds where the stamp goes by them.
_STAMP_SENTINEL = (0x3C5AA569, 0x1E2D3C4B)


def _double_sentinel(i: int) -> float:
    """Return the ``i``-th double no cycle writes (finite, about 1e300, unlikely bits)."""
    return struct.unpack('<d', bytes((0xA5, i & 0xFF, 0x5A, 0xC3, 0x3C, 0x96, 0x69, 0x7E)))[0]


class CdrImage:
    """
    A message's serialized (CDR) bytes and where its changing numbers lie in them.

    A control loop publishes the same message every cycle with new numbers only; rclpy's
    conversion of a Python message into its C form costs more than everything else a publish
    does. An image is built once: ``place(msg, values)`` (which writes ``values``, a stamp's
    ``sec, nanosec`` first where ``stamped``, then doubles, into a message in the order they
    are serialized) runs with a distinct sentinel in each place, rclpy serializes the message
    (the rmw's own type support) and the bytes show where each value goes; adjacent ones are
    written by one precompiled struct. :meth:`write` then returns the bytes of the message
    with new values, ready for ``Publisher.publish`` (which sends bytes as they are).

    The image checks itself when built: a write of other values must be as long as rclpy's
    serialization and decode into the message with those values placed into it (not compared
    byte for byte: rclpy leaves the alignment padding uninitialised). Raises ValueError where
    it does not, or where a sentinel is not found once, the values are not in serialized order
    or the encapsulation is unknown: the caller then publishes messages (:class:`MessageImage`).
    """

    def __init__(self, msg, place, count: int, *, stamped: bool = True) -> None:
        from rclpy.serialization import deserialize_message, serialize_message

        self.msg_type = type(msg)
        codes = ('i', 'I') if stamped else ()
        sentinel = (_STAMP_SENTINEL if stamped else ()) + tuple(
            _double_sentinel(i) for i in range(count)
        )
        codes += ('d',) * count
        place(msg, sentinel)
        data = serialize_message(msg)
        kinds = {_CDR_LE: '<', _CDR_BE: '>'}
        if data[:2] not in kinds:
            raise ValueError(f'unknown CDR encapsulation {data[:2]!r}')
        order = kinds[data[:2]]
        offsets = []
        for code, value in zip(codes, sentinel):
            pattern = struct.pack(order + code, value)
            at = data.find(pattern)
            if at < 0 or data.find(pattern, at + 1) >= 0:
                raise ValueError(f'value {len(offsets)} is not found once in the serialization')
            offsets.append(at)
        if any(b < a + struct.calcsize(c) for a, b, c in zip(offsets, offsets[1:], codes)):
            raise ValueError('the values are not in serialized order')
        runs, first = [], 0
        for i in range(1, len(codes) + 1):
            if i == len(codes) or offsets[i] != offsets[i - 1] + struct.calcsize(codes[i - 1]):
                fmt = struct.Struct(order + ''.join(codes[first:i]))
                runs.append((fmt.pack_into, offsets[first], first, i))
                first = i
        self._runs = tuple(runs)
        self._buffer = bytearray(data)
        # the check: the image's message against the one placed, for values unlike the
        # sentinels (compared decoded: rclpy leaves the alignment padding uninitialised)
        probe = ((1_234_567, 89_012_345) if stamped else ()) + tuple(
            (-1.0) ** i * (i + 0.375) / 7.0 for i in range(count)
        )
        place(msg, probe)
        written = self.write(probe)
        if len(written) != len(data) or deserialize_message(written, self.msg_type) != msg:
            raise ValueError('the image does not serialize as rclpy does')

    def write(self, values) -> bytes:
        """Return the message's bytes with ``values`` (a stamp's two first where stamped)."""
        buffer = self._buffer
        for pack_into, offset, a, b in self._runs:
            pack_into(buffer, offset, *values[a:b])
        return bytes(buffer)


class MessageImage:
    """:class:`CdrImage`'s stand-in where a message cannot be imaged: the message, placed."""

    def __init__(self, msg, place) -> None:
        self._msg, self._place = msg, place

    def write(self, values):
        """Place ``values`` into the message and return it (publishers take either)."""
        self._place(self._msg, values)
        return self._msg


def message_image(msg, place, count: int, *, stamped: bool = True) -> CdrImage | MessageImage:
    """Return a :class:`CdrImage` of ``msg``, or its :class:`MessageImage` where none can be."""
    try:
        return CdrImage(msg, place, count, stamped=stamped)
    except ValueError:
        return MessageImage(msg, place)


def _place_joints(msg: JointState, values) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = values[0], values[1]
    n = len(msg.position)
    position, velocity = msg.position, msg.velocity
    for i in range(n):
        position[i] = values[2 + i]
        velocity[i] = values[2 + n + i]


def _place_pose(msg: PoseStamped, values) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = values[0], values[1]
    p, q = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z, q.x, q.y, q.z, q.w = values[2:9]


def pose_image(frame_id: str) -> CdrImage | MessageImage:
    """
    Return the image of a PoseStamped in ``frame_id`` (the stamp and seven doubles change).

    ``write((sec, nanosec, px, py, pz, qx, qy, qz, qw))`` gives what to publish.
    """
    msg = PoseStamped()
    msg.header.frame_id = frame_id
    return message_image(msg, _place_pose, 7)


def _place_array(msg: Float64MultiArray, values) -> None:
    data = msg.data
    for i, v in enumerate(values):
        data[i] = v


class CycleMessages:
    """
    The messages every control cycle publishes, built once; each cycle only writes numbers.

    Each message is a :class:`CdrImage` (its serialized bytes, the numbers written into them in
    place: no message, list or array is allocated per cycle, and rclpy has no Python message to
    convert) or, where that cannot be, the message itself filled in place. After :meth:`fill`
    the ``*_out`` attributes hold what to publish (bytes or the message); the properties of the
    same names without ``_out`` decode it into a message, for a reader (not for the loop).

    :ivar joints_out: ``joint_commands`` (JointState: positions and velocities).
    :ivar offset_out: ``parasitic_offset`` (x, y, z = 0 and the rotation phi about Z).
    :ivar pose_out: ``platform_pose``; :ivar tcp_out: ``tcp_pose`` (the tip, machine frame).
    :ivar commands_out: the ros2_control ``Float64MultiArray`` of the positions.
    """

    def __init__(
        self, joint_names: Sequence[str], *, base_frame: str, machine_frame: str
    ) -> None:
        n = len(joint_names)
        joints = JointState()
        joints.header.frame_id = base_frame
        joints.name = list(joint_names)
        joints.position = array.array('d', [0.0] * n)
        joints.velocity = array.array('d', [0.0] * n)
        self._joints = message_image(joints, _place_joints, 2 * n)
        self._offset = pose_image(base_frame)
        self._pose = pose_image(base_frame)
        self._tcp = pose_image(machine_frame)
        commands = float64_array_msg(joint_names, [0.0] * n)
        commands.data = array.array('d', [0.0] * n)
        self._commands = message_image(commands, _place_array, n, stamped=False)
        zero_pose = (0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
        self.joints_out = self._joints.write((0, 0) + (0.0,) * (2 * n))
        self.offset_out = self._offset.write(zero_pose)
        self.pose_out = self._pose.write(zero_pose)
        self.tcp_out = self._tcp.write(zero_pose)
        self.commands_out = self._commands.write((0.0,) * n)

    @property
    def raw(self) -> bool:
        """Tell whether every message goes out as bytes (no image fell back to its message)."""
        return all(
            isinstance(image, CdrImage)
            for image in (self._joints, self._offset, self._pose, self._tcp, self._commands)
        )

    def fill(self, out, stamp_ns: int, *, commands: bool = False) -> None:
        """
        Write one cycle's output (a controller's ``CycleOutput`` or ``FiveAxisOutput``).

        The joints, the offset and the platform pose always; ``commands`` the ros2_control
        array too; the tip where the output has one (five-axis).
        """
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        state = out.state
        self.joints_out = self._joints.write((sec, nanosec, *state.position, *state.velocity))
        half = 0.5 * out.phi
        x, y = out.x, out.y
        self.offset_out = self._offset.write(
            (sec, nanosec, x, y, 0.0, 0.0, 0.0, math.sin(half), math.cos(half))
        )
        q = quaternion_from_angles(out.psi, out.theta, out.phi)
        self.pose_out = self._pose.write((sec, nanosec, x, y, out.z, *q))
        if commands:
            self.commands_out = self._commands.write(state.position)
        tip = getattr(out, 'tip', None)
        if tip is not None:
            self.tcp_out = self._tcp.write((sec, nanosec, *tip, *q))

    @staticmethod
    def _decoded(data, image):
        if isinstance(image, CdrImage):
            from rclpy.serialization import deserialize_message

            return deserialize_message(data, image.msg_type)
        return data  # the message itself

    @property
    def joints(self) -> JointState:
        """Return the last ``joint_commands`` as a message."""
        return self._decoded(self.joints_out, self._joints)

    @property
    def offset(self) -> PoseStamped:
        """Return the last ``parasitic_offset`` as a message."""
        return self._decoded(self.offset_out, self._offset)

    @property
    def pose(self) -> PoseStamped:
        """Return the last ``platform_pose`` as a message."""
        return self._decoded(self.pose_out, self._pose)

    @property
    def tcp(self) -> PoseStamped:
        """Return the last ``tcp_pose`` as a message."""
        return self._decoded(self.tcp_out, self._tcp)

    @property
    def commands(self) -> Float64MultiArray:
        """Return the last ros2_control command array as a message."""
        return self._decoded(self.commands_out, self._commands)


#: ``diagnostic_msgs/DiagnosticStatus`` levels by :mod:`prs3_ros.status`'s numbers.
_LEVELS = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR)


class DiagnosticsMessage:
    """
    One status in a ``DiagnosticArray``, reused: each publication only rewrites it.

    :param name: the status's name (``/head1/prs3_kinematics: spindle head``).
    :param hardware_id: what it is about (the node's full name).
    """

    def __init__(self, name: str, hardware_id: str) -> None:
        self.status = DiagnosticStatus(name=name, hardware_id=hardware_id)
        self.msg = DiagnosticArray(status=[self.status])
        self._pairs: dict[str, KeyValue] = {}

    def fill(self, status: Status, stamp_ns: int) -> DiagnosticArray:
        """Copy a :class:`~prs3_ros.status.Status` in (one KeyValue per key, reused)."""
        msg = self.status
        msg.level, msg.message = _LEVELS[status.level], status.message
        values = []
        for key, value in status.values.items():
            kv = self._pairs.get(key)
            if kv is None:
                kv = self._pairs[key] = KeyValue(key=key)
            kv.value = value
            values.append(kv)
        msg.values = values
        set_stamp(self.msg.header.stamp, stamp_ns)
        return self.msg


def parameter_descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """Return the ROS parameter descriptor of a schema entry (description, range, read-only)."""
    desc = ParameterDescriptor(description=spec.description, read_only=spec.read_only)
    constraints = []
    if spec.choices:
        constraints.append('one of: ' + ', '.join(spec.choices))
    if spec.bounds is not None:
        lo, hi = spec.bounds
        if spec.kind == 'float':
            desc.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
        elif spec.kind == 'int':
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            constraints.append(f'each value in [{lo:g}, {hi:g}]')
    if spec.count is not None:
        constraints.append(f'{spec.count} values')
    desc.additional_constraints = '; '.join(constraints)
    return desc
