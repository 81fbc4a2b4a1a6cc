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
(Float64MultiArray or JointTrajectory), ``in_position`` (latched Bool) and ``/diagnostics``.
Services ``~/hold``, ``~/resume`` and ``~/home`` (std_srvs/Trigger). All topics but
``/diagnostics`` are relative, so a namespace can hold several heads.

What it commands first: with ``start_from: joint_states`` (default) nothing, until a valid
measured state arrives, then that state at rest; with ``home`` the home pose at once. A second
publisher on its command topics (another head node, a ``ros2 topic pub``) stops its commands with
an ERROR until the other is gone and ``resume`` is called.
"""

from __future__ import annotations

from collections import deque
import math
import os
import sys
import time
from typing import Any, Callable

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64, Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from . import conversions as conv
from .config import (
    build_settings,
    coerce,
    ConfigError,
    PARAMETERS,
    Settings,
    unknown_message,
    unknown_parameters,
)
from .controller import GoalRejected, MeasurementRejected, SpindleHeadController
from .five_axis import FiveAxisController
from .kinematics import SINGULARITY_CONDITION_THRESHOLD
from .runtime import run

#: How long a rejected goal or measurement keeps /diagnostics at ERROR unless a good one comes (s).
REJECTION_HOLD_S = 1.0
#: A measurement older than this is not used for resynchronising or for in_position (s).
MEASUREMENT_FRESH_S = 0.5
#: How often the command topics are checked for another publisher (Hz).
CONFLICT_CHECK_HZ = 50.0

WAITING, RUNNING, CONFLICT = 'waiting for joint_states', 'running', 'command conflict'


def descriptor(name: str) -> ParameterDescriptor:
    """Return the ROS parameter descriptor of a schema entry (description, range, read-only)."""
    spec = PARAMETERS[name]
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


class Prs3Node(Node):
    """The spindle-head node; see the module docstring for its interface."""

    def __init__(
        self,
        *,
        node_name: str = 'prs3_kinematics',
        now_ns: Callable[[], int] | None = None,
        **kwargs: Any,
    ) -> None:
        """
        Build the node; ``now_ns`` replaces its clock (tests drive cycles at their own times).

        Other keyword arguments go to rclpy's ``Node`` (``context``, ``parameter_overrides``...).
        """
        super().__init__(node_name, **kwargs)
        if now_ns is not None:
            self._now_ns = now_ns
        self._settings = self._declare_parameters()  # ConfigError: refused at start-up
        settings = self._settings
        self.five_axis = settings.five_axis
        cycle = 1.0 / settings.control_rate_hz
        if self.five_axis:
            self.controller = FiveAxisController(
                settings.machine,
                *settings.five_axis_limits,
                cycle_time_s=cycle,
                interpolation=settings.interpolation,
                tracking=settings.tracking,
                stream=settings.stream,
            )
        else:
            self.controller = SpindleHeadController(
                settings.mechanism,
                settings.limits,
                cycle_time_s=cycle,
                tracking=settings.tracking,
                stream=settings.stream,
            )
        # times handed to the controller: seconds on the node's clock (ROS time, or sim time with
        # use_sim_time) from this origin, exact to the nanosecond
        self._t0_ns = self._now_ns()
        self._last_goal_time: float | None = None
        self.stamp_fallbacks = 0
        self._stamp_problem: tuple[str, float] | None = None
        self._last_brakes = 0
        self._brake_seen_at = -math.inf
        self._staged: Settings | None = None
        self.add_pre_set_parameters_callback(self._coerce_parameters)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._pub_joints = self.create_publisher(JointState, 'joint_commands', qos)
        self._pub_offset = self.create_publisher(PoseStamped, 'parasitic_offset', qos)
        self._pub_pose = self.create_publisher(PoseStamped, 'platform_pose', qos)
        self._pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', qos)
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self._pub_in_position = self.create_publisher(Bool, 'in_position', latched)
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
        self.create_service(Trigger, '~/hold', self._on_hold)
        self.create_service(Trigger, '~/resume', self._on_resume)
        self.create_service(Trigger, '~/home', self._on_home)
        self._timer = self.create_timer(1.0 / settings.control_rate_hz, self._on_cycle)
        # /diagnostics on a timer of its own, so its work never lands inside a control cycle
        self._diag_timer = self.create_timer(
            1.0 / settings.diagnostics_rate_hz, self._publish_diagnostics
        )
        self._msgs = {
            'joints': JointState(),
            'offset': PoseStamped(),
            'pose': PoseStamped(),
            'tcp': PoseStamped(),
            'array': Float64MultiArray(),
        }
        self._stamp = TimeMsg()  # the cycle's stamp, filled in place
        self._cycle = 0
        self._compute_s: deque[float] = deque(maxlen=2000)  # per-cycle compute time
        self._period_s: deque[float] = deque(maxlen=2000)  # time between cycle starts
        self._last_start = None
        self.missed_cycles = 0
        self.non_finite_cycles = 0
        self.out_of_bounds_cycles = 0
        self._rejected_at = -math.inf
        self._last_out = None
        self._measured: tuple[tuple[float, ...], float] | None = None  # (position, monotonic)
        self._measurement_error: tuple[str, float] | None = None  # (reason, monotonic)
        self._conflict: str | None = None
        self._conflict_every = max(1, round(settings.control_rate_hz / CONFLICT_CHECK_HZ))
        self._in_position: bool | None = None
        self.mode = WAITING if settings.start_from == 'joint_states' else RUNNING
        goal_topic = 'tool_goal' if self.five_axis else 'pose_goal'
        first = (
            f'waiting for joint_states on {self.resolve_topic_name("joint_states")}'
            if self.mode == WAITING
            else 'commanding home'
        )
        self.get_logger().info(
            f'{settings.mechanism.name} head ({settings.axes}) at '
            f'{settings.control_rate_hz:g} Hz, home z {settings.mechanism.home_z:.6f} m, '
            f'goals on {self.resolve_topic_name(goal_topic)}; {first}'
        )

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> Settings:
        """Declare the schema, coercing start-up values; refuse unknown names and bad values."""
        overrides = self._parameter_overrides  # rclpy has no public accessor for them
        unknown = unknown_parameters(list(overrides))
        if unknown:
            raise ConfigError(unknown_message(unknown), parameter=unknown[0])
        for name, given in list(overrides.items()):
            if name in PARAMETERS:  # an integer for a double is fine; a wrong type is one line
                overrides[name] = Parameter(name, value=coerce(name, given.value))
        for name, spec in PARAMETERS.items():
            self.declare_parameter(name, spec.default, descriptor(name))
        return build_settings(self._current())

    def _current(self) -> dict[str, Any]:
        return {name: self.get_parameter(name).value for name in PARAMETERS}

    def _coerce_parameters(self, changed: list[Parameter]) -> list[Parameter]:
        """Turn integers given for doubles into doubles before rclpy checks the types."""
        out = []
        for p in changed:
            try:
                value = coerce(p.name, p.value) if p.name in PARAMETERS else p.value
                out.append(Parameter(p.name, value=value) if value is not p.value else p)
            except ConfigError:
                out.append(p)  # rclpy then refuses the type with its own message
        return out

    def _on_set_parameters(self, changed: list[Parameter]) -> SetParametersResult:
        """Validate a runtime change as a whole; never raises (a refusal says why)."""
        try:
            params = self._current()
            for p in changed:
                if p.name not in params:
                    raise ConfigError(unknown_message([p.name]), parameter=p.name)
                params[p.name] = coerce(p.name, p.value)
            settings = build_settings(params)
            if self.five_axis:
                problem = self.controller.configuration_problem(
                    settings.machine, *settings.five_axis_limits, settings.interpolation
                )
            else:
                problem = self.controller.configuration_problem(
                    settings.mechanism, settings.limits
                )
            if problem is not None:
                return SetParametersResult(successful=False, reason=problem)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        except Exception as exc:  # noqa: B902 - a parameter must never kill the node
            return SetParametersResult(successful=False, reason=f'refused: {exc!r}')
        self._staged = settings  # applied by the next control cycle, never mid-computation
        return SetParametersResult(successful=True)

    def _apply_staged(self) -> None:
        settings, self._staged = self._staged, None
        old = self._settings
        self._settings = settings
        if self.five_axis:
            self.controller.configure(
                settings.machine, *settings.five_axis_limits, settings.interpolation
            )
        else:
            self.controller.configure(settings.mechanism, settings.limits)
        self.controller.set_tracking(settings.tracking, settings.stream)
        if settings.control_rate_hz != old.control_rate_hz:
            self._last_start = None  # a new period: not a missed cycle
            self._period_s.clear()
            self._conflict_every = max(1, round(settings.control_rate_hz / CONFLICT_CHECK_HZ))
            self.controller.set_cycle_time(1.0 / settings.control_rate_hz)
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(1.0 / settings.control_rate_hz, self._on_cycle)
        if settings.diagnostics_rate_hz != old.diagnostics_rate_hz:
            self.destroy_timer(self._diag_timer)
            self._diag_timer = self.create_timer(
                1.0 / settings.diagnostics_rate_hz, self._publish_diagnostics
            )
        if (settings.command_out_type, settings.command_out_topic) != (
            old.command_out_type,
            old.command_out_topic,
        ):
            self._make_command_publisher()
        self.get_logger().info('parameters applied')

    def _make_command_publisher(self) -> None:
        if self._pub_command is not None:
            self.destroy_publisher(self._pub_command)
            self._pub_command = None
        kind = self._settings.command_out_type
        if kind == 'none':
            return
        msg_type = Float64MultiArray if kind == 'Float64MultiArray' else JointTrajectory
        self._pub_command = self.create_publisher(
            msg_type, self._settings.command_out_topic, QoSProfile(depth=10)
        )

    # ------------------------------------------------------------------ goals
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
            if self.mode == CONFLICT:
                raise conv.InvalidMessage(f'{self.mode}: {self._conflict}', limit='conflict')
            if self.mode == WAITING:
                topic = self.resolve_topic_name('joint_states')
                raise conv.InvalidMessage(
                    f'no command yet: {self.mode} on {topic}', limit='waiting'
                )
            if tool:
                goal = conv.tool_goal_from_pose(msg, machine_frame=self._settings.machine_frame)
            else:
                goal = conv.goal_from_pose(msg, base_frame=self._settings.base_frame)
            self.controller.submit(*goal, stamp_s=self._goal_time(msg))
        except conv.InvalidMessage as exc:
            self._rejected(self.controller.reject(str(exc), limit=exc.limit))
            return
        except GoalRejected as exc:
            self._rejected(exc)
            return
        self._publish_trajectory()

    def _now_ns(self) -> int:
        """Read the node's clock (ROS time, or sim time): the one place the node reads it."""
        return self.get_clock().now().nanoseconds

    def _clock_s(self, stamp_ns: int | None = None) -> float:
        """Return seconds on the node's clock since the node started (now, or at a stamp)."""
        ns = self._now_ns() if stamp_ns is None else stamp_ns
        return (ns - self._t0_ns) * 1e-9

    def _goal_time(self, msg: PoseStamped) -> float:
        """
        Return a goal's time on the node's clock: its stamp, or its arrival where that is wrong.

        A stamp that is zero, not later than the previous goal's, or further than
        ``stream.stamp_tolerance_s`` from the arrival time is replaced by the arrival time
        (WARN on /diagnostics and in the log, counted).
        """
        now = self._clock_s()
        stamp = msg.header.stamp
        t = self._clock_s(stamp.sec * 1_000_000_000 + stamp.nanosec)
        last = self._last_goal_time
        problem = None
        if stamp.sec == 0 and stamp.nanosec == 0:
            problem = 'zero'
        elif last is not None and t <= last:
            problem = f'not later than the previous goal ({t - last:+.6f} s)'
        elif abs(t - now) > self._settings.stamp_tolerance_s:
            problem = f'{t - now:+.3f} s from its arrival'
        if problem is not None:
            self.stamp_fallbacks += 1
            self._stamp_problem = (problem, time.monotonic())
            self.get_logger().warning(
                f'goal stamp {problem}: using its arrival time', throttle_duration_sec=1.0
            )
            t = now if last is None else max(now, last + 1e-6)
        self._last_goal_time = t
        return t

    def _publish_trajectory(self) -> None:
        if self._settings.command_out_type == 'JointTrajectory' and self.mode == RUNNING:
            samples = self.controller.sample(self._settings.trajectory_sample_period_s)
            self._pub_command.publish(
                conv.joint_trajectory_msg(
                    self._settings.joint_names, samples, stamp=self.get_clock().now().to_msg()
                )
            )

    def _rejected(self, exc: GoalRejected) -> None:
        self._rejected_at = time.monotonic()
        self.get_logger().warning(f'goal rejected: {exc}', throttle_duration_sec=1.0)
        self._publish_diagnostics()

    # ------------------------------------------------------------------ measured states
    def _on_joint_states(self, msg: JointState) -> None:
        """Check a measured state; start from it when waiting; never command a bad one."""
        try:
            position = conv.positions_from_joint_state(msg, self._settings.joint_names)
            if position is None:
                return  # another joint group's state
            waiting = self.mode == WAITING
            self.controller.check_measured(position, solve=False)
            if waiting:
                self.controller.start_at(position)
                self.mode = RUNNING
                self.get_logger().info(f'started at the measured joints {position}')
        except (conv.InvalidMessage, MeasurementRejected) as exc:
            self._measurement_error = (str(exc), time.monotonic())
            self._measured = None
            self.get_logger().error(f'joint_states refused: {exc}', throttle_duration_sec=1.0)
            return
        self._measured = (position, time.monotonic())

    def _fresh_measurement(self) -> tuple[float, ...] | None:
        m = self._measured
        if m is None or time.monotonic() - m[1] > MEASUREMENT_FRESH_S:
            return None
        return m[0]

    # ------------------------------------------------------------------ services
    def _on_hold(self, request, response):
        self.controller.hold('hold service')
        response.success, response.message = True, 'holding: goals refused until resume'
        return response

    def _on_resume(self, request, response):
        if self.mode == CONFLICT:
            others = self._other_publishers()
            if others:
                response.success = False
                response.message = f'still another publisher: {others}'
                return response
            self._resynchronise()
        self.controller.resume()
        response.success = True
        response.message = f'resumed ({self.mode})'
        return response

    def _on_home(self, request, response):
        try:
            if self.mode != RUNNING:
                raise GoalRejected(f'not commanding: {self.mode}', limit='waiting')
            self.controller.home()
        except GoalRejected as exc:
            response.success, response.message = False, str(exc)
            return response
        self._publish_trajectory()
        response.success, response.message = True, 'moving home'
        return response

    # ------------------------------------------------------------------ command conflicts
    def _command_topics(self) -> list[str]:
        topics = [self._pub_joints.topic_name]
        if self._pub_command is not None:
            topics.append(self._pub_command.topic_name)
        return topics

    def _other_publishers(self) -> str:
        """Name the other publishers on the command topics ('' when there are none)."""
        found = []
        for topic in self._command_topics():
            if self.count_publishers(topic) <= 1:
                continue
            infos = self.get_publishers_info_by_topic(topic)
            names = sorted(
                {
                    'a node not yet discovered'
                    if 'UNKNOWN' in i.node_name
                    else f'{i.node_namespace.rstrip("/")}/{i.node_name}'
                    for i in infos
                }
            )
            found.append(f'{topic} has {len(infos)} publishers ({", ".join(names)})')
        return '; '.join(found)

    def _check_conflict(self) -> None:
        others = self._other_publishers()
        if others and self.mode != CONFLICT:
            self.mode, self._conflict = CONFLICT, others
            self.controller.halt()
            self.get_logger().error(f'stopped commanding: {others}')
            self._publish_diagnostics()

    def _resynchronise(self) -> None:
        """After a conflict: restart from a fresh measurement, wait for one, or continue."""
        self._conflict = None
        measured = self._fresh_measurement()
        if measured is not None:
            try:
                self.controller.start_at(measured)
                self.mode = RUNNING
                return
            except MeasurementRejected as exc:
                self._measurement_error = (str(exc), time.monotonic())
        self.mode = WAITING if self._settings.start_from == 'joint_states' else RUNNING

    # ------------------------------------------------------------------ the cycle
    def _on_cycle(self) -> None:
        if not self.context.ok():  # shutting down: the publishers are gone
            return
        started = time.perf_counter()
        if self._last_start is not None:
            period = started - self._last_start
            self._period_s.append(period)
            if period > 1.5 / self._settings.control_rate_hz:
                self.missed_cycles += 1
        self._last_start = started
        if self._staged is not None:
            self._apply_staged()
        if self._cycle % self._conflict_every == 0:
            self._check_conflict()
        self._cycle += 1
        if self.mode != RUNNING:
            return
        now_ns = self._now_ns()  # one clock read: the controller's time and the stamps
        out = self.controller.step(now_s=self._clock_s(now_ns))
        if not self._publishable(out):
            if self._last_out is None:
                return
            out = self._last_out
        self._last_out = out
        self._publish_cycle(out, now_ns)
        self._compute_s.append(time.perf_counter() - started)

    def _publishable(self, out) -> bool:
        """
        Last line of defence: nothing non-finite or outside the joint bounds is published.

        The plans are checked before they start, so this never fires in normal operation; when
        it does, the last valid cycle is repeated and the head brakes.
        """
        values = out.state.position + out.state.velocity
        values += (out.psi, out.theta, out.z, out.x, out.y, out.phi)
        if not math.isfinite(math.fsum(values)):
            self.non_finite_cycles += 1
            return False
        for value, (lo, hi) in zip(out.state.position, self.controller.joints.bounds):
            if not lo - 1e-9 <= value <= hi + 1e-9:
                self.out_of_bounds_cycles += 1
                self.controller.hold(f'commanded {value:.9g} m outside [{lo:.9g}, {hi:.9g}] m')
                return False
        return True

    def _publish_cycle(self, out, now_ns: int) -> None:
        stamp = self._stamp
        stamp.sec, stamp.nanosec = divmod(now_ns, 1_000_000_000)
        frame = self._settings.base_frame
        names = self._settings.joint_names
        msgs = self._msgs  # reused every cycle: building messages costs more than the kinematics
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
        if self._settings.command_out_type == 'Float64MultiArray':
            self._pub_command.publish(
                conv.float64_array_msg(names, out.state.position, out=msgs['array'])
            )
        if self.five_axis:
            self._pub_tcp.publish(
                conv.pose_msg(
                    out.tip,
                    conv.quaternion_from_angles(out.psi, out.theta, out.phi),
                    frame_id=self._settings.machine_frame,
                    stamp=stamp,
                    out=msgs['tcp'],
                )
            )
            if self.controller.moves_completed != self._moves_reported:
                self._moves_reported = self.controller.moves_completed
                self._pub_deviation.publish(
                    Float64(data=float(self.controller.last_move_deviation_m))
                )
        if not out.moving:
            self._update_in_position()
        elif self._in_position:
            self._set_in_position(False)

    def _update_in_position(self) -> None:
        self._set_in_position(
            self.controller.in_position(
                self._settings.in_position_tolerance_m, self._fresh_measurement()
            )
        )

    def _set_in_position(self, value: bool) -> None:
        if value != self._in_position:
            self._in_position = value
            self._pub_in_position.publish(Bool(data=value))

    def timing(self) -> dict[str, float]:
        """Return per-cycle compute time and period over the last 2000 cycles (microseconds)."""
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
        if self.context.ok():
            self._pub_diag.publish(self.diagnostics_msg())

    def diagnostics_msg(self) -> DiagnosticArray:
        """Build the /diagnostics message for the state of now."""
        now = time.monotonic()
        ctl = self.controller
        out = self._last_out
        status = DiagnosticStatus(
            name=f'{self.get_name()}: spindle head', hardware_id=self.get_fully_qualified_name()
        )
        level = DiagnosticStatus.OK
        message = 'tracking' if (out and out.moving) else 'at rest'
        values = {
            'mode': self.mode,
            'pid': os.getpid(),
            'mechanism': ctl.mechanism.name,
            'goals_accepted': ctl.goals_accepted,
            'goals_rejected': ctl.goals_rejected,
            'measurements_rejected': ctl.measurements_rejected,
            'fk_failures': ctl.fk_failures,
            'holds': ctl.holds,
            'held': ctl.held,
            'cycles': self._cycle,
            'non_finite_cycles_suppressed': self.non_finite_cycles,
            'out_of_bounds_cycles_suppressed': self.out_of_bounds_cycles,
            'in_position': bool(self._in_position),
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
        measured = self._fresh_measurement()
        if measured is not None and out is not None:
            values['following_error_m'] = (
                f'{max(abs(a - b) for a, b in zip(out.state.position, measured)):.9g}'
            )
        values.update(ctl.stream_status(self._clock_s()))
        values['stamp_fallbacks'] = self.stamp_fallbacks
        brakes = ctl.tracker.brakes
        if brakes != self._last_brakes:
            self._last_brakes, self._brake_seen_at = brakes, now
            self.get_logger().warning(
                f'stream braked ({brakes} so far): it would not have stopped inside the stroke',
                throttle_duration_sec=1.0,
            )
        if now - self._brake_seen_at < REJECTION_HOLD_S and level == DiagnosticStatus.OK:
            level = DiagnosticStatus.WARN
            message = (
                f'stream braked to stay inside the stroke ({brakes} times): without '
                'look-ahead a stream running into the stroke end is stopped short'
            )
        stamp = self._stamp_problem
        if (
            stamp is not None
            and now - stamp[1] < REJECTION_HOLD_S
            and level == DiagnosticStatus.OK
        ):
            level, message = DiagnosticStatus.WARN, f'goal stamp {stamp[0]}: arrival time used'
        if ctl.pending_reason is not None:
            values['pending_parameters'] = ctl.pending_reason
            if level == DiagnosticStatus.OK:
                level, message = DiagnosticStatus.WARN, f'parameters staged: {ctl.pending_reason}'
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
        if ctl.held:
            level, message = max(level, DiagnosticStatus.WARN), f'holding: {ctl.last_hold_reason}'
        if self.mode == WAITING:
            level = DiagnosticStatus.WARN
            message = f'{WAITING} on {self.resolve_topic_name("joint_states")}: nothing commanded'
        if ctl.last_rejection is not None and now - self._rejected_at < REJECTION_HOLD_S:
            exc = ctl.last_rejection
            level, message = DiagnosticStatus.ERROR, f'goal rejected: {exc}'
            values.update(
                {'rejected_limit': exc.limit, 'rejected_leg': '' if exc.leg is None else exc.leg}
            )
        bad = self._measurement_error
        if bad is not None and now - bad[1] < REJECTION_HOLD_S:
            level, message = DiagnosticStatus.ERROR, f'joint_states refused: {bad[0]}'
            values['measurement_refused'] = bad[0]
        if self.mode == CONFLICT:
            level = DiagnosticStatus.ERROR
            message = f'not commanding, another publisher: {self._conflict} (resume when gone)'
        status.level, status.message = level, message
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [status]
        return msg


def main(args: list[str] | None = None) -> int:
    """Run ``prs3_node``; exit code 0 on SIGINT/SIGTERM, 2 for a refused configuration."""
    argv = sys.argv[1:] if args is None else list(args)
    return run('prs3_node', argv, Prs3Node)


if __name__ == '__main__':
    sys.exit(main())
