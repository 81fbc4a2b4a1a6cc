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
``prs3_node``: the thin rclpy adapter around the ROS-free controllers.

:class:`~prs3_ros.controller.SpindleHeadController` (``axes: head``) and
:class:`~prs3_ros.five_axis.FiveAxisController` (``axes: head_xy``).

Subscribes ``pose_goal`` (head) or ``tool_goal`` (head_xy), both PoseStamped, and ``joint_states``;
publishes every control cycle ``joint_commands`` (JointState), ``parasitic_offset`` and
``platform_pose`` (PoseStamped), in head_xy also ``tcp_pose``, optionally a ros2_control command
(Float64MultiArray or JointTrajectory), and ``/diagnostics``. All topics but ``/diagnostics`` are
relative, so a namespace can hold several heads.
"""

from __future__ import annotations

from collections import deque
import math
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from . import conversions as conv
from .config import (
    DEFAULTS,
    five_axis_limits_from_params,
    machine_from_params,
    mechanism_from_params,
    motion_limits_from_params,
)
from .controller import GoalRejected, SpindleHeadController
from .five_axis import FiveAxisController
from .kinematics import SINGULARITY_CONDITION_THRESHOLD

COMMAND_OUT_TYPES = ('none', 'Float64MultiArray', 'JointTrajectory')
DEFAULT_COMMAND_TOPICS = {
    'Float64MultiArray': 'slider_position_controller/commands',
    'JointTrajectory': 'slider_trajectory_controller/joint_trajectory',
}
#: How long a rejected goal keeps /diagnostics at ERROR unless a good goal comes first (s).
REJECTION_HOLD_S = 1.0

_DESCRIPTIONS = {
    'mechanism.preset': 'pm1 | pm2 | custom (legs from mechanism.custom.*)',
    'mechanism.leg_length_m': 'link length of pm1/pm2 legs [m]',
    'mechanism.mode': "working mode: 'above' (spherical joint above the slider) or 'below'",
    'mechanism.pm1.R_m': 'PM I base circumradius R [m]',
    'mechanism.pm1.r_m': 'PM I platform circumradius r [m]',
    'mechanism.pm2.a_m': 'PM II half distance B1B2 a [m]',
    'mechanism.pm2.b_m': 'PM II distance O_B B3 b [m]',
    'mechanism.pm2.c_m': 'PM II half distance S1S2 c [m]',
    'mechanism.pm2.e_m': 'PM II distance O_m S3 e [m]',
    'mechanism.custom.base_m': 'custom legs: rail origins in the base frame, 3 x xyz [m]',
    'mechanism.custom.rail': 'custom legs: unit rail directions, 3 x xyz',
    'mechanism.custom.normal': 'custom legs: unit leg-plane normals (revolute axes), 3 x xyz',
    'mechanism.custom.attach_m': 'custom legs: spherical joints in the platform frame, 3 x xyz '
    '[m]',
    'mechanism.custom.length_m': 'custom legs: link lengths [m]',
    'limits.stroke_m': 'slider stroke [min, max] [m]',
    'limits.tilt_max_rad': 'tilt limits [|psi| max, |theta| max] [rad]',
    'limits.cone_max_rad': 'spherical-joint cone half-angle [rad]; 0 disables the check',
    'limits.max_velocity_m_s': 'per-slider velocity limit [m/s]',
    'limits.max_acceleration_m_s2': 'per-slider acceleration limit [m/s^2]',
    'limits.max_jerk_m_s3': 'per-slider jerk limit [m/s^3]',
    'machine.tool_length_m': (
        'head_xy: tool tip at (tool_offset_xy_m, -tool_length_m) in the platform frame [m]'
    ),
    'machine.tool_offset_xy_m': 'head_xy: lateral tool tip offset in the platform frame [m]',
    'machine.base_offset_m': (
        "head_xy: origin of the head's base frame in the machine frame at X = Y = 0 [m]"
    ),
    'machine.xy_travel_m': 'head_xy: [x min, x max, y min, y max] travel of the X/Y axes [m]',
    'limits.xy_max_velocity_m_s': 'head_xy: X, Y velocity limits [m/s]',
    'limits.xy_max_acceleration_m_s2': 'head_xy: X, Y acceleration limits [m/s^2]',
    'limits.xy_max_jerk_m_s3': 'head_xy: X, Y jerk limits [m/s^3]',
    'limits.tool_max_velocity': 'interpolation tool: [x, y, z m/s; psi, theta rad/s]',
    'limits.tool_max_acceleration': 'interpolation tool: [x, y, z m/s^2; psi, theta rad/s^2]',
    'limits.tool_max_jerk': 'interpolation tool: [x, y, z m/s^3; psi, theta rad/s^3]',
}

NODE_PARAMETERS: dict[str, tuple[Any, str]] = {
    'control_rate_hz': (500.0, 'control loop rate [Hz]'),
    'joint_names': (['slider_1', 'slider_2', 'slider_3'], 'slider joint names, legs 1..3'),
    'base_frame': ('prs3_base', 'frame of pose goals and of every published pose'),
    'command_out_type': (
        'none',
        'extra ros2_control output: none | Float64MultiArray | JointTrajectory',
    ),
    'command_out_topic': (
        '',
        "topic of that output ('' = slider_position_controller/commands or "
        'slider_trajectory_controller/joint_trajectory)',
    ),
    'trajectory_sample_period_s': (0.01, 'point spacing of JointTrajectory output [s]'),
    'diagnostics_rate_hz': (10.0, 'rate of /diagnostics [Hz]'),
    'axes': (
        'head',
        "joints driven: 'head' (three sliders, pose_goal) or 'head_xy' (X, Y and the sliders, "
        'tool_goal with tool-centre-point compensation); start-up only',
    ),
    'interpolation': (
        'joint',
        "head_xy: 'joint' (ruckig in joint space) or 'tool' (ruckig in tool space, "
        'the tip on the straight line)',
    ),
    'machine_frame': ('prs3_machine', 'head_xy: frame of tool_goal and tcp_pose'),
}
_RANGES = {
    'control_rate_hz': (1.0, 2000.0),
    'trajectory_sample_period_s': (0.001, 1.0),
    'diagnostics_rate_hz': (0.1, 100.0),
    'mechanism.leg_length_m': (1e-3, 10.0),
    'limits.cone_max_rad': (0.0, math.pi),
}


class Prs3Node(Node):
    """The spindle-head node; see the module docstring for its interface."""

    def __init__(self, *, node_name: str = 'prs3_kinematics', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        for name, default in DEFAULTS.items():
            self._declare(name, default, _DESCRIPTIONS.get(name, name))
        for name, (default, text) in NODE_PARAMETERS.items():
            self._declare(name, default, text)
        params = self._current()
        self._settings = self._validate(params)  # raises on a bad launch configuration
        mechanism, limits = self._settings['mechanism'], self._settings['limits']
        self.five_axis = self._settings['axes'] == 'head_xy'
        cycle = 1.0 / self._settings['control_rate_hz']
        if self.five_axis:
            self.controller = FiveAxisController(
                self._settings['machine'],
                *self._settings['five_axis_limits'],
                cycle_time_s=cycle,
                interpolation=self._settings['interpolation'],
            )
        else:
            self.controller = SpindleHeadController(mechanism, limits, cycle_time_s=cycle)
        self._staged: dict[str, Any] | None = None
        self.add_on_set_parameters_callback(self._on_set_parameters)

        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._pub_joints = self.create_publisher(JointState, 'joint_commands', qos)
        self._pub_offset = self.create_publisher(PoseStamped, 'parasitic_offset', qos)
        self._pub_pose = self.create_publisher(PoseStamped, 'platform_pose', qos)
        self._pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', qos)
        self._pub_command = None
        self._make_command_publisher()
        self.create_subscription(PoseStamped, 'pose_goal', self._on_goal, QoSProfile(depth=100))
        self.create_subscription(
            PoseStamped, 'tool_goal', self._on_tool_goal, QoSProfile(depth=100)
        )
        self._pub_tcp = (
            self.create_publisher(PoseStamped, 'tcp_pose', qos) if self.five_axis else None
        )
        self._pub_deviation = (
            self.create_publisher(Float64, 'tcp_line_deviation', qos) if self.five_axis else None
        )
        self._moves_reported = 0
        self.create_subscription(JointState, 'joint_states', self._on_joint_states, qos)
        self._timer = self.create_timer(1.0 / self._settings['control_rate_hz'], self._on_cycle)
        # /diagnostics on a timer of its own, so its work never lands inside a control cycle
        self._diag_timer = self.create_timer(
            1.0 / self._settings['diagnostics_rate_hz'], self._publish_diagnostics
        )
        self._msgs = {
            'joints': JointState(),
            'offset': PoseStamped(),
            'pose': PoseStamped(),
            'tcp': PoseStamped(),
            'array': Float64MultiArray(),
        }
        self._cycle = 0
        self._compute_s: deque[float] = deque(
            maxlen=2000
        )  # per-cycle compute time, for /diagnostics
        self._period_s: deque[float] = deque(maxlen=2000)  # time between cycle starts
        self._last_start = None
        self.missed_cycles = 0
        self.non_finite_cycles = 0
        self._rejected_at = -math.inf
        self._last_out = None
        self._measured_start = False
        goal_topic = 'tool_goal' if self.five_axis else 'pose_goal'
        self.get_logger().info(
            f'{mechanism.name} head ({self._settings["axes"]}) at '
            f'{self._settings["control_rate_hz"]:g} Hz, '
            f'home z {mechanism.home_z:.6f} m, goals on {self.resolve_topic_name(goal_topic)}'
        )

    # ------------------------------------------------------------------ parameters
    def _declare(self, name: str, default: Any, text: str) -> None:
        desc = ParameterDescriptor(description=text)
        if name in _RANGES:
            lo, hi = _RANGES[name]
            desc.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
        self.declare_parameter(name, default, desc)

    def _current(self) -> dict[str, Any]:
        names = list(DEFAULTS) + list(NODE_PARAMETERS)
        return {name: self.get_parameter(name).value for name in names}

    @staticmethod
    def _validate(params: dict[str, Any]) -> dict[str, Any]:
        """Everything the node runs on, built from parameters; ``ValueError`` names the bad one."""
        mechanism = mechanism_from_params(params)
        limits = motion_limits_from_params(params)
        rate = float(params['control_rate_hz'])
        if not (math.isfinite(rate) and 1.0 <= rate <= 2000.0):
            raise ValueError(f'control_rate_hz must lie in [1, 2000], got {rate!r}')
        axes = str(params['axes'])
        if axes not in ('head', 'head_xy'):
            raise ValueError(f"axes must be 'head' or 'head_xy', got {axes!r}")
        count = 5 if axes == 'head_xy' else 3
        names = [str(n) for n in params['joint_names']]
        if len(names) != count or len(set(names)) != count or not all(names):
            raise ValueError(
                f"joint_names must be {count} distinct non-empty names for axes '{axes}' "
                f'({"X, Y, then the sliders" if count == 5 else "the sliders"}), got {names!r}'
            )
        interpolation = str(params['interpolation'])
        if interpolation not in ('joint', 'tool'):
            raise ValueError(f"interpolation must be 'joint' or 'tool', got {interpolation!r}")
        machine = machine_from_params(params, mechanism) if axes == 'head_xy' else None
        five_limits = five_axis_limits_from_params(params) if axes == 'head_xy' else None
        out_type = str(params['command_out_type'])
        if out_type not in COMMAND_OUT_TYPES:
            raise ValueError(
                f'command_out_type must be one of {COMMAND_OUT_TYPES}, got {out_type!r}'
            )
        if not str(params['base_frame']):
            raise ValueError('base_frame must not be empty')
        period = float(params['trajectory_sample_period_s'])
        diag = float(params['diagnostics_rate_hz'])
        if not (period > 0.0 and diag > 0.0):
            raise ValueError('trajectory_sample_period_s and diagnostics_rate_hz must be positive')
        topic = str(params['command_out_topic']) or DEFAULT_COMMAND_TOPICS.get(out_type, '')
        return {
            'mechanism': mechanism,
            'limits': limits,
            'control_rate_hz': rate,
            'joint_names': names,
            'base_frame': str(params['base_frame']),
            'command_out_type': out_type,
            'command_out_topic': topic,
            'trajectory_sample_period_s': period,
            'diagnostics_rate_hz': diag,
            'axes': axes,
            'interpolation': interpolation,
            'machine': machine,
            'five_axis_limits': five_limits,
            'machine_frame': str(params['machine_frame']),
        }

    def _on_set_parameters(self, changed: list[Parameter]) -> SetParametersResult:
        params = self._current()
        for p in changed:
            if p.name not in params:
                return SetParametersResult(successful=False, reason=f'unknown parameter {p.name}')
            params[p.name] = p.value
        try:
            settings = self._validate(params)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if settings['axes'] != self._settings['axes']:
            return SetParametersResult(successful=False, reason='axes is read at start-up only')
        self._staged = settings  # applied by the next control cycle, never mid-computation
        return SetParametersResult(successful=True)

    def _apply_staged(self) -> None:
        settings, self._staged = self._staged, None
        old = self._settings
        self._settings = settings
        if self.five_axis:
            self.controller.configure(
                settings['machine'], *settings['five_axis_limits'], settings['interpolation']
            )
        else:
            self.controller.configure(settings['mechanism'], settings['limits'])
        if settings['control_rate_hz'] != old['control_rate_hz']:
            self._last_start = None  # a new period: not a missed cycle
            self._period_s.clear()
            self.controller.set_cycle_time(1.0 / settings['control_rate_hz'])
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(1.0 / settings['control_rate_hz'], self._on_cycle)
        if settings['diagnostics_rate_hz'] != old['diagnostics_rate_hz']:
            self.destroy_timer(self._diag_timer)
            self._diag_timer = self.create_timer(
                1.0 / settings['diagnostics_rate_hz'], self._publish_diagnostics
            )
        if (settings['command_out_type'], settings['command_out_topic']) != (
            old['command_out_type'],
            old['command_out_topic'],
        ):
            self._make_command_publisher()
        self.get_logger().info('parameters applied')

    def _make_command_publisher(self) -> None:
        if self._pub_command is not None:
            self.destroy_publisher(self._pub_command)
            self._pub_command = None
        kind = self._settings['command_out_type']
        if kind == 'none':
            return
        msg_type = Float64MultiArray if kind == 'Float64MultiArray' else JointTrajectory
        self._pub_command = self.create_publisher(
            msg_type, self._settings['command_out_topic'], QoSProfile(depth=10)
        )

    # ------------------------------------------------------------------ callbacks
    def _on_goal(self, msg: PoseStamped) -> None:
        self._handle(msg, tool=False)

    def _on_tool_goal(self, msg: PoseStamped) -> None:
        self._handle(msg, tool=True)

    def _handle(self, msg: PoseStamped, *, tool: bool) -> None:
        """Convert a goal and hand it to the controller; a refusal goes to /diagnostics."""
        try:
            if tool != self.five_axis:
                raise conv.InvalidMessage(
                    "tool_goal needs axes 'head_xy' (the X/Y axes compensate the tip)"
                    if tool
                    else "axes is 'head_xy': send tool-tip goals on tool_goal",
                    limit='axes',
                )
            if tool:
                self.controller.submit(
                    *conv.tool_goal_from_pose(msg, machine_frame=self._settings['machine_frame'])
                )
            else:
                self.controller.submit(
                    *conv.goal_from_pose(msg, base_frame=self._settings['base_frame'])
                )
        except conv.InvalidMessage as exc:
            self._rejected(self.controller.reject(str(exc), limit=exc.limit))
            return
        except GoalRejected as exc:
            self._rejected(exc)
            return
        if self._settings['command_out_type'] == 'JointTrajectory':
            samples = self.controller.sample(self._settings['trajectory_sample_period_s'])
            self._pub_command.publish(
                conv.joint_trajectory_msg(
                    self._settings['joint_names'], samples, stamp=self.get_clock().now().to_msg()
                )
            )

    def _rejected(self, exc: GoalRejected) -> None:
        self._rejected_at = time.monotonic()
        self.get_logger().warning(f'goal rejected: {exc}', throttle_duration_sec=1.0)
        self._publish_diagnostics()

    def _on_joint_states(self, msg: JointState) -> None:
        if self.controller.goals_accepted:
            return
        pos = conv.positions_from_joint_state(msg, self._settings['joint_names'])
        if pos is not None and self.controller.set_measured(pos):
            self._measured_start = True

    def _on_cycle(self) -> None:
        if not self.context.ok():  # shutting down: the publishers are gone
            return
        started = time.perf_counter()
        if self._last_start is not None:
            period = started - self._last_start
            self._period_s.append(period)
            if period > 1.5 / self._settings['control_rate_hz']:
                self.missed_cycles += 1
        self._last_start = started
        if self._staged is not None:
            self._apply_staged()
        out = self.controller.step()
        # Last line of defence: a non-finite value never leaves the node; the last valid cycle is
        # repeated.
        values = (
            out.state.position
            + out.state.velocity
            + (out.psi, out.theta, out.z, out.x, out.y, out.phi)
        )
        if not math.isfinite(math.fsum(values)):
            self.non_finite_cycles += 1
            if self._last_out is None:
                return
            out = self._last_out
        self._last_out = out
        stamp = self.get_clock().now().to_msg()
        frame = self._settings['base_frame']
        names = self._settings['joint_names']
        msgs = (
            self._msgs
        )  # reused every cycle: building messages anew costs more than the kinematics
        msgs['joints'].header.frame_id = frame
        self._pub_joints.publish(
            conv.joint_state_msg(names, out.state, stamp=stamp, out=msgs['joints'])
        )
        self._pub_offset.publish(
            conv.offset_msg(out.x, out.y, out.phi, frame_id=frame, stamp=stamp, out=msgs['offset'])
        )
        self._pub_pose.publish(
            conv.pose_msg(
                (out.x, out.y, out.z),
                conv.quaternion_from_angles(out.psi, out.theta, out.phi),
                frame_id=frame,
                stamp=stamp,
                out=msgs['pose'],
            )
        )
        if self._settings['command_out_type'] == 'Float64MultiArray':
            self._pub_command.publish(
                conv.float64_array_msg(names, out.state.position, out=msgs['array'])
            )
        if self.five_axis:
            self._pub_tcp.publish(
                conv.pose_msg(
                    out.tip,
                    conv.quaternion_from_angles(out.psi, out.theta, out.phi),
                    frame_id=self._settings['machine_frame'],
                    stamp=stamp,
                    out=msgs['tcp'],
                )
            )
            if self.controller.moves_completed != self._moves_reported:
                self._moves_reported = self.controller.moves_completed
                self._pub_deviation.publish(
                    Float64(data=float(self.controller.last_move_deviation_m))
                )
        self._cycle += 1
        self._compute_s.append(time.perf_counter() - started)

    def timing(self) -> dict[str, float]:
        """Per-cycle compute time and control period over the last 2000 cycles (microseconds)."""
        out: dict[str, float] = {'missed_cycles': self.missed_cycles}
        for name, values in (('compute', self._compute_s), ('period', self._period_s)):
            if values:
                ordered = sorted(values)
                out[f'{name}_p50_us'] = ordered[len(ordered) // 2] * 1e6
                out[f'{name}_p99_us'] = (
                    ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))] * 1e6
                )
                out[f'{name}_max_us'] = ordered[-1] * 1e6
        return out

    # ------------------------------------------------------------------ diagnostics
    def _publish_diagnostics(self) -> None:
        self._pub_diag.publish(self.diagnostics_msg())

    def diagnostics_msg(self) -> DiagnosticArray:
        """Build the /diagnostics message for the state of now."""
        now = time.monotonic()
        ctl = self.controller
        out = self._last_out
        status = DiagnosticStatus(
            name=f'{self.get_fully_qualified_name()}: spindle head', hardware_id=ctl.mechanism.name
        )
        level, message = DiagnosticStatus.OK, 'tracking' if (out and out.moving) else 'at rest'
        values = {
            'goals_accepted': ctl.goals_accepted,
            'goals_rejected': ctl.goals_rejected,
            'fk_failures': ctl.fk_failures,
            'holds': ctl.holds,
            'cycles': self._cycle,
            'non_finite_cycles_suppressed': self.non_finite_cycles,
            'start': 'measured joint_states' if self._measured_start else 'home',
        }
        values.update(
            {k: f'{v:.1f}' if isinstance(v, float) else v for k, v in self.timing().items()}
        )
        if out is not None:
            cond = ctl.mechanism.condition_number(out.psi, out.theta, out.z)
            values.update(
                {
                    'psi_rad': f'{out.psi:.9g}',
                    'theta_rad': f'{out.theta:.9g}',
                    'z_m': f'{out.z:.9g}',
                    'parasitic_x_m': f'{out.x:.9g}',
                    'parasitic_y_m': f'{out.y:.9g}',
                    'parasitic_phi_rad': f'{out.phi:.9g}',
                    'fk_iterations': out.fk_iterations,
                    'condition_number': f'{cond:.4g}',
                    'sliders_m': ' '.join(f'{v:.9g}' for v in out.state.position),
                }
            )
            near = ctl.near_limits(out)
            if cond > SINGULARITY_CONDITION_THRESHOLD:
                near.append(
                    f'near a singularity: condition number {cond:.3g} > '
                    f'{SINGULARITY_CONDITION_THRESHOLD:g}'
                )
            if near:
                level, message = DiagnosticStatus.WARN, '; '.join(near)
        if self.five_axis:
            values.update(
                {
                    'interpolation': ctl.interpolation,
                    'tip_m': ' '.join(f'{v:.9g}' for v in out.tip) if out is not None else '',
                    'moves_completed': ctl.moves_completed,
                    'last_move_line_deviation_m': ''
                    if ctl.last_move_deviation_m is None
                    else f'{ctl.last_move_deviation_m:.9g}',
                    'last_tool_limit_scale': f'{ctl.last_limit_scale:.4g}',
                }
            )
        if ctl.last_hold_reason is not None:
            values['last_hold'] = ctl.last_hold_reason
        if ctl.last_rejection is not None and now - self._rejected_at < REJECTION_HOLD_S:
            exc = ctl.last_rejection
            level, message = DiagnosticStatus.ERROR, f'goal rejected: {exc}'
            values.update(
                {'rejected_limit': exc.limit, 'rejected_leg': '' if exc.leg is None else exc.leg}
            )
        status.level, status.message = level, message
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [status]
        return msg


def main(args: list[str] | None = None) -> None:
    rclpy.init(args=args)
    node = None
    try:
        node = Prs3Node()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except _rclpy.RCLError:
        if rclpy.ok():  # a real failure, not the race of a callback with Ctrl-C
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
