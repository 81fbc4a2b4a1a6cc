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
once and filled in place), statuses into ``/diagnostics`` (:class:`DiagnosticsMessage`), the
parameter schema into ROS parameter descriptors, markers and trajectories.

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
    'CycleMessages',
    'DiagnosticsMessage',
    'InvalidMessage',
    'pose_stamped_from_cdr',
    'parameter_descriptor',
    'goal_from_pose',
    'quaternion_from_angles',
    'tool_goal_from_pose',
    'joint_state_msg',
    'marker_array_msg',
    'pose_goal_msg',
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


def pose_stamped_from_cdr(data: bytes, out: PoseStamped | None = None) -> PoseStamped:
    """
    Return the PoseStamped a serialized (CDR) message holds, filled into ``out`` when given.

    What a raw subscription hands over (``create_subscription(..., raw=True)``): the node takes
    goals that way and decodes only those its cycle takes, so a goal a flood brings beyond what a
    cycle works off costs no Python message at all. Plain CDR is read directly (the header's
    stamp, the frame as UTF-8 with its terminating NUL, the seven doubles at the next multiple of
    8 from the start of the data after the 4-byte encapsulation): the same values as
    ``rclpy.serialization.deserialize_message``, in about a tenth of its 25 us. Any other
    encoding (and a frame with a NUL inside) is left to that function, whose message is then
    returned (``out`` untouched). Raises :class:`InvalidMessage` (limit ``'encoding'``) for
    data that is no PoseStamped.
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
                frame = data[16:end - 1].decode('utf-8')
                px, py, pz, qx, qy, qz, qw = pose(data, start)
                msg = PoseStamped() if out is None else out
                header = msg.header
                header.stamp.sec, header.stamp.nanosec, header.frame_id = sec, nanosec, frame
                p, q = msg.pose.position, msg.pose.orientation
                p.x, p.y, p.z = px, py, pz
                q.x, q.y, q.z, q.w = qx, qy, qz, qw
                return msg
        except (struct.error, UnicodeDecodeError):
            pass
    from rclpy.serialization import deserialize_message

    try:
        return deserialize_message(data, PoseStamped)
    except Exception as exc:  # rclpy raises its own errors for data it cannot read
        raise InvalidMessage(
            f'undecodable goal message ({len(data)} bytes): {exc}', limit='encoding'
        ) from None


def _checked_pose(msg: PoseStamped, frame: str, frame_kind: str, what: str):
    """Return ``((x, y, z), psi, theta)`` of a goal in ``frame``, or raise InvalidMessage."""
    if msg.header.frame_id != frame:
        raise InvalidMessage(
            f"{what} frame '{msg.header.frame_id}' is not the {frame_kind} frame '{frame}'",
            limit='frame',
        )
    p = msg.pose.position
    if not all(math.isfinite(v) for v in (p.x, p.y, p.z)):
        raise InvalidMessage(
            f'non-finite {"tool tip" if what == "tool goal" else "goal position"} '
            f'({p.x:.6g}, {p.y:.6g}, {p.z:.6g})',
            limit='non_finite',
        )
    q = msg.pose.orientation
    psi, theta = tilt_from_quaternion(q.x, q.y, q.z, q.w)
    return (p.x, p.y, p.z), psi, theta


def goal_from_pose(msg: PoseStamped, *, base_frame: str) -> tuple[float, float, float]:
    """
    Return ``(psi, theta, z)`` of a pose goal.

    Raises :class:`InvalidMessage` for a wrong frame, non-finite numbers or an unusable
    quaternion.

    An empty ``frame_id`` is refused too: a goal must say its frame.
    """
    position, psi, theta = _checked_pose(msg, base_frame, 'base', 'goal')
    return psi, theta, position[2]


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
    return _checked_pose(msg, machine_frame, 'machine', 'tool goal')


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


class CycleMessages:
    """
    The messages every control cycle publishes, built once; each cycle only writes numbers.

    Every header shares one stamp object (filled in place per cycle), names and frames are set
    here, and the position and velocity arrays are the messages' own ``array('d')``, overwritten
    element by element: no message, list or array is allocated per cycle.

    :ivar joints: ``joint_commands`` (JointState: positions and velocities).
    :ivar offset: ``parasitic_offset`` (x, y, z = 0 and the rotation phi about Z).
    :ivar pose: ``platform_pose``; :ivar tcp: ``tcp_pose`` (the tip, in the machine frame).
    :ivar commands: the ros2_control ``Float64MultiArray`` of the positions.
    """

    def __init__(
        self, joint_names: Sequence[str], *, base_frame: str, machine_frame: str
    ) -> None:
        self.stamp = stamp = TimeMsg()
        n = len(joint_names)
        joints = JointState()
        joints.header.stamp, joints.header.frame_id = stamp, base_frame
        joints.name = list(joint_names)
        joints.position = array.array('d', [0.0] * n)
        joints.velocity = array.array('d', [0.0] * n)
        self.joints = joints
        self.offset = offset_msg(0.0, 0.0, 0.0, frame_id=base_frame, stamp=stamp)
        self.pose = pose_msg(
            (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), frame_id=base_frame, stamp=stamp
        )
        self.tcp = pose_msg(
            (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), frame_id=machine_frame, stamp=stamp
        )
        self.commands = float64_array_msg(joint_names, [0.0] * n)
        self.commands.data = array.array('d', [0.0] * n)

    def fill(self, out, stamp_ns: int, *, commands: bool = False) -> None:
        """
        Write one cycle's output (a controller's ``CycleOutput`` or ``FiveAxisOutput``).

        The joints, the offset and the platform pose always; ``commands`` the ros2_control
        array too; the tip where the output has one (five-axis).
        """
        set_stamp(self.stamp, stamp_ns)
        state = out.state
        position, velocity = self.joints.position, self.joints.velocity
        for i, v in enumerate(state.position):
            position[i] = v
        for i, v in enumerate(state.velocity):
            velocity[i] = v
        half = 0.5 * out.phi
        offset = self.offset.pose
        offset.position.x, offset.position.y = out.x, out.y
        offset.orientation.z, offset.orientation.w = math.sin(half), math.cos(half)
        q = quaternion_from_angles(out.psi, out.theta, out.phi)
        pose = self.pose.pose
        pose.position.x, pose.position.y, pose.position.z = out.x, out.y, out.z
        o = pose.orientation
        o.x, o.y, o.z, o.w = q
        if commands:
            data = self.commands.data
            for i, v in enumerate(state.position):
                data[i] = v
        tip = getattr(out, 'tip', None)
        if tip is not None:
            tcp = self.tcp.pose
            tcp.position.x, tcp.position.y, tcp.position.z = tip
            o = tcp.orientation
            o.x, o.y, o.z, o.w = q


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
