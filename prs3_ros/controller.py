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
The spindle-head control step without ROS, and what every controller shares.

Goal checking, compensated inverse kinematics, ruckig slider motion, and forward kinematics of the
commanded sliders every cycle (:class:`SpindleHeadController`); goal bookkeeping, hold and resume,
measured states, the one place a new configuration waits until the head is at rest, and the last
check of every cycle's output (:class:`ControllerBase`, which the five-axis controller shares).

The node (:mod:`prs3_ros.node`) only converts messages and calls these classes, so everything here
is testable and measurable without DDS.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence, TYPE_CHECKING

from .datatypes import MotionLimits, SliderState, StreamSettings
from .kinematics import ConvergenceError, LimitError, Mechanism, WorkspaceError
from .tracking import MAX_LATE_PERIODS, StreamTracker
from .trajectory import PlanError, SliderTrajectory

if TYPE_CHECKING:  # for annotations only: the configuration is built above this layer
    from .config import Settings

__all__ = [
    'ControllerBase',
    'CycleOutput',
    'GoalRejected',
    'MeasurementRejected',
    'SpindleHeadController',
    'bounds_violation',
]

#: Fraction of the stroke (and of the tilt limits) within which a state counts as "near a limit".
NEAR_LIMIT_FRACTION = 0.02

#: A cycle's time since the last below this is taken as none: the node's clock counts in ns (s)
MIN_ELAPSED_S = 1e-9


class GoalRejected(LimitError):
    """
    A goal that was not accepted; the running motion is untouched.

    ``limit``: ``"non_finite"``, ``"quaternion"``, ``"frame"``, ``"axes"``, ``"tilt"``,
    ``"reach"``, ``"stroke"``, ``"cone"``, ``"xy_travel"``, ``"trajectory_stroke"``,
    ``"joint_limits"``, ``"ruckig"``, ``"held"`` (the head holds until resumed) or ``"conflict"``
    (another publisher drives the same joints).
    """


class MeasurementRejected(LimitError):
    """
    A measured joint state the controller refuses to start from (or reports as wrong).

    ``limit``: ``"non_finite"``, ``"size"``, ``"stroke"`` / ``"travel"`` (outside a joint's
    bounds; ``leg``, ``value`` and ``bound`` say where), ``"pose"`` (no pose of the mechanism has
    these sliders) or ``"moving"`` (a start while a plan runs).
    """


def bounds_violation(names, labels, bounds, position) -> LimitError | None:
    """Return a typed error for the first joint outside its ``(min, max)``, or None."""
    for i, (name, label, (lo, hi), value) in enumerate(zip(names, labels, bounds, position)):
        if value < lo:
            text, bound = f'below {label} min', lo
        elif value > hi:
            text, bound = f'above {label} max', hi
        else:
            continue
        return LimitError(
            f'{name} at {value:.9g} m {text} {bound:.9g} m',
            limit=label,
            leg=i + 1,
            value=value,
            bound=bound,
        )
    return None


