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
``prs3_node``: the rclpy binding of the ROS-free controllers.

:class:`~prs3_ros.controller.SpindleHeadController` (``axes: head``) and
:class:`~prs3_ros.five_axis.FiveAxisController` (``axes: head_xy``), built from the parameters
(:mod:`prs3_ros.config`). Callbacks convert messages (:mod:`prs3_ros.conversions`) and delegate;
what the statuses say is :mod:`prs3_ros.status`'s, goal stamps :mod:`prs3_ros.stamps`'.

Subscribes ``pose_goal`` (head) or ``tool_goal`` (head_xy), both PoseStamped, and ``joint_states``;
publishes every control cycle ``joint_commands`` (JointState), ``parasitic_offset`` and
``platform_pose`` (PoseStamped), in head_xy also ``tcp_pose``, optionally a ros2_control command
(Float64MultiArray or JointTrajectory), ``in_position`` (latched Bool) and ``/diagnostics``.
Services ``~/hold``, ``~/resume`` and ``~/home`` (std_srvs/Trigger). All topics but
``/diagnostics`` are relative, so a namespace can hold several heads.

What it commands first: with ``start_from: joint_states`` (default) nothing, until a valid
measured state arrives, then that state at rest; with ``home`` the home pose at once. A second
publisher on its command topics (another head node, a ``ros2 topic pub``) stops its commands with
an ERROR until the other is gone and ``resume`` is called. SIGINT and SIGTERM brake a moving head
to rest before the node exits.
"""

from __future__ import annotations

import os
import sys
import time
from typing import Any, Callable

from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterNotDeclaredException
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
from .config import build_settings, Settings
from .controller import GoalRejected, MeasurementRejected, SpindleHeadController
from .five_axis import FiveAxisController
from .inbox import GoalBudget, GoalInbox
from .kinematics import SINGULARITY_CONDITION_THRESHOLD
from .markers import head_geometry
from .parameters import coerce, ConfigError, PARAMETERS, unknown_message, unknown_parameters
from .realtime import make_realtime
from .runtime import run
from .stamps import GoalStamps
from .status import head_status, HeadSnapshot, loop_status, LoopSnapshot, Refusal
from .throttle import LogThrottle
from .timing import RingStats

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
TIMING_STATS = ('compute', 'goals', 'period', 'diagnostics', 'markers')
#: A brake to rest before the commands stop (deactivate, shutdown, SIGINT/SIGTERM) is cut after
#: this long (s); from the limits of the configs it takes about 0.15 s.
BRAKE_TIMEOUT_S = 2.0
#: Most goals one cycle takes (a 5 kHz flood brings 10 a cycle at 500 Hz); older ones are dropped.
GOALS_PER_CYCLE = 16
#: Share of the control periods that taking goals in may use on average (inbox.GoalBudget): a
#: costlier cycle leaves the goals of the next ones waiting until it is paid back.
GOAL_SHARE = 0.5
#: Least time between two WARN/ERROR lines of one kind (refused goals, stamps, a flood) (s).
LOG_THROTTLE_S = 1.0
#: Parameters whose change waits until the head is at rest; every other applies at once.
AT_REST_PREFIXES = ('mechanism.', 'limits.', 'machine.', 'interpolation', 'control_rate_hz')

WAITING, RUNNING, CONFLICT = 'waiting for joint_states', 'running', 'command conflict'


class UnknownParameter(ParameterNotDeclaredException):
    """A runtime change of a parameter the node does not have, with the nearest known name."""

    def __init__(self, names: list[str]) -> None:
        super().__init__(names)
        self.message = unknown_message(names)

    def __str__(self) -> str:
        """Say which names are unknown and what was probably meant (the service's reason)."""
        return self.message


def waits_for_rest(name: str) -> bool:
    """Tell whether a change of parameter ``name`` applies only with the head at rest."""
    return name.startswith(AT_REST_PREFIXES)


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
        # cycles paced by the wall clock that goal handling's cost is measured on (not a test's)
        self._paced = now_ns is None
        self._built = False
        self._commanding = configure  # the managed node commands only while active
        self._validated: Settings | None = None
        self._declare_parameters()  # unknown names and wrong types: refused at start-up
        self.add_pre_set_parameters_callback(self._coerce_parameters)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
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
        for entity in (self._pub_command, self._pub_markers, self._timer):
            if entity is not None and entity not in self._entities:
                self._entities.append(entity)
        self._pub_command = self._pub_markers = self._timer = None
        for entity in reversed(self._entities):
            for kind, destroy in (
                (Publisher, self._destroy_publisher),
                (Subscription, self.destroy_subscription),
                (Service, self.destroy_service),
                (Timer, self.destroy_timer),
            ):
                if isinstance(entity, kind):
                    destroy(entity)
                    break
        self._entities = []

    def _build(self, settings: Settings) -> None:
        """Build the controller, the topics, the services and the cycle from ``settings``."""
        self._entities: list = []
        self._settings = settings
        self.five_axis = settings.five_axis
        kind = FiveAxisController if self.five_axis else SpindleHeadController
        self.controller = kind.from_settings(settings)
        self._applied = self.controller.configurations_applied
        # times handed to the controller: seconds on the node's clock (ROS time, or sim time with
        # use_sim_time) from this origin, exact to the nanosecond
        self._t0_ns = self._now_ns()
        self._cycle_s = 0.0  # node-clock seconds of the last cycle
        self._stamps = GoalStamps(tolerance_s=settings.stamp_tolerance_s)
        self._inbox = GoalInbox(per_cycle=GOALS_PER_CYCLE)
        self._goal_budget = GoalBudget(GOAL_SHARE if self._paced else None)
        self._log_throttle = LogThrottle(LOG_THROTTLE_S)
        self._goal_cost = RingStats(2000)  # taking in one cycle's goals (s)
        self._last_brakes = 0
        self._brake_seen_at = -1e300
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._pub_joints = self._per_cycle_publisher(JointState, 'joint_commands')
        self._pub_offset = self._per_cycle_publisher(PoseStamped, 'parasitic_offset')
        self._pub_pose = self._per_cycle_publisher(PoseStamped, 'platform_pose')
        diagnostics = self.create_publisher(conv.DiagnosticArray, '/diagnostics', qos)
        self._pub_diag = self._own(diagnostics)
        self._pub_markers = None
        self._make_markers_publisher()
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self._pub_in_position = self._publisher(Bool, 'in_position', latched)
        self._pub_command = None
        self._make_command_publisher()
        goals = QoSProfile(depth=100)
        # raw: a goal stays its serialized bytes until a cycle takes it (decoded then into plain
        # values, by conversions.pose_fields_from_cdr): rclpy's conversion into a Python message
        # costs about 40 us, for every goal of a flood, the dropped ones too
        self._own(
            self.create_subscription(PoseStamped, 'pose_goal', self._on_goal, goals, raw=True)
        )
        self._own(
            self.create_subscription(PoseStamped, 'tool_goal', self._on_tool_goal, goals, raw=True)
        )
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
        self._timer = None
        self._retime(settings.control_rate_hz)
        self._messages = self._cycle_messages(settings)
        full = self.get_fully_qualified_name()
        self._diag = conv.DiagnosticsMessage(f'{full}: spindle head', full)
        self._loop_diag = conv.DiagnosticsMessage(f'{full}: control loop', full)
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
        self._rejection: Refusal | None = None
        self._last_out = None
        self._measured: tuple[tuple[float, ...], float] | None = None  # (position, node-clock s)
        self._measurement_refusal: Refusal | None = None
        self._conflict: str | None = None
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

    @staticmethod
    def _cycle_messages(settings: Settings) -> conv.CycleMessages:
        return conv.CycleMessages(
            settings.joint_names,
            base_frame=settings.base_frame,
            machine_frame=settings.machine_frame,
        )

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

    def _make_markers_publisher(self) -> None:
        """Create or destroy the markers publisher as ``markers_rate_hz`` asks."""
        wanted = self._settings.markers_rate_hz > 0.0
        if wanted and self._pub_markers is None:
            qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
            self._pub_markers = self._make_publisher(MarkerArray, 'markers', qos)
        elif not wanted and self._pub_markers is not None:
            if self._pub_markers in self._entities:
                self._entities.remove(self._pub_markers)
            self._destroy_publisher(self._pub_markers)
            self._pub_markers = None
            self._marker_step = None

    def _retime(self, rate_hz: float) -> None:
        """Run the control cycle at ``rate_hz`` from now on."""
        self._rate_hz = rate_hz
        self._period_ns = round(1e9 / rate_hz)
        self._conflict_every = max(1, round(rate_hz / CONFLICT_CHECK_HZ))
        self._last_start = None  # a new period: not a missed cycle
        if hasattr(self, '_period'):
            self._period.clear()
        if self._timer is not None:
            self.destroy_timer(self._timer)
        self._timer = self.create_timer(1.0 / rate_hz, self._on_cycle)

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
            self.declare_parameter(name, spec.default, conv.parameter_descriptor(spec))

    def _current(self) -> dict[str, Any]:
        return {name: self.get_parameter(name).value for name in PARAMETERS}

    def _coerce_parameters(self, changed: list[Parameter]) -> list[Parameter]:
        """
        Turn integers given for doubles into doubles before rclpy checks the types.

        A name the node does not have is refused here with the nearest known one (rclpy's own
        refusal would say only 'Invalid access to undeclared parameter(s)').
        """
        unknown = unknown_parameters([p.name for p in changed])
        if unknown:
            raise UnknownParameter(unknown)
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
        self._validated = None
        try:
            params = self._current()
            ours = [p for p in changed if p.name in PARAMETERS]
            if not ours:  # rclpy's own (use_sim_time, qos_overrides.*): rclpy's business
                return SetParametersResult(successful=True)
            for p in ours:
                params[p.name] = coerce(p.name, p.value)
            settings = build_settings(params)
            if not self._built:  # the managed node, unconfigured: read at configure
                return SetParametersResult(successful=True)
            problem = self.controller.settings_problem(settings)
            if problem is not None:
                return SetParametersResult(successful=False, reason=problem)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        except Exception as exc:  # noqa: B902 - a parameter must never kill the node
            return SetParametersResult(successful=False, reason=f'refused: {exc!r}')
        self._validated = settings  # committed by _after_set_parameters
        # (a reason on success is dropped by rclpy: the log and /diagnostics say what waits)
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, changed: list[Parameter]) -> None:
        """Commit what :meth:`_on_set_parameters` validated (between two cycles)."""
        settings, self._validated = self._validated, None
        if settings is None or not self._built:
            return
        old, self._settings = self._settings, settings
        if (settings.base_frame, settings.machine_frame, settings.joint_names) != (
            old.base_frame,
            old.machine_frame,
            old.joint_names,
        ):
            self._messages = self._cycle_messages(settings)
        if (settings.command_out_type, settings.command_out_topic) != (
            old.command_out_type,
            old.command_out_topic,
        ):
            self._make_command_publisher()
        self._make_markers_publisher()
        self._stamps.tolerance_s = settings.stamp_tolerance_s
        ours = sorted(p.name for p in changed if p.name in PARAMETERS)
        staged = any(waits_for_rest(name) for name in ours)
        if self.controller.apply_settings(settings, staged_part_changed=staged):
            self._applied = self.controller.configurations_applied
            self._settings_applied()
            self.get_logger().info(f'parameters applied: {", ".join(ours)}')
            return
        later = [name for name in ours if waits_for_rest(name)]
        now = [name for name in ours if not waits_for_rest(name)]
        self.get_logger().info(
            f'parameters staged: {", ".join(later)} apply when the head is at rest '
            f'({self.controller.pending_reason})'
            + (f'; applied now: {", ".join(now)}' if now else '')
        )

    def _settings_applied(self) -> None:
        """Follow the control period of a configuration the controller took."""
        rate = 1.0 / self.controller.cycle_time_s
        if rate != self._rate_hz:
            self._retime(rate)

    # ------------------------------------------------------------------ goals
    def _on_goal(self, msg: bytes | PoseStamped) -> None:
        """Take a pose goal in, serialized or not (constant time: the next cycle works it off)."""
        self._inbox.put((msg, False, self._now_ns()))

    def _on_tool_goal(self, msg: bytes | PoseStamped) -> None:
        """Take a tool goal in, serialized or not (constant time: the next cycle works it off)."""
        self._inbox.put((msg, True, self._now_ns()))

    def _take_goals(self) -> None:
        """
        Work off the goals since the last cycle: convert, check, hand them to the controller.

        All at once (:meth:`~prs3_ros.controller.ControllerBase.submit_many`: a goal planned to
        rest supersedes the ones before it, a stream's setpoints all feed its fit); a flood is
        thinned to the newest :data:`GOALS_PER_CYCLE`, counted, with a WARN.
        """
        items = self._inbox.take()
        if self._inbox.last_dropped:
            self._log_throttled(
                'flood',
                f'goal flood: {self._inbox.last_dropped} goals dropped in one cycle (the newest '
                f'{GOALS_PER_CYCLE} taken; {self._inbox.dropped} so far)',
            )
        goals = []
        for msg, tool, arrival_ns in items:
            try:
                # as the raw subscription hands it over (bytes), or a message handed over in
                # process
                fields = conv.pose_fields_of(msg)
                goals.append(
                    (self._convert(fields, tool=tool), self._goal_time(fields, arrival_ns))
                )
            except conv.InvalidMessage as exc:
                self._rejected(self.controller.reject(str(exc), limit=exc.limit))
        if not goals:
            return
        accepted = False
        for result in self.controller.submit_many(goals):
            if isinstance(result, GoalRejected):
                self._rejected(result)
            else:
                accepted = True
        if accepted:
            self._publish_trajectory()

    def _convert(self, fields: tuple, *, tool: bool) -> tuple:
        """Return a goal's values for the controller; InvalidMessage says why it cannot be one."""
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
            return conv.tool_goal_from_fields(fields, machine_frame=self._settings.machine_frame)
        return conv.goal_from_fields(fields, base_frame=self._settings.base_frame)

    def _now_ns(self) -> int:
        """Read the node's clock (ROS time, or sim time): the one place the node reads it."""
        return self.get_clock().now().nanoseconds

    def _clock_s(self, stamp_ns: int | None = None) -> float:
        """Return seconds on the node's clock since the node started (now, or at a stamp)."""
        ns = self._now_ns() if stamp_ns is None else stamp_ns
        return (ns - self._t0_ns) * 1e-9

    def _goal_time(self, fields: tuple, arrival_ns: int) -> float:
        """Return a goal's time on the node's clock: its stamp, or its arrival where that fails."""
        sec, nanosec = fields[0], fields[1]
        given = None
        if sec or nanosec:
            given = self._clock_s(sec * 1_000_000_000 + nanosec)
        t, problem = self._stamps.time_of(given, self._clock_s(arrival_ns))
        if problem is not None:
            self._log_throttled('stamp', f'goal stamp {problem}')
        return t

    def _publish_trajectory(self) -> None:
        if self._settings.command_out_type == 'JointTrajectory' and self.mode == RUNNING:
            samples = self.controller.sample(self._settings.trajectory_sample_period_s)
            self._pub_command.publish(
                conv.joint_trajectory_msg(
                    self._settings.joint_names, samples, stamp=self.get_clock().now().to_msg()
                )
            )

    def _log_throttled(self, kind: str, text: str, *, error: bool = False) -> None:
        """
        Log a WARN (ERROR) of ``kind`` at most once per :data:`LOG_THROTTLE_S`.

        The line says how many were held back. Decided before rclpy's logger is called, which
        costs up to 1 ms a call even when its own throttle drops the line (see
        :mod:`prs3_ros.throttle`).
        """
        more = self._log_throttle.suffix(kind)
        if more is None:
            return
        if error:  # two call sites: rclpy refuses two severities from one
            self.get_logger().error(text + more)
        else:
            self.get_logger().warning(text + more)

    def _rejected(self, exc: GoalRejected) -> None:
        if exc.limit == 'held':  # expected while the head holds: counted, not an error
            return
        self._rejection = Refusal(str(exc), self._clock_s(), exc.limit, exc.leg)
        self._log_throttled('rejected', f'goal rejected: {exc}')
        self._diag_soon = True  # after the next cycle (a flood: see DIAGNOSTICS_SOON_NS)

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
            self._measurement_refusal = Refusal(str(exc), self._clock_s())
            self._measured = None
            self._log_throttled('joint_states', f'joint_states refused: {exc}', error=True)
            return
        self._measured = (position, self._clock_s())

    def _fresh_measurement(self, now_s: float | None = None) -> tuple[float, ...] | None:
        """Return the last valid measurement if younger than MEASUREMENT_FRESH_S, else None."""
        m = self._measured
        now = self._clock_s() if now_s is None else now_s
        if m is None or now - m[1] > MEASUREMENT_FRESH_S:
            return None
        return m[0]

    # ------------------------------------------------------------------ services and stopping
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
        end = time.monotonic() + timeout_s
        while self.controller.moving and time.monotonic() < end and self.context.ok():
            started = time.monotonic()
            self._on_cycle()
            time.sleep(max(0.0, 1.0 / self._rate_hz - (time.monotonic() - started)))
        if self.controller.moving:
            self.get_logger().warning(
                f'{reason}: still moving after {timeout_s:g} s of braking; commands stop now'
            )
            return False
        return True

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
                self._measurement_refusal = Refusal(str(exc), self._clock_s())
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
            if period * self._rate_hz > 1.5:
                self.missed_cycles += 1
        self._last_start = started
        self._cycle += 1
        now_ns = self._now_ns()  # one clock read: the controller's time, stamps, diagnostics
        self._cycle_s = now_s = (now_ns - self._t0_ns) * 1e-9
        ctl = self.controller
        pending = len(self._inbox) > 0
        if self._goal_budget.ready(pending) and pending:
            cpu, plans = time.thread_time(), ctl.plans_tried
            self._take_goals()
            self._goal_cost.add(time.perf_counter() - started)
            # the budget books takes that planned a goal to rest (a stream's setpoints are never
            # held back: they feed its fit, and a stream at the servo rate would overflow the
            # inbox), and the work itself (this thread's CPU time: a preemption or a wait for
            # the GIL inside the take is not goal handling)
            cost = time.thread_time() - cpu if ctl.plans_tried != plans else 0.0
            periods = cost * self._rate_hz
            wait = self._goal_budget.spent(periods)
            if wait:
                self._log_throttled(
                    'goal_budget',
                    f'goal handling took {cost * 1e3:.2f} ms of CPU ({periods:.1f} control '
                    'periods): '
                    f'the next {wait} cycles leave goals waiting '
                    f'({self._goal_budget.deferred} cycles so far)',
                )
        if self.mode == RUNNING and self._commanding:
            out = ctl.step(now_s=now_s)
            if not ctl.check_output(out):
                out = self._last_out
            if out is not None:
                self._last_out = out
                self._publish_cycle(out, now_ns)
            self._compute.add(time.perf_counter() - started)
        if ctl.configurations_applied != self._applied:  # a staged change applied at rest
            self._applied = ctl.configurations_applied
            self.get_logger().info('staged parameters applied (the head is at rest)')
            self._settings_applied()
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

    def _publish_cycle(self, out, now_ns: int) -> None:
        """Write the cycle's numbers into its messages (serialized: no conversion); publish."""
        messages = self._messages
        array_out = self._settings.command_out_type == 'Float64MultiArray'
        messages.fill(out, now_ns, commands=array_out)
        self._pub_joints.publish(messages.joints_out)
        self.commands_published += 1
        self._pub_offset.publish(messages.offset_out)
        self._pub_pose.publish(messages.pose_out)
        if array_out:
            self._pub_command.publish(messages.commands_out)
        if self.five_axis:
            self._pub_tcp.publish(messages.tcp_out)
            if self.controller.moves_completed != self._moves_reported:
                self._moves_reported = self.controller.moves_completed
                self._pub_deviation.publish(
                    Float64(data=float(self.controller.last_move_deviation_m))
                )
        if not out.moving:
            self._set_in_position(
                self.controller.in_position(
                    self._settings.in_position_tolerance_m, self._fresh_measurement(self._cycle_s)
                )
            )
        elif self._in_position:
            self._set_in_position(False)

    def _set_in_position(self, value: bool) -> None:
        if value != self._in_position:
            self._in_position = value
            self._pub_in_position.publish(Bool(data=value))

    # ------------------------------------------------------------------ diagnostics and markers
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
            stamp = conv.TimeMsg()
            conv.set_stamp(stamp, now_ns)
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
                self._pub_diag.publish(self._diag.msg)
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
                self._pub_diag.publish(self._loop_diag.msg)
            self._diag_step = None
        self._diag_cost.add(time.perf_counter() - started)

    def timing(self, which: tuple[str, ...] = TIMING_STATS) -> dict[str, float]:
        """
        Return the loop's figures: goals taken in and dropped, per-cycle costs (us).

        ``which``: the statistics to compute (each is a partition of up to 2000 samples).
        """
        inbox = self._inbox
        out: dict[str, float] = {
            'missed_cycles': self.missed_cycles,
            'goals_received': inbox.received,
            'goals_taken': inbox.taken,
            'goals_dropped': inbox.dropped,
            'goals_superseded': self.controller.goals_superseded,
            'goal_cycles_deferred': self._goal_budget.deferred,
        }
        stats = {
            'compute': self._compute,
            'goals': self._goal_cost,
            'period': self._period,
            'diagnostics': self._diag_cost,
            'markers': self._marker_cost,
        }
        for name in which:
            for key, value in stats[name].summary().items():
                out[f'{name}_{key}_us'] = value * 1e6
        return out

    def loop_diagnostics_msg(
        self, now_ns: int | None = None, *, timing: dict[str, float] | None = None
    ) -> conv.DiagnosticArray:
        """
        Build the control loop's /diagnostics (status ``<node>: control loop``), reused.

        ``timing``: what :meth:`timing` returns, gathered beforehand (one statistic per cycle),
        else computed here.
        """
        now_ns = self._now_ns() if now_ns is None else now_ns
        snapshot = LoopSnapshot(
            cycles=self._cycle,
            late_recent=self._period.count_above(1.5 / self._rate_hz),
            window=len(self._period),
            rate_hz=self._rate_hz,
            realtime=self.realtime.summary,
            timing=self.timing() if timing is None else timing,
        )
        return self._loop_diag.fill(loop_status(snapshot), now_ns)

    def head_snapshot(self, now_ns: int | None = None) -> HeadSnapshot:
        """Gather what the head's status is made of, at ``now_ns`` (the clock, by default)."""
        now_ns = self._now_ns() if now_ns is None else now_ns
        now = (now_ns - self._t0_ns) * 1e-9
        ctl = self.controller
        out = self._last_out
        tracker = ctl.tracker
        if tracker.brakes != self._last_brakes:
            self._last_brakes, self._brake_seen_at = tracker.brakes, now
            cause, why = tracker.last_brake
            self._log_throttled(
                'brake', f'stream braked ({cause}): {why} ({tracker.brakes} so far)'
            )
        stamp = self._stamps.last_problem
        five = None
        if self.five_axis:
            deviation = ctl.last_move_deviation_m
            five = {
                'interpolation': ctl.interpolation,
                'tip_m': ' '.join(f'{v:.9g}' for v in out.tip) if out is not None else '',
                'moves_completed': ctl.moves_completed,
                'last_move_line_deviation_m': '' if deviation is None else f'{deviation:.9g}',
                'last_tool_limit_scale': f'{ctl.last_limit_scale:.4g}',
            }
        return HeadSnapshot(
            now_s=now,
            mode=self.mode,
            commanding=self._commanding,
            joint_states_topic=self.resolve_topic_name('joint_states'),
            counters={
                'pid': os.getpid(),
                'mechanism': ctl.mechanism.name,
                'goals_accepted': ctl.goals_accepted,
                'goals_rejected': ctl.goals_rejected,
                'measurements_rejected': ctl.measurements_rejected,
                'fk_failures': ctl.fk_failures,
                'holds': ctl.holds,
                'held': ctl.held,
                'non_finite_cycles_suppressed': ctl.non_finite_cycles,
                'out_of_bounds_cycles_suppressed': ctl.out_of_bounds_cycles,
                'in_position': bool(self._in_position),
                'commands_published': self.commands_published,
            },
            output=out,
            condition_number=None if out is None else ctl.condition_number(out),
            singular_above=SINGULARITY_CONDITION_THRESHOLD,
            near_limits=() if out is None else tuple(ctl.near_limits(out)),
            measured=self._fresh_measurement(now),
            stream=ctl.stream_status(now),
            stamp_fallbacks=self._stamps.fallbacks,
            stamp_problem=None if stamp is None else Refusal(*stamp),
            stamps_corrected=self._stamps.corrected,
            stamp_clock=None
            if self._stamps.offset_s is None
            else (self._stamps.offset_s, self._stamps.drift_ppm),
            brake=None
            if tracker.last_brake is None
            else (tracker.brakes, *tracker.last_brake, self._brake_seen_at),
            pending_reason=ctl.pending_reason,
            five_axis=five,
            held=ctl.held,
            last_hold=ctl.last_hold_reason,
            refused_while_held=ctl.refused_while_held,
            rejection=self._rejection,
            measurement_refusal=self._measurement_refusal,
            conflict=self._conflict,
        )

    def diagnostics_msg(self, now_ns: int | None = None) -> conv.DiagnosticArray:
        """
        Build the head's /diagnostics (status ``<node>: spindle head``) at ``now_ns``.

        ``now_ns``: the clock, read once, by default. The message and its KeyValues are the
        node's own, reused: copy what you keep.
        """
        now_ns = self._now_ns() if now_ns is None else now_ns
        return self._diag.fill(head_status(self.head_snapshot(now_ns)), now_ns)


def stop_motion(node: Prs3Node) -> None:
    """After SIGINT/SIGTERM: brake a moving head to rest before the node goes."""
    node.brake_to_rest('SIGINT/SIGTERM')


def main(args: list[str] | None = None) -> int:
    """Run ``prs3_node``; exit code 0 on SIGINT/SIGTERM, 2 for a refused configuration."""
    argv = sys.argv[1:] if args is None else list(args)
    return run('prs3_node', argv, Prs3Node, on_stop=stop_motion)


if __name__ == '__main__':
    sys.exit(main())
