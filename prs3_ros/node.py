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

import array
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
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.service import Service
from rclpy.subscription import Subscription
from rclpy.timer import Timer
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64, Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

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
from .markers import head_geometry
from .realtime import make_realtime
from .runtime import run
from .timing import RingStats

#: How long a rejected goal or measurement keeps /diagnostics at ERROR unless a good one comes (s).
REJECTION_HOLD_S = 1.0
#: A measurement older than this is not used for resynchronising or for in_position (s).
MEASUREMENT_FRESH_S = 0.5
#: How often the command topics are checked for another publisher (Hz).
CONFLICT_CHECK_HZ = 50.0
#: A rejection or a conflict is on /diagnostics after the next cycle, but no more often than this
#: (a flood of bad goals costs the loop at most one extra /diagnostics per 10 ms) (ns).
DIAGNOSTICS_SOON_NS = 10_000_000
#: The control loop's status goes out with every this-many head statuses (1 Hz at 10 Hz).
LOOP_DIAGNOSTICS_EVERY = 10
#: The timing statistics the control loop's status reports.
TIMING_STATS = ('compute', 'period', 'diagnostics', 'markers')
#: A brake to rest before the commands stop (deactivate, shutdown, SIGINT/SIGTERM) is cut after
#: this long (s); from the limits of the configs it takes about 0.15 s.
BRAKE_TIMEOUT_S = 2.0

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
        configure: bool = True,
        **kwargs: Any,
    ) -> None:
        """
        Build the node; ``now_ns`` replaces its clock (tests drive cycles at their own times).

        ``configure=False`` declares the parameters only (the managed node builds the rest in
        its configure transition). Other keyword arguments go to rclpy's ``Node``
        (``context``, ``parameter_overrides``...).
        """
        super().__init__(node_name, **kwargs)
        if now_ns is not None:
            self._now_ns = now_ns
        self._built = False
        self._commanding = configure  # the managed node commands only while active
        self._declare_parameters()  # unknown names and wrong types: refused at start-up
        self.add_pre_set_parameters_callback(self._coerce_parameters)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        if configure:
            self._build(build_settings(self._current()))  # ConfigError: refused at start-up

    # ------------------------------------------------------------------ building and tearing down
    def _own(self, entity):
        """Remember an entity :meth:`_build` created, for :meth:`_teardown`; return it."""
        self._entities.append(entity)
        return entity

    def _make_publisher(self, *args, **kwargs):
        """Create a publisher of the head's outputs (the managed node: a lifecycle one)."""
        return self.create_publisher(*args, **kwargs)

    def _destroy_publisher(self, publisher) -> None:
        self.destroy_publisher(publisher)

    def _publisher(self, *args, **kwargs):
        """:meth:`_make_publisher`, remembered for :meth:`_teardown`."""
        return self._own(self._make_publisher(*args, **kwargs))

    def _teardown(self) -> None:
        """Destroy what :meth:`_build` created: the node is as after ``configure=False``."""
        # first: a timer event the executor queued before the timer was destroyed then finds
        # nothing to do (it would publish on a destroyed publisher)
        self._built = False
        if self._pub_command is not None:
            self._entities.append(self._pub_command)
            self._pub_command = None
        if self._pub_markers is not None and self._pub_markers not in self._entities:
            self._entities.append(self._pub_markers)
        if self._timer is not None and self._timer not in self._entities:
            self._entities.append(self._timer)
        for entity in reversed(self._entities):
            self._destroy(entity)
        self._entities = []
        self._timer = None

    def _destroy(self, entity) -> None:
        for kind, destroy in (
            (Publisher, self._destroy_publisher),
            (Subscription, self.destroy_subscription),
            (Service, self.destroy_service),
            (Timer, self.destroy_timer),
        ):
            if isinstance(entity, kind):
                destroy(entity)
                return

    def _build(self, settings: Settings) -> None:
        """Build the controller, the topics, the services and the cycle from ``settings``."""
        self._entities: list = []
        self._settings = settings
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
        self._cycle_s = 0.0  # node-clock seconds of the last cycle
        self._last_goal_time: float | None = None
        self.stamp_fallbacks = 0
        self._stamp_problem: tuple[str, float] | None = None
        self._last_brakes = 0
        self._brake_seen_at = -math.inf
        self._staged: Settings | None = None

        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._pub_joints = self._per_cycle_publisher(JointState, 'joint_commands')
        self._pub_offset = self._per_cycle_publisher(PoseStamped, 'parasitic_offset')
        self._pub_pose = self._per_cycle_publisher(PoseStamped, 'platform_pose')
        self._pub_diag = self._own(self.create_publisher(DiagnosticArray, '/diagnostics', qos))
        self._pub_markers = (
            self._publisher(MarkerArray, 'markers', qos)
            if settings.markers_rate_hz > 0.0
            else None
        )
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self._pub_in_position = self._publisher(Bool, 'in_position', latched)
        self._pub_command = None
        self._make_command_publisher()
        goals = QoSProfile(depth=100)
        self._own(self.create_subscription(PoseStamped, 'pose_goal', self._on_goal, goals))
        self._own(self.create_subscription(PoseStamped, 'tool_goal', self._on_tool_goal, goals))
        self._pub_tcp = (
            self._per_cycle_publisher(PoseStamped, 'tcp_pose') if self.five_axis else None
        )
        self._pub_deviation = (
            self._publisher(Float64, 'tcp_line_deviation', qos) if self.five_axis else None
        )
        self._moves_reported = 0
        self._own(self.create_subscription(JointState, 'joint_states', self._on_joint_states, qos))
        self._own(self.create_service(Trigger, '~/hold', self._on_hold))
        self._own(self.create_service(Trigger, '~/resume', self._on_resume))
        self._own(self.create_service(Trigger, '~/home', self._on_home))
        # the control cycle: a ROS timer (it follows /clock under use_sim_time); prs3_node spins
        # it on rclpy's EventsExecutor, which measured best (README, Speed)
        self._timer = self.create_timer(1.0 / settings.control_rate_hz, self._on_cycle)
        self._period_ns = round(1e9 / settings.control_rate_hz)
        self._prepare_messages()
        self._diag_status = DiagnosticStatus(
            name=f'{self.get_name()}: spindle head', hardware_id=self.get_fully_qualified_name()
        )
        self._diag_msg = DiagnosticArray(status=[self._diag_status])
        self._diag_pairs: dict[str, KeyValue] = {}
        self._loop_status = DiagnosticStatus(
            name=f'{self.get_name()}: control loop', hardware_id=self.get_fully_qualified_name()
        )
        self._loop_msg = DiagnosticArray(status=[self._loop_status])
        self._loop_pairs: dict[str, KeyValue] = {}
        self._diag_rounds = 0
        self._cycle = 0
        self._compute = RingStats(2000)  # per-cycle compute time (s)
        self._period = RingStats(2000)  # time between cycle starts (s)
        self._diag_cost = RingStats(200)  # building and publishing /diagnostics (s)
        self._diag_due = 0  # node-clock time (ns) of the next /diagnostics
        self._diag_soon = False  # a rejection or a conflict: publish after this cycle
        self._diag_last = 0
        self._diag_step: int | None = None  # the slice of /diagnostics due after this cycle
        self._marker_step: int | None = None  # the same for the markers
        self._marker_due = 0
        self._marker_cost = RingStats(200)
        self._marker_msg = None
        self._diag_timing: dict[str, float] = {}
        self._last_start = None
        self.commands_published = 0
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
        self.realtime = make_realtime(settings.realtime_priority)
        if self.realtime.problems:
            self.get_logger().warning(
                f'realtime_priority {settings.realtime_priority}: {self.realtime.summary}; '
                'see the README for the limits.conf lines'
            )
        goal_topic = 'tool_goal' if self.five_axis else 'pose_goal'
        first = (
            f'waiting for joint_states on {self.resolve_topic_name("joint_states")}'
            if self.mode == WAITING
            else 'commanding home'
        )
        self.get_logger().info(
            f'{settings.mechanism.name} head ({settings.axes}) at '
            f'{settings.control_rate_hz:g} Hz, home z {settings.mechanism.home_z:.6f} m, '
            f'goals on {self.resolve_topic_name(goal_topic)}; '
            + (first if self._commanding else 'configured, inactive')
        )
        self._built = True

    def _per_cycle_publisher(self, msg_type, topic: str):
        """
        Create a per-cycle publisher whose QoS are start-up parameters, ROS's own way.

        ``qos_overrides./<topic>.publisher.reliability:=best_effort`` (and ``depth``,
        ``history``, ``durability``); reliable, depth 10 by default, as ros2_control's subscribers
        expect. Each gets a profile of its own: rclpy writes the overrides into the one passed.
        """
        return self._publisher(
            msg_type,
            topic,
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
            qos_overriding_options=QoSOverridingOptions.with_default_policies(),
        )

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> None:
        """Declare the schema, coercing start-up values; refuse unknown names and wrong types."""
        overrides = self._parameter_overrides  # rclpy has no public accessor for them
        unknown = unknown_parameters(list(overrides))
        if unknown:
            raise ConfigError(unknown_message(unknown), parameter=unknown[0])
        for name, given in list(overrides.items()):
            if name in PARAMETERS:  # an integer for a double is fine; a wrong type is one line
                overrides[name] = Parameter(name, value=coerce(name, given.value))
        for name, spec in PARAMETERS.items():
            self.declare_parameter(name, spec.default, descriptor(name))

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
            ours = [p for p in changed if p.name in PARAMETERS]
            unknown = unknown_parameters([p.name for p in changed])
            if unknown:
                raise ConfigError(unknown_message(unknown), parameter=unknown[0])
            if not ours:  # rclpy's own (use_sim_time, qos_overrides.*): rclpy's business
                return SetParametersResult(successful=True)
            for p in ours:
                params[p.name] = coerce(p.name, p.value)
            settings = build_settings(params)
            if not self._built:  # the managed node, unconfigured: read at configure
                return SetParametersResult(successful=True)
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
            self._period.clear()
            self._conflict_every = max(1, round(settings.control_rate_hz / CONFLICT_CHECK_HZ))
            self.controller.set_cycle_time(1.0 / settings.control_rate_hz)
            self._period_ns = round(1e9 / settings.control_rate_hz)
            if self._timer is not None:  # else spin's loop takes the new period at once
                self.destroy_timer(self._timer)
                self._timer = self.create_timer(1.0 / settings.control_rate_hz, self._on_cycle)
        if (settings.base_frame, settings.machine_frame, settings.joint_names) != (
            old.base_frame,
            old.machine_frame,
            old.joint_names,
        ):
            self._prepare_messages()
        if (settings.markers_rate_hz > 0.0) != (self._pub_markers is not None):
            if self._pub_markers is None:
                self._pub_markers = self._make_publisher(MarkerArray, 'markers', 10)
            else:
                if self._pub_markers in self._entities:
                    self._entities.remove(self._pub_markers)
                self._destroy_publisher(self._pub_markers)
                self._pub_markers = None
                self._marker_step = None
        if (settings.command_out_type, settings.command_out_topic) != (
            old.command_out_type,
            old.command_out_topic,
        ):
            self._make_command_publisher()
        self.get_logger().info('parameters applied')

    def _make_command_publisher(self) -> None:
        if self._pub_command is not None:
            self._destroy_publisher(self._pub_command)
            self._pub_command = None
        kind = self._settings.command_out_type
        if kind == 'none':
            return
        msg_type = Float64MultiArray if kind == 'Float64MultiArray' else JointTrajectory
        self._pub_command = self._make_publisher(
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
            if not self._commanding:
                raise conv.InvalidMessage(
                    'inactive (managed node): activate it to command', limit='inactive'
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
            self._stamp_problem = (problem, now)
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
        self._rejected_at = self._clock_s()
        self.get_logger().warning(f'goal rejected: {exc}', throttle_duration_sec=1.0)
        self._diag_soon = True  # after the next cycle (a flood: see DIAGNOSTICS_SOON_S)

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
            self._measurement_error = (str(exc), self._clock_s())
            self._measured = None
            self.get_logger().error(f'joint_states refused: {exc}', throttle_duration_sec=1.0)
            return
        self._measured = (position, self._clock_s())

    def _fresh_measurement(self, now_s: float | None = None) -> tuple[float, ...] | None:
        """Return the last valid measurement if younger than MEASUREMENT_FRESH_S, else None."""
        m = self._measured
        now = self._clock_s() if now_s is None else now_s
        if m is None or now - m[1] > MEASUREMENT_FRESH_S:
            return None
        return m[0]

    def brake_to_rest(self, reason: str, timeout_s: float = BRAKE_TIMEOUT_S) -> bool:
        """
        Brake a moving head to rest within its limits, publishing every cycle of the stop.

        For every way the commands stop (deactivate, shutdown, SIGINT/SIGTERM): a drive that
        keeps the last command then holds a position at rest, not one it was passing at speed.
        Runs the cycles itself, at the control period, for at most ``timeout_s`` (a WARN when
        cut). The head holds afterwards (goals refused until resume). Returns True at rest.
        """
        if not (self._built and self._commanding and self.mode == RUNNING):
            return True
        if not self.controller.moving:
            return True
        self.controller.hold(reason)
        self.get_logger().info(f'{reason}: braking to rest')
        period = 1.0 / self._settings.control_rate_hz
        end = time.monotonic() + timeout_s
        while self.controller.moving and time.monotonic() < end and self.context.ok():
            started = time.monotonic()
            self._on_cycle()
            time.sleep(max(0.0, period - (time.monotonic() - started)))
        if self.controller.moving:
            self.get_logger().warning(
                f'{reason}: still moving after {timeout_s:g} s of braking; commands stop now'
            )
            return False
        return True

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
            if self.mode != RUNNING or not self._commanding:
                reason = self.mode if self._commanding else 'inactive'
                raise GoalRejected(f'not commanding: {reason}', limit='waiting')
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
            self._diag_soon = True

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
                self._measurement_error = (str(exc), self._clock_s())
        self.mode = WAITING if self._settings.start_from == 'joint_states' else RUNNING

    # ------------------------------------------------------------------ the cycle
    def _on_cycle(self) -> None:
        """One control cycle; then, in the time left, what may wait (conflicts, /diagnostics)."""
        if not self._built or not self.context.ok():  # torn down or shutting down
            return
        started = time.perf_counter()
        last = self._last_start
        if last is not None:
            period = started - last
            self._period.add(period)
            if period * self._settings.control_rate_hz > 1.5:
                self.missed_cycles += 1
        self._last_start = started
        if self._staged is not None:
            self._apply_staged()
        self._cycle += 1
        now_ns = self._now_ns()  # one clock read: the controller's time, stamps, diagnostics
        self._cycle_s = now_s = (now_ns - self._t0_ns) * 1e-9
        if self.mode == RUNNING and self._commanding:
            out = self.controller.step(now_s=now_s)
            if not self._publishable(out):
                out = self._last_out
            if out is not None:
                self._last_out = out
                self._publish_cycle(out, now_ns)
            self._compute.add(time.perf_counter() - started)
        # after the cycle's publishes, where they cannot delay a command
        if self._cycle % self._conflict_every == 0:
            self._check_conflict()
        if self._diag_step is not None:
            self._diag_slice(now_ns)
            return
        if self._marker_step is not None:
            self._marker_slice(now_ns)
            return
        due = now_ns >= self._diag_due
        if due or (self._diag_soon and now_ns - self._diag_last >= DIAGNOSTICS_SOON_NS):
            if due:  # the regular rate, whatever was published in between
                period = round(1e9 / self._settings.diagnostics_rate_hz)
                self._diag_due += period
                if self._diag_due <= now_ns:  # the first, or after a pause: from now on
                    self._diag_due = now_ns + period
            self._diag_soon = False
            self._diag_last = now_ns
            self._diag_step = 0
            self._diag_slice(now_ns)
        elif self._pub_markers is not None and now_ns >= self._marker_due:
            period = round(1e9 / self._settings.markers_rate_hz)
            self._marker_due += period
            if self._marker_due <= now_ns:  # the first, or after a pause: from now on
                self._marker_due = now_ns + period
            self._marker_step = 0
            self._marker_slice(now_ns)

    def _marker_slice(self, now_ns: int) -> None:
        """Build the RViz markers of the last cycle's state, or publish them (two cycles)."""
        started = time.perf_counter()
        if self._marker_step == 0:
            out = self._last_out
            if out is None:
                self._marker_step = None
                return
            geometry = head_geometry(
                self.controller.mechanism,
                out.state.position[-3:],  # the sliders (after X, Y in head_xy)
                (out.psi, out.theta, out.z, out.x, out.y, out.phi),
                self._settings.tool_offset,
            )
            stamp = TimeMsg()
            stamp.sec, stamp.nanosec = divmod(now_ns, 1_000_000_000)
            self._marker_msg = conv.marker_array_msg(
                geometry, frame_id=self._settings.base_frame, stamp=stamp
            )
            self._marker_step = 1
        else:
            if self.context.ok():
                self._pub_markers.publish(self._marker_msg)
            self._marker_step = None
        self._marker_cost.add(time.perf_counter() - started)

    def _diag_slice(self, now_ns: int) -> None:
        """
        Do one slice of a /diagnostics publication, one slice per cycle, each timed.

        The head's status is built, then published; every LOOP_DIAGNOSTICS_EVERY-th time the
        control loop's follows: one timing statistic per slice, its message, its publication.
        After consecutive cycles' publishes, so no cycle carries all of it.
        """
        started = time.perf_counter()
        step = self._diag_step
        if step == 0:
            self.diagnostics_msg(now_ns)
            self._diag_step = 1
        elif step == 1:
            if self.context.ok():
                self._pub_diag.publish(self._diag_msg)
            self._diag_rounds += 1
            self._diag_step = 2 if self._diag_rounds % LOOP_DIAGNOSTICS_EVERY == 1 else None
            self._diag_timing = {}
        elif step < 2 + len(TIMING_STATS):
            self._diag_timing.update(self.timing((TIMING_STATS[step - 2],)))
            self._diag_step = step + 1
        elif step == 2 + len(TIMING_STATS):
            self.loop_diagnostics_msg(now_ns, timing=self._diag_timing)
            self._diag_step = step + 1
        else:
            if self.context.ok():
                self._pub_diag.publish(self._loop_msg)
            self._diag_step = None
        self._diag_cost.add(time.perf_counter() - started)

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

    def _prepare_messages(self) -> None:
        """
        Build the per-cycle messages once; each cycle only writes numbers into them.

        Every header shares one stamp object (filled in place per cycle), names and frames are
        set here, and the position and velocity arrays are the messages' own ``array('d')``,
        overwritten element by element: no message, list or array is allocated per cycle.
        """
        s = self._settings
        self._stamp = stamp = TimeMsg()
        n = len(s.joint_names)
        joints = JointState()
        joints.header.stamp, joints.header.frame_id = stamp, s.base_frame
        joints.name = list(s.joint_names)
        joints.position = array.array('d', [0.0] * n)
        joints.velocity = array.array('d', [0.0] * n)
        self._joints_msg = joints
        self._offset_msg = conv.offset_msg(0.0, 0.0, 0.0, frame_id=s.base_frame, stamp=stamp)
        self._pose_msg = conv.pose_msg(
            (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), frame_id=s.base_frame, stamp=stamp
        )
        self._tcp_msg = conv.pose_msg(
            (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), frame_id=s.machine_frame, stamp=stamp
        )
        self._array_msg = conv.float64_array_msg(s.joint_names, [0.0] * n)
        self._array_msg.data = array.array('d', [0.0] * n)

    def _publish_cycle(self, out, now_ns: int) -> None:
        self._stamp.sec, self._stamp.nanosec = divmod(now_ns, 1_000_000_000)
        state = out.state
        joints = self._joints_msg
        position, velocity = joints.position, joints.velocity
        for i, v in enumerate(state.position):
            position[i] = v
        for i, v in enumerate(state.velocity):
            velocity[i] = v
        self._pub_joints.publish(joints)
        self.commands_published += 1
        half = 0.5 * out.phi
        offset = self._offset_msg.pose
        offset.position.x, offset.position.y = out.x, out.y
        offset.orientation.z, offset.orientation.w = math.sin(half), math.cos(half)
        self._pub_offset.publish(self._offset_msg)
        q = conv.quaternion_from_angles(out.psi, out.theta, out.phi)
        pose = self._pose_msg.pose
        pose.position.x, pose.position.y, pose.position.z = out.x, out.y, out.z
        o = pose.orientation
        o.x, o.y, o.z, o.w = q
        self._pub_pose.publish(self._pose_msg)
        if self._settings.command_out_type == 'Float64MultiArray':
            data = self._array_msg.data
            for i, v in enumerate(state.position):
                data[i] = v
            self._pub_command.publish(self._array_msg)
        if self.five_axis:
            tcp = self._tcp_msg.pose
            tcp.position.x, tcp.position.y, tcp.position.z = out.tip
            o = tcp.orientation
            o.x, o.y, o.z, o.w = q
            self._pub_tcp.publish(self._tcp_msg)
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
                self._settings.in_position_tolerance_m, self._fresh_measurement(self._cycle_s)
            )
        )

    def _set_in_position(self, value: bool) -> None:
        if value != self._in_position:
            self._in_position = value
            self._pub_in_position.publish(Bool(data=value))

    def timing(self, which: tuple[str, ...] = TIMING_STATS) -> dict[str, float]:
        """
        Return per-cycle compute time, period and /diagnostics slice cost, last samples (us).

        ``which``: the statistics to compute (each is a partition of up to 2000 samples).
        """
        out: dict[str, float] = {'missed_cycles': self.missed_cycles}
        stats = {
            'compute': self._compute,
            'period': self._period,
            'diagnostics': self._diag_cost,
            'markers': self._marker_cost,
        }
        for name in which:
            for key, value in stats[name].summary().items():
                out[f'{name}_{key}_us'] = value * 1e6
        return out

    # ------------------------------------------------------------------ diagnostics
    def loop_diagnostics_msg(
        self, now_ns: int | None = None, *, timing: dict[str, float] | None = None
    ) -> DiagnosticArray:
        """
        Build the control loop's /diagnostics (status ``<node>: control loop``), reused.

        Compute time, period and /diagnostics slice cost (p50, p99, max over the last samples),
        late cycles (a period over 1.5 control periods) since start and among the last 2000 (WARN
        above 1 %), and the scheduling obtained (``realtime_priority``). ``timing``: what
        :meth:`timing` returns, gathered beforehand (one statistic per cycle), else computed here.
        """
        now_ns = self._now_ns() if now_ns is None else now_ns
        timing = self.timing() if timing is None else timing
        recent = self._period.count_above(1.5 / self._settings.control_rate_hz)
        window = max(1, len(self._period))
        values = {k: f'{v:.1f}' if isinstance(v, float) else v for k, v in timing.items()}
        values.update(
            {
                'cycles': self._cycle,
                'late_cycles_recent': f'{recent} of {window}',
                'rate_hz': f'{self._settings.control_rate_hz:g}',
                'realtime': self.realtime.summary,
            }
        )
        status = self._loop_status
        if recent > 0.01 * window:
            status.level = DiagnosticStatus.WARN
            status.message = (
                f'{recent} of the last {window} cycles late (> 1.5 periods): see realtime_priority'
            )
        else:
            status.level, status.message = DiagnosticStatus.OK, 'on time'
        status.values = self._key_values(values, self._loop_pairs)
        msg = self._loop_msg
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now_ns, 1_000_000_000)
        return msg

    @staticmethod
    def _key_values(values: dict, pairs: dict) -> list:
        """Return KeyValues for ``values``, one object per key reused from ``pairs``."""
        kvs = []
        for k, v in values.items():
            kv = pairs.get(k)
            if kv is None:
                kv = pairs[k] = KeyValue(key=k)
            kv.value = v if isinstance(v, str) else str(v)
            kvs.append(kv)
        return kvs

    def diagnostics_msg(self, now_ns: int | None = None) -> DiagnosticArray:
        """
        Build the head's /diagnostics (status ``<node>: spindle head``) at ``now_ns``.

        ``now_ns``: the clock, read once, by default. The message and its KeyValues are the
        node's own, reused: copy what you keep.
        """
        now_ns = self._now_ns() if now_ns is None else now_ns
        now = (now_ns - self._t0_ns) * 1e-9  # node-clock seconds, as every hold below
        ctl = self.controller
        out = self._last_out
        status = self._diag_status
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
            'non_finite_cycles_suppressed': self.non_finite_cycles,
            'out_of_bounds_cycles_suppressed': self.out_of_bounds_cycles,
            'in_position': bool(self._in_position),
        }
        if out is not None:
            jac = ctl.last_jacobian  # the last cycle's, one Newton step from its pose at most
            cond = (
                ctl.mechanism.condition_of(jac)
                if jac is not None
                else ctl.mechanism.condition_number(out.psi, out.theta, out.z)
            )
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
        measured = self._fresh_measurement(now)
        if measured is not None and out is not None:
            values['following_error_m'] = (
                f'{max(abs(a - b) for a, b in zip(out.state.position, measured)):.9g}'
            )
        values.update(ctl.stream_status((now_ns - self._t0_ns) * 1e-9))
        values['stamp_fallbacks'] = self.stamp_fallbacks
        brakes = ctl.tracker.brakes
        cause, why = ctl.tracker.last_brake or ('', '')
        braked = (
            f'stream braked, {why} ({brakes} times)'
            if cause == 'limits'
            else f'stream braked to stay inside the stroke, {why} ({brakes} times): without '
            'look-ahead a stream running into the stroke end is stopped short'
        )
        if brakes != self._last_brakes:
            self._last_brakes, self._brake_seen_at = brakes, now
            self.get_logger().warning(braked, throttle_duration_sec=1.0)
        if now - self._brake_seen_at < REJECTION_HOLD_S and level == DiagnosticStatus.OK:
            level, message = DiagnosticStatus.WARN, braked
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
        if not self._commanding:
            level, message = DiagnosticStatus.OK, 'inactive (managed node): nothing commanded'
        elif self.mode == WAITING:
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
        status.values = self._key_values(values, self._diag_pairs)
        msg = self._diag_msg
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now_ns, 1_000_000_000)
        return msg


def main(args: list[str] | None = None) -> int:
    """Run ``prs3_node``; exit code 0 on SIGINT/SIGTERM, 2 for a refused configuration."""
    argv = sys.argv[1:] if args is None else list(args)
    return run('prs3_node', argv, Prs3Node, on_stop=stop_motion)


def stop_motion(node: Prs3Node) -> None:
    """After SIGINT/SIGTERM: brake a moving head to rest before the node goes."""
    node.brake_to_rest('SIGINT/SIGTERM')


if __name__ == '__main__':
    sys.exit(main())