class ControllerBase:
    """
    What both controllers share.

    Goal bookkeeping for /diagnostics, hold and resume, measured states, in-position.

    A subclass provides ``joints`` (the :class:`SliderTrajectory` whose state is the commanded
    joints), ``trajectory`` (the planner driving now), ``_brake()`` (decelerate within the
    limits), ``_solve_measured(position)`` (the pose of measured joints, or an exception),
    ``_reset_to(position, pose)``, and for a new configuration ``from_settings(settings)``,
    ``_configuration_of(settings)`` (the arguments of its ``configuration_problem`` and
    ``_configure_now``) and those two.
    """

    def __init__(self) -> None:
        self.goals_accepted = 0
        self.goals_rejected = 0
        self.fk_failures = 0
        #: the slider Jacobian of the last cycle's forward solve (None before one), for the
        #: singularity measure (``Mechanism.condition_of``) without another evaluation
        self.last_jacobian: tuple | None = None
        self.holds = 0
        self.measurements_rejected = 0
        self.last_rejection: GoalRejected | None = None
        self.last_hold_reason: str | None = None
        self.held = False
        self.goal_target: tuple[float, ...] | None = None
        self.pending_reason: str | None = None
        #: a staged configuration: (configuration arguments, new cycle time or None)
        self._pending: tuple[tuple, float | None] | None = None
        self.configurations_applied = 0
        self.refused_while_held = 0  # goals refused because the head held
        self.goals_superseded = 0  # accepted goals a newer one replaced before any cycle ran
        self.plans_tried = 0  # goals planned to rest (or tried: a plan that failed counts too)
        #: cycles the last check refused (:meth:`check_output`)
        self.non_finite_cycles = 0
        self.out_of_bounds_cycles = 0
        self._joints_drive = False  # five-axis tool interpolation: the joint planner drives

    # ------------------------------------------------------------------ goals
    def reject(self, message: str, *, limit: str) -> GoalRejected:
        """Record a goal refused before it reached the kinematics (bad message, wrong frame)."""
        return self._reject(message, limit=limit)

    def _reject(self, message: str, **info) -> GoalRejected:
        err = GoalRejected(message, **info)
        self.goals_rejected += 1
        self.last_rejection = err
        return err

    def _rejected_limit(
        self, exc: LimitError, *, prefix: str = '', limit: str | None = None
    ) -> GoalRejected:
        """Turn a limit error into a rejected goal, keeping its leg, value and bound."""
        return self._reject(
            prefix + str(exc),
            limit=exc.limit if limit is None else limit,
            leg=exc.leg,
            value=exc.value,
            bound=exc.bound,
        )

    def _rejected_plan(self, exc: PlanError, trajectory: SliderTrajectory) -> GoalRejected:
        """Turn a refused plan into a rejected goal; a ruckig failure also makes the head brake."""
        if exc.reason == 'ruckig':
            trajectory.hold()
            self.holds += 1
            self.last_hold_reason = str(exc)
        return self._rejected_limit(
            exc, limit='trajectory_stroke' if exc.reason == 'stroke' else None
        )

    def _check_accepting(self) -> None:
        if self.held:
            self.refused_while_held += 1
            raise self._reject(
                f'the head holds ({self.last_hold_reason}): call resume first', limit='held'
            )

    def _accepted(self, target: Sequence[float]) -> None:
        self.goals_accepted += 1
        self.last_rejection = None
        self.goal_target = tuple(target)

    def submit_many(self, goals: Sequence[tuple[tuple, float | None]]) -> list:
        """
        Take the goals that arrived since the last cycle, oldest first: ``[(goal, stamp_s)]``.

        Returns per goal its joint targets, or the :class:`GoalRejected` that refused it. The
        result is that of submitting them one by one (no cycle runs in between), for a fraction
        of the work: every goal is checked and offered to the stream tracker in order, but of
        the goals to be planned to rest only the newest is planned (each would replace the one
        before it before any cycle ran), and none that a later stream sample supersedes. Should
        the newest plan fail, the one before it is tried, as one by one it would have stood;
        not after a ruckig failure, which makes the head brake (as it would one by one). Those
        not planned count in :attr:`goals_superseded`. A staged configuration that can apply
        (the head at rest) applies first, as at the start of :meth:`step`: the goals are planned
        to the new limits.
        """
        if self._pending is not None:  # a change staged for rest applies before a goal
            self._apply_pending()  # taken at rest is planned (as at a cycle's start)
        results: list = [None] * len(goals)
        deferred = []  # (index, target, context) of the goals to be planned to rest
        for i, (goal, stamp_s) in enumerate(goals):
            try:
                self._check_accepting()
                target, context = self._goal_target(*goal)
            except GoalRejected as exc:
                results[i] = exc
                continue
            if self._offer(stamp_s, target):
                self._tracked_goal(context)
                self._supersede(deferred, results)
                deferred = []
                self._accepted(target)
                results[i] = target
            else:
                deferred.append((i, target, context))
        while deferred:
            i, target, context = deferred.pop()
            self.plans_tried += 1
            try:
                self._plan_goal(target, context)
            except GoalRejected as exc:
                results[i] = exc
                if exc.limit == 'ruckig':  # the head brakes: nothing older is planned (one by
                    self._supersede(deferred, results)  # one they were, and braked on)
                    break
                continue
            self._final_target = None
            self._supersede(deferred, results)
            self._accepted(target)
            results[i] = target
            break
        return results

    def _supersede(self, deferred, results) -> None:
        """Count deferred goals as accepted and superseded (a newer one was planned)."""
        for j, target, _ in deferred:
            self.goals_accepted += 1
            self.goals_superseded += 1
            results[j] = target

    def _submit_one(self, goal: tuple, stamp_s: float | None):
        result = self.submit_many([(goal, stamp_s)])[0]
        if isinstance(result, GoalRejected):
            raise result
        return result

    def _goal_target(self, *goal) -> tuple[tuple[float, ...], object]:
        """Check a goal and solve it: ``(joint targets, what planning it needs)``."""
        raise NotImplementedError

    def _plan_goal(self, target, context) -> None:
        """Plan the joints to ``target`` at rest; GoalRejected when it cannot be."""
        raise NotImplementedError

    def _tracked_goal(self, context) -> None:
        """Note a goal the stream tracker took (nothing to plan)."""

    # ------------------------------------------------------------------ streams
    def _setup_stream(
        self,
        limits: MotionLimits,
        bounds,
        cycle_time_s: float,
        tracking: str,
        stream: StreamSettings | None,
    ) -> None:
        if tracking not in ('stream', 'point'):
            raise ValueError(f"tracking must be 'stream' or 'point', got {tracking!r}")
        self.tracking = tracking
        self.tracker = StreamTracker(
            limits, bounds, cycle_time_s=cycle_time_s, settings=stream, names=self.joints.names
        )
        self._final_target: tuple[float, ...] | None = None
        self._clock = 0.0
        self._clock_given: float | None = None  # the last time a caller gave
        self._elapsed_s = cycle_time_s

    @property
    def moving(self) -> bool:
        """Tell whether the head is commanded to move (a plan, a stream, a final approach)."""
        return self.trajectory.moving or self.tracker.active or self._final_target is not None

    def _offer(self, stamp_s: float | None, target: Sequence[float]) -> bool:
        """
        Return True when the stream tracker takes the goal, False when it is to be planned.

        In ``tracking: point``, or without a stamp, every goal is planned rest-to-rest. A
        stationary stream's goal is planned as ``point`` would plan it, except where the head
        rests on it exactly already: that plan would be the state itself (a CNC streams its
        setpoints at rest too, at its servo rate), so True, and nothing to plan.
        """
        if self.tracking != 'stream' or stamp_s is None:
            self.tracker.active = False
            return False
        tracker = self.tracker
        was_tracking = tracker.active
        if not tracker.offer(stamp_s, target):
            return self._resting_on(target)
        if not was_tracking:
            state = self.joints.state
            if self.joints.moving and not tracker.stoppable(state):
                # a plan running near a bound is the one continuation known to stay inside it
                # (its fastest stop from here would not): plan this goal as point would, and
                # follow the stream from a state the head can stop inside its bounds from
                return False
            tracker.engage(state, self._clock_given)  # the state is that cycle's
            self.joints.reset(state.position, state.velocity, state.acceleration)
        self._final_target = None
        return True

    def _resting_on(self, target: Sequence[float]) -> bool:
        """Tell whether the head is at rest exactly on ``target`` with nothing planned."""
        if self.moving:
            return False
        state = self.joints.state
        return (
            state.position == tuple(target)
            and not any(state.velocity)
            and not any(state.acceleration)
        )

    def _stream_state(self, now_s: float) -> SliderState | None:
        """Advance the stream tracker; return its command, or None when it does not drive."""
        if self._final_target is not None and not self.joints.moving:
            target, self._final_target = self._final_target, None
            self._plan_joints(target)
        if not self.tracker.active:
            return None
        s = self.tracker.step(now_s)
        if s is None:  # the stream ended: come to rest exactly on its last setpoint
            self._plan_joints(self.tracker.reference.newest)
            return None
        self.joints.adopt(s)
        if not self.tracker.active:  # settled at rest where the stream stopped
            self._joints_drive = True  # the joints hold it (a tool-space planner syncs at rest)
        return s

    def set_tracking(self, tracking: str, stream: StreamSettings) -> None:
        """
        Follow streams (``'stream'``) or plan every goal to rest (``'point'``) from now on.

        Safe at once (no limit changes): a stream being followed when ``'point'`` is chosen ends
        as a stream ends, at rest on its last goal.
        """
        if tracking not in ('stream', 'point'):
            raise ValueError(f"tracking must be 'stream' or 'point', got {tracking!r}")
        self.tracking = tracking
        self.tracker.set_settings(stream)
        if tracking == 'point' and self.tracker.active:
            self.tracker.active = False
            self._plan_joints(self.tracker.reference.newest)

    def _plan_joints(self, target) -> None:
        """Plan the joints to ``target`` at rest; if that would overshoot, stop first."""
        self._joints_drive = True
        try:
            self.joints.plan(target)
        except PlanError:
            self.joints.hold()
            self._final_target = tuple(target)

    def _now(self, now_s: float | None) -> float:
        """
        Return the cycle's time: the caller's clock, else the controller's own.

        Sets :attr:`_elapsed_s`, the time since the last cycle, which the plans advance by: at
        most :data:`~prs3_ros.tracking.MAX_LATE_PERIODS` periods; none for a given time up to
        that much before the last one (the cycle keeps the last time), and none for a clock that
        went back further (it restarted: the next cycles count from its time).
        """
        period = self.joints.cycle_time_s
        if now_s is None:
            self._elapsed_s = period
            self._clock += period
            if self._clock_given is not None:  # the next given time counts from this cycle
                self._clock_given = self._clock
        else:
            now_s = float(now_s)
            if (
                self._clock_given is not None
                and now_s < self._clock
                and self._clock - now_s <= MAX_LATE_PERIODS * period
            ):
                # a clock that jitters back: the cycle is at the latest time and advances
                # nothing; the next counts from that time (counted from this one, it would add
                # the step back again: time gained). A step further back is a clock that
                # restarted (a simulation's): the cycles count from it, as from any given time.
                self._elapsed_s = 0.0
                return self._clock
            elapsed = period if self._clock_given is None else now_s - self._clock_given
            # below the node's clock resolution a difference is rounding, not time: a mean
            # acceleration over it (the five-axis tool output's) was a difference of noise
            # divided by 1e-16 s (2500 m/s^2, and the next plans refused)
            if 0.0 <= elapsed < MIN_ELAPSED_S:
                # and the time is not dropped: counted from the same given time, cycles less
                # than a nanosecond apart add up to the next cycle's elapsed time
                self._elapsed_s = 0.0
                self._clock = now_s
                return now_s
            self._elapsed_s = min(MAX_LATE_PERIODS * period, max(0.0, elapsed))
            self._clock = self._clock_given = now_s
        return self._clock

    def stream_status(self, now_s: float | None = None) -> dict[str, float | int | str]:
        """Return the stream tracker's figures for /diagnostics."""
        t = self.tracker
        ref = t.reference
        period = ref.period_s
        now = self._clock if now_s is None else now_s
        return {
            'tracking': self.tracking,
            'stream_active': t.active,
            'stream_rate_hz': 0.0 if not period else 1.0 / period,
            'stream_extrapolation_age_s': (now - ref.newest_t) if ref.newest is not None else 0.0,
            'stream_steps': t.steps,
            'stream_brakes': t.brakes,
            'stream_brakes_limits': t.brake_causes['limits'],
            'stream_brakes_stroke': t.brake_causes['stroke'],
            'stream_last_brake': '' if t.last_brake is None else ': '.join(t.last_brake),
            'stream_ends': t.stream_ends,
            'stream_fallbacks': t.fallbacks,
            'stream_matched': t.matched,
        }

    # ------------------------------------------------------------------ configuration
    @classmethod
    def from_settings(cls, settings: Settings, *, start: Sequence[float] | None = None):
        """Build the controller ``settings`` describe (``start``: the joints, else home)."""
        raise NotImplementedError

    def _configuration_of(self, settings: Settings) -> tuple:
        raise NotImplementedError

    def settings_problem(self, settings: Settings) -> str | None:
        """Say why ``settings`` cannot apply where the joints are (now, at the move's end)."""
        return self.configuration_problem(*self._configuration_of(settings))

    def apply_settings(self, settings: Settings, *, staged_part_changed: bool = True) -> bool:
        """
        Take a new configuration; return True when all of it applied at once.

        ``tracking`` and ``stream.*`` apply now (:meth:`set_tracking` is safe at once). The
        geometry, the limits, the interpolation and the control period (``control_rate_hz``) are
        staged: they apply at the start of a cycle at rest with the joints inside the new bounds
        (ruckig would otherwise brake 'as fast as possible' to new limits); until then
        :attr:`pending_reason` says what they wait for. ``staged_part_changed=False`` (the caller
        knows none of those changed: a change of ``tracking`` or ``stream.*`` alone) stages
        nothing, unless an earlier change is still staged (then staged as ``settings`` has it).
        """
        self.set_tracking(settings.tracking, settings.stream)
        if not staged_part_changed and self._pending is None:
            return True
        self._pending = (self._configuration_of(settings), 1.0 / settings.control_rate_hz)
        return self._apply_pending()

    def configure(self, *configuration) -> bool:
        """
        Stage a new configuration (``configuration_problem``'s arguments); True when applied now.

        As :meth:`apply_settings`, without touching the tracking or the control period.
        """
        self._check_configuration(*configuration)
        self._pending = (tuple(configuration), None)
        return self._apply_pending()

    def _check_configuration(self, *configuration) -> None:
        """Raise ``ValueError`` for a configuration that is malformed in itself."""

    @property
    def pending_configuration(self) -> bool:
        """Tell whether a staged configuration waits (see :attr:`pending_reason`)."""
        return self._pending is not None

    def _apply_pending(self) -> bool:
        """Apply the staged configuration if it can apply now (one is staged)."""
        if self.moving:
            self.pending_reason = 'waiting for the head to come to rest'
            return False
        configuration, cycle_time_s = self._pending
        problem = self.configuration_problem(*configuration)
        if problem is not None:
            self.pending_reason = problem
            return False
        self._pending = None
        self.pending_reason = None
        self._configure_now(*configuration)
        if cycle_time_s is not None:
            self.set_cycle_time(cycle_time_s)
        self.configurations_applied += 1
        return True

    @property
    def cycle_time_s(self) -> float:
        """Return the control period the joints advance by (s)."""
        return self.joints.cycle_time_s

    # ------------------------------------------------------------------ the output's last check
    def check_output(self, out) -> bool:
        """
        Tell whether a cycle's output may be published; the last line of defence.

        Nothing non-finite (commanded joints, their velocities, the pose) and no joint outside
        its bounds (to 1e-9) is published. The plans are checked before they start, so this never
        fires in normal operation; when it does it is counted, a joint outside its bounds makes
        the head brake, and the caller repeats the last valid cycle.
        """
        values = out.state.position + out.state.velocity
        values += (out.psi, out.theta, out.z, out.x, out.y, out.phi)
        if not math.isfinite(math.fsum(values)):
            self.non_finite_cycles += 1
            return False
        for value, (lo, hi) in zip(out.state.position, self.joints.bounds):
            if not lo - 1e-9 <= value <= hi + 1e-9:
                self.out_of_bounds_cycles += 1
                self.hold(f'commanded {value:.9g} m outside [{lo:.9g}, {hi:.9g}] m')
                return False
        return True

    def condition_number(self, out) -> float:
        """Return the singularity measure at a cycle's pose (its last forward solve's Jacobian)."""
        jac = self.last_jacobian  # the last cycle's, one Newton step from its pose at most
        if jac is not None:
            return self.mechanism.condition_of(jac)
        return self.mechanism.condition_number(out.psi, out.theta, out.z)

    # ------------------------------------------------------------------ hold and resume
    def hold(self, reason: str = 'hold requested') -> None:
        """Decelerate to rest within the limits and refuse goals until :meth:`resume`."""
        if self.tracker.active:  # the joints, not a tool-space plan, know where the head is
            self._joints_drive = True
        self.tracker.active = False
        self._final_target = None
        self._brake()
        self.held = True
        self.holds += 1
        self.last_hold_reason = reason
        self.goal_target = None

    def resume(self) -> None:
        """Accept goals again after :meth:`hold` or :meth:`home`."""
        self.held = False

    def home(self) -> tuple[float, ...]:
        """
        Move to the home pose and hold there: goals are refused until :meth:`resume`.

        A pause, as MoveIt Servo's: a stream being followed ends (its next setpoint would take
        the head straight back), the head is planned home from where it is, within its limits,
        and the stream's setpoints are refused, counted, until resume; the stream then joins
        from home as any stream joins. Allowed while the head holds. Returns the home joints;
        :class:`GoalRejected` (the head keeps what it did) when home cannot be planned.
        """
        held, reason = self.held, self.last_hold_reason
        self.held = False
        try:
            target = self._plan_home()
        except GoalRejected:
            self.held, self.last_hold_reason = held, reason
            raise
        self.held = True
        self.last_hold_reason = 'home: goals refused until resume'
        return target

    # ------------------------------------------------------------------ measured states
    def check_measured(self, position: Sequence[float], *, solve: bool = True):
        """
        Return the pose of measured joint positions, or raise :class:`MeasurementRejected`.

        Refused: the wrong number of values, non-finite ones, a joint outside its bounds (exactly:
        a measurement outside the stroke is never commanded), sliders no pose has. With
        ``solve=False`` the forward kinematics is skipped (monitoring) and None returned.
        """
        traj = self.joints
        pos = tuple(float(v) for v in position)
        if len(pos) != traj.dofs:
            raise self._measurement(
                f'measured {len(pos)} joints, expected {traj.dofs}', limit='size'
            )
        if not all(math.isfinite(v) for v in pos):
            raise self._measurement(f'non-finite measured position {pos}', limit='non_finite')
        bad = bounds_violation(traj.names, traj.bound_labels, traj.bounds, pos)
        if bad is not None:
            raise self._measurement(
                f'measured {bad}', limit=bad.limit, leg=bad.leg, value=bad.value, bound=bad.bound
            )
        if not solve:
            return None
        try:
            return self._solve_measured(pos)
        except (ConvergenceError, WorkspaceError) as exc:
            raise self._measurement(
                f'no pose has the measured joints {pos}: {exc}', limit='pose'
            ) from None

    def _measurement(self, message: str, **info) -> MeasurementRejected:
        self.measurements_rejected += 1
        return MeasurementRejected(message, **info)

    def start_at(self, position: Sequence[float]) -> None:
        """
        Take measured joint positions as the commanded state, at rest.

        For the start (``start_from: joint_states``) and a resynchronisation after the commands
        were interrupted. Raises :class:`MeasurementRejected` and keeps the state when the
        measurement is refused (see :meth:`check_measured`) or a plan is running.
        """
        if self.moving:
            raise MeasurementRejected(
                'cannot restart at a measurement while moving', limit='moving'
            )
        pose = self.check_measured(position)
        self._reset_to(tuple(float(v) for v in position), pose)
        self.goal_target = None

    def halt(self) -> None:
        """
        Stop at the commanded position now, at rest, dropping any plan.

        For when the commands stopped reaching the drive (another publisher took over): what the
        drive holds is the last command, so motion must not continue from there when it resumes.
        """
        position = self.joints.state.position
        self._reset_to(position, self._solve_measured(position))
        self.goal_target = None

    def _stop_stream(self) -> None:
        self.tracker.active = False  # engage() starts the next stream afresh (braking too)
        self._final_target = None

    # ------------------------------------------------------------------ monitoring
    def in_position(self, tolerance: float, measured: Sequence[float] | None = None) -> bool:
        """
        Tell whether the head is at rest on the last accepted goal, within ``tolerance`` (m).

        The commanded joints must be there at rest; so must ``measured`` joints, where given.
        """
        target = self.goal_target
        state = self.joints.state
        if target is None or self.moving or any(v != 0.0 for v in state.velocity):
            return False
        for values in (state.position, measured):
            if values is not None and max(abs(a - b) for a, b in zip(values, target)) > tolerance:
                return False
        return True


@dataclass(frozen=True)
class CycleOutput:
    """
    What one control cycle commands and predicts (SI units, base frame).

    ``state`` is the commanded slider state; ``psi, theta, z`` and the parasitic ``x, y, phi`` are
    the forward kinematics of ``state.position``; ``fk_iterations`` the Newton steps it took (-1
    when it failed this cycle and the previous pose was kept).
    """

    state: SliderState
    psi: float
    theta: float
    z: float
    x: float
    y: float
    phi: float
    fk_iterations: int
    moving: bool


class SpindleHeadController(ControllerBase):
    """
    Goal -> compensated IK -> ruckig -> commanded sliders -> seeded forward kinematics.

    :param mechanism: the head's kinematics and limits.
    :param limits: per-slider velocity, acceleration and jerk limits.
    :param cycle_time_s: control period (s).
    :param start: initial slider positions (m); default the mechanism's home.
    :param tracking: ``'stream'`` (stamped goals are followed as a stream, see
        :mod:`prs3_ros.tracking`) or ``'point'`` (every goal planned to rest).
    :param stream: how streams are followed.
    """

    def __init__(
        self,
        mechanism: Mechanism,
        limits: MotionLimits,
        *,
        cycle_time_s: float,
        start: Sequence[float] | None = None,
        tracking: str = 'stream',
        stream: StreamSettings | None = None,
    ) -> None:
        super().__init__()
        self.mechanism = mechanism
        self.limits = limits
        self.trajectory = SliderTrajectory(
            limits,
            mechanism.stroke,
            cycle_time_s=cycle_time_s,
            start=self.home_joints() if start is None else start,
        )
        self._setup_stream(limits, [mechanism.stroke] * 3, cycle_time_s, tracking, stream)
        self._pose = self._solve_pose(self.trajectory.state.position, None)
        self._previous_pose = self._pose

    @classmethod
    def from_settings(
        cls, settings: Settings, *, start: Sequence[float] | None = None
    ) -> SpindleHeadController:
        """Build the head controller ``settings`` describe (``axes: head``)."""
        return cls(
            settings.mechanism,
            settings.limits,
            cycle_time_s=1.0 / settings.control_rate_hz,
            start=start,
            tracking=settings.tracking,
            stream=settings.stream,
        )

    def _configuration_of(self, settings: Settings) -> tuple:
        return settings.mechanism, settings.limits

    @property
    def joints(self) -> SliderTrajectory:
        """Return the planner whose state is the commanded sliders."""
        return self.trajectory

    def home_joints(self) -> tuple[float, float, float]:
        """Return the sliders at the mechanism's home pose (m)."""
        return self.mechanism.inverse_tuple(*self.mechanism.home)

    # ------------------------------------------------------------------ inputs
    def _solve_measured(self, position):
        return self._solve_pose(position, self._pose[:3])

    def _reset_to(self, position, pose) -> None:
        self._stop_stream()
        self.trajectory.reset(position)
        self._pose = self._previous_pose = pose

    def _brake(self) -> None:
        self.trajectory.hold()

    def submit(
        self, psi: float, theta: float, z: float, stamp_s: float | None = None
    ) -> tuple[float, float, float]:
        """
        Check a goal and, if it passes, move towards it from the current commanded state.

        ``stamp_s`` is the goal's time on the clock :meth:`step` is given: with it, in
        ``tracking: stream``, goals that form a stream are followed (:mod:`prs3_ros.tracking`);
        otherwise, and for a stream's first goal, a step or a stationary stream, the head re-plans
        to the goal at rest. Returns the slider targets (m). Raises :class:`GoalRejected` with the
        reason otherwise; the running motion then continues unchanged. A ruckig failure makes the
        head brake to rest.
        """
        return self._submit_one((psi, theta, z), stamp_s)

    def _goal_target(self, psi: float, theta: float, z: float):
        try:
            return self.mechanism.inverse_tuple(psi, theta, z), None
        except WorkspaceError as exc:
            raise self._rejected_limit(exc) from None

    def _plan_goal(self, target, context) -> None:
        try:
            self.trajectory.plan(target)
        except PlanError as exc:
            raise self._rejected_plan(exc, self.trajectory) from None

    def _plan_home(self) -> tuple[float, float, float]:
        return self.submit(*self.mechanism.home)

    # ------------------------------------------------------------------ configuration
    def configuration_problem(self, mechanism: Mechanism, limits: MotionLimits) -> str | None:
        """
        Say why a new mechanism or new limits cannot apply where the sliders are, or None.

        The sliders now, and at the end of the running plan, must lie inside the new stroke and
        be a pose of the new mechanism: otherwise every later goal would be refused.
        """
        for label, where in (
            ('now', self.trajectory.state.position),
            ('at the end of the running move', self.trajectory.target),
        ):
            if where is None:
                continue
            bad = bounds_violation(
                self.trajectory.names, ['stroke'] * 3, [mechanism.stroke] * 3, where
            )
            if bad is not None:
                return f'the new stroke excludes the sliders {label}: {bad}; move inside it first'
            try:
                mechanism.forward_solve(where, self._pose[:3])
            except (ConvergenceError, WorkspaceError) as exc:
                return f'the sliders {label} are no pose of the new mechanism: {exc}'
        return None

    def _configure_now(self, mechanism: Mechanism, limits: MotionLimits) -> None:
        """Take a new mechanism and limits (at rest, inside the new stroke: checked before)."""
        self.mechanism = mechanism
        self.limits = limits
        self.trajectory.set_limits(limits, mechanism.stroke)
        self.tracker.set_limits(limits, [mechanism.stroke] * 3)
        self._pose = self._previous_pose = self._solve_pose(
            self.trajectory.state.position, self._pose[:3]
        )

    # ------------------------------------------------------------------ the cycle
    def _solve_pose(self, position, guess):
        res = self.mechanism.forward_solve(position, guess)
        self._last_iterations = res.iterations
        self.last_jacobian = res.jacobian
        return (res.psi, res.theta, res.z, res.x, res.y, res.phi)

    def step(self, now_s: float | None = None) -> CycleOutput:
        """
        Run one control cycle for the time ``now_s`` (default: one period after the last).

        Advance the stream or the plan, then solve the forward kinematics of the commanded
        sliders, seeded from the previous cycle.

        Never returns a non-finite value: a failed forward solve keeps the last valid pose
        (and counts in :attr:`fk_failures`).
        """
        if self._pending is not None:
            self._apply_pending()
        state = self._stream_state(self._now(now_s))
        if state is None:
            state = self.trajectory.step(self._elapsed_s)
        iterations = -1
        # Seed from the previous cycle's solution, extrapolated linearly along the last step: in
        # smooth motion that guess is second-order close, and one Newton step lands on 1e-12 m.
        last, before = self._pose, self._previous_pose
        guess = (2.0 * last[0] - before[0], 2.0 * last[1] - before[1], 2.0 * last[2] - before[2])
        try:
            pose = self._solve_pose(state.position, guess)
            iterations = self._last_iterations
        except (ConvergenceError, WorkspaceError):
            try:  # the plain previous solution, should the extrapolation have been poor
                pose = self._solve_pose(state.position, last[:3])
                iterations = self._last_iterations
            except (ConvergenceError, WorkspaceError):
                pose = None
                self.fk_failures += 1
        if pose is not None:
            self._previous_pose, self._pose = last, pose
        psi, theta, z, x, y, phi = self._pose
        return CycleOutput(state, psi, theta, z, x, y, phi, iterations, self.moving)

    def set_cycle_time(self, cycle_time_s: float) -> None:
        """Use a new control period from the next cycle on."""
        self.trajectory.set_cycle_time(cycle_time_s)
        self.tracker.set_cycle_time(cycle_time_s)

    def sample(self, period_s: float):
        """
        Sample the rest of the running plan every ``period_s`` (for JointTrajectory output).

        While a stream is followed there is no plan: the current command, one period ahead (the
        streaming form JointTrajectoryController and MoveIt Servo use).
        """
        if self.tracker.active:
            return [(self.joints.cycle_time_s, self.joints.state)]
        return self.trajectory.sample(period_s)

    # ------------------------------------------------------------------ monitoring
    def near_limits(self, out: CycleOutput) -> list[str]:
        """Human-readable list of the limits the commanded state is close to (empty when clear)."""
        return near_limit_notes(
            self.trajectory, out.state.position, self.mechanism, out.psi, out.theta
        )


def near_limit_notes(
    trajectory: SliderTrajectory, position, mechanism: Mechanism, psi: float, theta: float
) -> list[str]:
    """List the joints within :data:`NEAR_LIMIT_FRACTION` of their bounds, and the tilts too."""
    notes = []
    for name, label, (lo, hi), value in zip(
        trajectory.names, trajectory.bound_labels, trajectory.bounds, position
    ):
        margin = NEAR_LIMIT_FRACTION * (hi - lo)
        if value - lo < margin:
            notes.append(
                f'{name} at {value:.6g} m within {margin:.3g} m of {label} min {lo:.6g} m'
            )
        elif hi - value < margin:
            notes.append(
                f'{name} at {value:.6g} m within {margin:.3g} m of {label} max {hi:.6g} m'
            )
    for name, value, bound in (
        ('psi', psi, mechanism.tilt_max[0]),
        ('theta', theta, mechanism.tilt_max[1]),
    ):
        if abs(value) > (1.0 - NEAR_LIMIT_FRACTION) * bound:
            notes.append(f'tilt {name} {value:.6g} rad near limit {bound:.6g} rad')
    return notes
