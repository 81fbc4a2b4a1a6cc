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
The five-axis control step without ROS: tool-tip goals -> X, Y and the three sliders, compensated.

``interpolation="joint"``: ruckig plans the five joints; the tip then leaves the straight line
between goals (the mapping is non-linear), and each move's largest deviation from that line is
measured. ``interpolation="tool"``: ruckig plans the tip and the tilt ``(x, y, z, psi, theta)``
phase-synchronised (a straight line from rest to rest) and every cycle solves the inverse for all
five joints, so the tip follows the planned path exactly. Before such a plan starts, the joints'
velocities, accelerations and jerks along it are checked at the control period; where a joint
would exceed its limits, the tool-space limits are scaled down (a slower copy of the same path)
until none does.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence, TYPE_CHECKING

import numpy as np

from .controller import bounds_violation, ControllerBase, near_limit_notes
from .datatypes import MotionLimits, SliderState, StreamSettings
from .kinematics import ConvergenceError, WorkspaceError
from .machine import Machine
from .trajectory import phase_starts, PlanError, SliderTrajectory

if TYPE_CHECKING:  # for annotations only: the configuration is built above this layer
    from .config import Settings

__all__ = ['FiveAxisController', 'FiveAxisOutput', 'JOINTS', 'TOOL_COORDINATES']

JOINTS = ('axis X', 'axis Y', 'leg 1', 'leg 2', 'leg 3')
TOOL_COORDINATES = ('tip x', 'tip y', 'tip z', 'psi', 'theta')
#: Time step of the directional derivative that gives joint velocities in tool mode (s).
_DERIVATIVE_STEP_S = 1e-4
#: Most points at which a tool-space plan's joint velocities and accelerations are checked.
LIMIT_CHECK_SAMPLES = 40
#: Fraction of each joint limit a checked plan may use (the rest covers peaks between samples).
LIMIT_CHECK_MARGIN = 0.98
#: A plan whose sampled ratio is above this (of 1) is checked again at four times the samples.
LIMIT_REFINE_ABOVE = 0.9


@dataclass(frozen=True)
class FiveAxisOutput:
    """
    One five-axis cycle's output.

    Commanded joints ``(X, Y, d1, d2, d3)``, the tip in {M} and the head pose behind it, and the
    largest distance of the tip from the current move's straight line so far (m).
    """

    state: SliderState
    tip: tuple[float, float, float]
    psi: float
    theta: float
    z: float
    x: float
    y: float
    phi: float
    fk_iterations: int
    moving: bool
    line_deviation_m: float


def _either_side(pos, vel) -> tuple[list[float], list[float]]:
    """Return the tool poses :data:`_DERIVATIVE_STEP_S` ahead and behind along ``vel``."""
    h = _DERIVATIVE_STEP_S
    return [p + h * v for p, v in zip(pos, vel)], [p - h * v for p, v in zip(pos, vel)]


def _segment_distance(p, a, b) -> float:
    """Distance of point ``p`` from the segment ``a``-``b``."""
    ab = [b[i] - a[i] for i in range(3)]
    ap = [p[i] - a[i] for i in range(3)]
    den = ab[0] ** 2 + ab[1] ** 2 + ab[2] ** 2
    t = (
        0.0
        if den == 0.0
        else max(0.0, min(1.0, (ap[0] * ab[0] + ap[1] * ab[1] + ap[2] * ab[2]) / den))
    )
    return math.sqrt(sum((ap[i] - t * ab[i]) ** 2 for i in range(3)))


class FiveAxisController(ControllerBase):
    """
    Tool-tip goals for a 3-PRS head on X/Y axes.

    :param machine: head, tool and axes.
    :param joint_limits: limits of the five joints ``(X, Y, d1, d2, d3)``.
    :param tool_limits: limits of ``(tip x, tip y, tip z, psi, theta)`` (m, rad and their rates),
        used in tool interpolation.
    :param cycle_time_s: control period (s).
    :param interpolation: ``"joint"`` or ``"tool"``.
    :param start: initial joints; default X = Y = 0 (or mid-travel) and the head at home.
    :param tracking: ``'stream'`` or ``'point'``, as for the head controller. A stream is
        followed in joint space (the exact tip inverse of every goal); a goal from rest follows
        ``interpolation``; what is planned from a moving tracked state (a step, a stream's end, a
        brake) is a joint-space plan.
    :param stream: how streams are followed.
    """

    def __init__(
        self,
        machine: Machine,
        joint_limits: MotionLimits,
        tool_limits: MotionLimits,
        *,
        cycle_time_s: float,
        interpolation: str = 'joint',
        start: Sequence[float] | None = None,
        tracking: str = 'stream',
        stream: StreamSettings | None = None,
    ) -> None:
        if joint_limits.dofs != 5 or tool_limits.dofs != 5:
            raise ValueError('five-axis limits need five values each')
        super().__init__()
        self.machine = machine
        self.joint_limits = joint_limits
        self.tool_limits = tool_limits
        self.interpolation = self._check_interpolation(interpolation)
        if start is None:
            start = self.home_joints()
        self.joints = SliderTrajectory(
            joint_limits,
            machine.bounds,
            cycle_time_s=cycle_time_s,
            start=start,
            names=JOINTS,
            bound_labels=('travel', 'travel', 'stroke', 'stroke', 'stroke'),
        )
        self.tool = SliderTrajectory(
            tool_limits,
            self._tool_bounds(),
            cycle_time_s=cycle_time_s,
            start=(0.0,) * 5,
            names=TOOL_COORDINATES,
            bound_labels=('', '', '', 'tilt', 'tilt'),  # the tip's bounds are infinite
            units=('m', 'm', 'm', 'rad', 'rad'),
            phase_sync=True,
        )
        # in tool interpolation, the joint planner drives while a stream is followed or ends and
        # while the head brakes in joint space (see _brake)
        self._joints_drive = False
        self._setup_stream(joint_limits, machine.bounds, cycle_time_s, tracking, stream)
        self.moves_completed = 0
        self.last_move_deviation_m: float | None = None
        self.last_limit_scale = 1.0
        pose = machine.forward(start)
        self._out = FiveAxisOutput(
            self.joints.state,
            pose.tip,
            pose.psi,
            pose.theta,
            pose.z,
            pose.x,
            pose.y,
            pose.phi,
            pose.iterations,
            False,
            0.0,
        )
        self._previous = self._out
        self._previous_gap_s = self.joints.cycle_time_s  # from _previous to _out
        self._sync_tool()
        self._move: tuple | None = None  # (start tip, goal tip)
        self._deviation = 0.0

    @classmethod
    def from_settings(
        cls, settings: Settings, *, start: Sequence[float] | None = None
    ) -> FiveAxisController:
        """Build the five-axis controller ``settings`` describe (``axes: head_xy``)."""
        return cls(
            settings.machine,
            *settings.five_axis_limits,
            cycle_time_s=1.0 / settings.control_rate_hz,
            interpolation=settings.interpolation,
            start=start,
            tracking=settings.tracking,
            stream=settings.stream,
        )

    def _configuration_of(self, settings: Settings) -> tuple:
        return (settings.machine, *settings.five_axis_limits, settings.interpolation)

    def _sync_tool(self) -> None:
        """Put the (idle) tool-space planner where the joints are, at rest."""
        out = self._out
        self.tool.reset(out.tip + (out.psi, out.theta))

    @staticmethod
    def _check_interpolation(value: str) -> str:
        if value not in ('joint', 'tool'):
            raise ValueError(f"interpolation must be 'joint' or 'tool', got {value!r}")
        return value

    def _tool_bounds(self):
        pmax, tmax = self.machine.head.tilt_max
        return [(-math.inf, math.inf)] * 3 + [(-pmax, pmax), (-tmax, tmax)]

    @property
    def mechanism(self):
        return self.machine.head

    @property
    def trajectory(self) -> SliderTrajectory:
        """Return the planner that drives the joints now."""
        if self.interpolation == 'tool' and not self._joints_drive and not self.tracker.active:
            return self.tool
        return self.joints

    # ------------------------------------------------------------------ goals
    def submit(
        self, tip: Sequence[float], psi: float, theta: float, stamp_s: float | None = None
    ) -> tuple[float, ...]:
        """
        Check a tool-tip goal (tip in {M}, tool axis at tilt ``(psi, theta)``) and move towards it.

        Returns the joint targets ``(X, Y, d1, d2, d3)``; raises :class:`GoalRejected` with the
        reason (the running motion continues unchanged).
        """
        return self._submit_one((tip, psi, theta), stamp_s)

    def _goal_target(self, tip: Sequence[float], psi: float, theta: float):
        tip = tuple(float(v) for v in tip)
        try:
            target = self.machine.inverse(tip, psi, theta)
        except WorkspaceError as exc:
            raise self._rejected_limit(exc) from None
        except ConvergenceError as exc:
            raise self._reject(str(exc), limit='reach') from None
        # whether the joints, not a tool-space plan, know where the head is: decided before the
        # stream tracker sees the goal, as the plan is made from that state
        return target, (tip, float(psi), float(theta), self.tracker.active or self._joints_drive)

    def _tracked_goal(self, context) -> None:
        self._move = None  # a stream has no straight line between goals to measure against

    def _plan_goal(self, target, context) -> None:
        tip, psi, theta, moving_in_joints = context
        try:
            if self.interpolation == 'joint':
                self.joints.plan(target)
            elif moving_in_joints:  # from a moving tracked state: only the joints know it
                self.joints.plan(target)
                self._joints_drive = True
            else:
                self._plan_tool(tip, psi, theta)
        except PlanError as exc:
            raise self._rejected_plan(exc, self.trajectory) from None
        except WorkspaceError as exc:
            raise self._rejected_limit(
                exc, prefix='the straight tool path leaves the workspace: '
            ) from None
        self._start_move(tip)

    def home_joints(self) -> tuple[float, ...]:
        """Return the home joints: X, Y at 0 (or mid-travel) and the head at its home pose."""
        machine = self.machine
        xy = tuple(
            0.0 if lo <= 0.0 <= hi else 0.5 * (lo + hi)
            for lo, hi in (machine.x_travel, machine.y_travel)
        )
        return xy + machine.head.inverse_tuple(*machine.head.home)

    def _plan_home(self) -> tuple[float, ...]:
        """Plan the tip to where :meth:`home_joints` put it, the tool vertical."""
        return self.submit(self.machine.forward(self.home_joints()).tip, 0.0, 0.0)

    def _start_move(self, goal_tip) -> None:
        if self._move is not None:
            self._finish_move()
        self._move = (self._out.tip, goal_tip)
        self._deviation = 0.0

    def _finish_move(self) -> None:
        self.last_move_deviation_m = self._deviation
        self.moves_completed += 1
        self._move = None

    def _plan_tool(self, tip, psi: float, theta: float) -> None:
        if not self.tool.moving:  # start from where the joints are
            self._sync_tool()
        target = tip + (psi, theta)
        limits = self.tool_limits
        scale = 1.0
        for _ in range(6):
            trajectory = self.tool.preview(target, limits)
            motion, jerk = self._joint_limit_ratios(trajectory, before=self._before())
            if LIMIT_REFINE_ABOVE < motion <= 1.0 and jerk <= 1.0:
                # close to a limit: a peak between the samples could pass it, so look closer
                # (the jerk was taken in every phase: no closer look needed)
                refined = self._joint_limit_ratios(
                    trajectory, 4 * LIMIT_CHECK_SAMPLES, jerk=False
                )[0]
                motion = max(motion, refined)
            ratio = max(motion, jerk)
            if ratio <= 1.0:
                self.tool.start(trajectory, target)
                self.last_limit_scale = scale
                return
            # a slower copy of the same path: velocities scale with k, accelerations with k^2
            k = 0.99 / ratio
            scale *= k
            limits = limits.scaled(k)
        raise PlanError(
            f'no tool-space speed keeps the joints within their limits (last scale {scale:.3g})',
            reason='joint_limits',
        )

    def _before(self) -> tuple:
        """
        Return what the cycles before a plan commanded: ``(joints, h, velocities, velocities)``.

        The joints and velocities of the cycle before the last, how long before the last it
        was, and the last cycle's velocities (the plan starts from its state).
        """
        return (
            self._previous.state.position,
            self._previous_gap_s,
            self._previous.state.velocity,
            self._out.state.velocity,
        )

    def _joint_limit_ratio(self, trajectory, before=None) -> float:
        """Return the largest ratio of a joint's velocity, acceleration or jerk to its limit."""
        return max(self._joint_limit_ratios(trajectory, before=before))

    def _joint_limit_ratios(
        self,
        trajectory,
        samples: int = LIMIT_CHECK_SAMPLES,
        *,
        jerk: bool = True,
        before: tuple | None = None,
    ) -> tuple[float, float]:
        """
        Return the largest ratios of the joints' velocities or accelerations, and jerks, to limits.

        Along ``trajectory``; accelerations as a square root and jerks as a cube root: the time
        scale that would fix them (a copy of the plan slowed by ``k`` has ``k^2`` times the
        accelerations and ``k^3`` the jerks).

        Raises ``WorkspaceError`` where the path leaves the workspace. ``jerk=False``: the
        jerks are not taken (0). ``before``: :meth:`_before`'s ``(joints, h, velocities,
        velocities)``, the joints and velocities commanded ``h`` before the plan's start (the
        cycle before the last, which may have come late or early) and the velocities at it:
        the jerk across the start is taken from them too, over the cycles' real spacing, of
        the positions and of the velocities the plan's first two cycles command.

        Sampled at no more than ``samples`` points (a goal stream re-plans hundreds of times a
        second), each with differences over one control period around it, so the figures are
        the ones the cycle will command; :data:`LIMIT_CHECK_MARGIN` covers the peaks between
        samples. The jerk is also taken in the middle of every phase of the plan's jerk
        profiles (:func:`~prs3_ros.trajectory.phase_starts`), where it is constant in tool space:
        a phase shorter than the spacing of the samples would go unseen, and the tilt's and the
        tip's jerks, each within its tool limit, add up in a slider (23 m/s^3 against 20 at a
        reversal of the tilt and the height together, before this check).
        """
        dt = self.tool.cycle_time_s
        duration = trajectory.duration
        count = max(1, min(samples, int(math.ceil(duration / dt))))
        spacing = duration / count
        # the first cycle too: a plan from a moving state starts at its largest acceleration
        times = [min(dt, duration)] + [k * spacing for k in range(1, count + 1)]
        n = len(times)
        # each sample, a period after and before it and (for the jerk) two after, in blocks
        shifts = (0.0, 1.0, -1.0, 2.0) if jerk else (0.0, 1.0, -1.0)
        at = [t + k * dt for k in shifts for t in times]
        phases = 0
        if jerk:
            # phases closer than the stencil's width are seen by one stencil
            starts = [0.0]
            for t in phase_starts(trajectory)[1:] + [duration]:
                if t - starts[-1] >= 1.5 * dt or t == duration:
                    starts.append(t)
            # four cycles centred on each phase (inside the plan)
            middles = [max(0.5 * (t0 + t1), 1.5 * dt) for t0, t1 in zip(starts, starts[1:])]
            phases = len(middles)
            at += [m + k * dt for k in (-1.5, -0.5, 0.5, 1.5) for m in middles]
        rows = [trajectory.at_time(min(max(t, 0.0), duration))[0] for t in at]
        across = jerk and before is not None and times[0] == dt  # (h > 0: _before)
        if across:
            # the joint velocities the first two cycles will command (as _step_tool derives
            # them, _joints_at: the inverse a small step either way along the tool velocity)
            for t in (dt, 2.0 * dt):
                rows += _either_side(*trajectory.at_time(min(t, duration))[:2])
        pos = np.array(rows)
        q, inside = self.machine.inverse_array(pos[:, :3], pos[:, 3], pos[:, 4])
        beyond = np.flatnonzero(~inside[:n])
        if len(beyond):  # every sampled pose inside the limits: the scalar inverse names the one
            k = int(beyond[0])
            self.machine.inverse(pos[k, :3], pos[k, 3], pos[k, 4])
        lost = np.flatnonzero(~np.all(np.isfinite(q), axis=1))
        if len(lost):
            k = int(lost[0])
            self.machine.inverse(pos[k, :3], pos[k, 3], pos[k, 4])
            # (beyond ``at``: the rows either side of the first two cycles, for their velocities)
            t_k = at[k] if k < len(at) else dt * (1 + (k - len(at)) // 2)
            raise WorkspaceError(
                f'the path leaves the workspace at t = {t_k:.6g} s of the plan', limit='reach'
            )
        limits = self.joint_limits
        vmax, amax = np.array(limits.max_velocity), np.array(limits.max_acceleration)
        q0, qa, qb = q[:n], q[n:2 * n], q[2 * n:3 * n]
        v = np.abs(qa - qb) / (2.0 * dt)
        a = np.abs(qa - 2.0 * q0 + qb) / (dt * dt)
        worst = max(float(np.max(v / vmax)), math.sqrt(float(np.max(a / amax))))
        if not jerk:
            return worst / LIMIT_CHECK_MARGIN, 0.0
        jmax = np.array(limits.max_jerk)
        dt3 = dt * dt * dt
        # the jerk between t and t + dt, from the cycles either side (none before the plan's
        # start: the joints there follow the motion the plan starts from)
        late = np.array(times) >= dt
        jerks = [np.abs(q[3 * n:4 * n][late] - 3.0 * qa[late] + 3.0 * q0[late] - qb[late]) / dt3]
        if across:
            # across the plan's start: the joints ``h`` before it (the last cycles commanded, each
            # of another plan where a goal stream re-plans every cycle) and its first two. Six
            # times the third divided difference over those four times: with ``h`` a period, the
            # uniform stencil; a late cycle's longer ``h`` taken as a period had read its motion
            # as a jerk thousands of times the limit, and every plan was slowed until it failed
            # (point mode live, rtcp.ngc: 433 goals refused)
            q_before, h, v_before, v_last = before
            x = (-h, 0.0, dt, 2.0 * dt)
            w = [
                6.0 / math.prod(x[i] - x[j] for j in range(4) if j != i) for i in range(4)
            ]
            jerks.append(
                np.abs(w[0] * np.asarray(q_before) + w[1] * qb[:1] + w[2] * q0[:1] + w[3] * qa[:1])
            )
            # and as a drive differentiating the commanded velocities sees it: the mean
            # accelerations over the cycles and their changes (a plan every cycle, each started
            # from the last, had the commanded velocities' jerk 1.004 of the limit where the
            # joints' positions gave 0.94: a CAM path of 0.1 mm segments in point mode)
            m = len(rows) - 4
            v1, v2 = ((q[m + k] - q[m + k + 1]) / (2.0 * _DERIVATIVE_STEP_S) for k in (0, 2))
            v0, vb = np.asarray(v_last), np.asarray(v_before)
            a0, a1, a2 = (v0 - vb) / h, (v1 - v0) / dt, (v2 - v1) / dt
            jerks.append(np.abs(a1 - a0)[None, :] / (0.5 * (h + dt)))
            jerks.append(np.abs(a2 - a1)[None, :] / dt)
            worst = max(worst, math.sqrt(float(np.max(np.maximum(abs(a1), abs(a2)) / amax))))
        if phases:
            p0, p1, p2, p3 = (q[4 * n + k * phases:4 * n + (k + 1) * phases] for k in range(4))
            jerks.append(np.abs(p3 - 3.0 * p2 + 3.0 * p1 - p0) / dt3)
        # never empty: a plan has one phase at least, and its middle's stencil is taken
        worst_jerk = float(np.max(np.concatenate(jerks) / jmax)) ** (1.0 / 3.0)
        return worst / LIMIT_CHECK_MARGIN, worst_jerk / LIMIT_CHECK_MARGIN

    def _joints_at(self, pos, vel):
        """
        Return joints, joint velocities and the head pose ``(X, Y, z, x, y, phi)``.

        At a tool-space state: the inverse and its directional derivative along the tool velocity
        (central difference, exact to ~1e-12 of the velocity).
        """
        q, pose = self.machine.inverse_with_pose(pos[:3], pos[3], pos[4])
        ahead, behind = _either_side(pos, vel)
        qa = self.machine.inverse(ahead[:3], ahead[3], ahead[4], check=False)
        qb = self.machine.inverse(behind[:3], behind[3], behind[4], check=False)
        return q, tuple((a - b) / (2.0 * _DERIVATIVE_STEP_S) for a, b in zip(qa, qb)), pose

    # ------------------------------------------------------------------ configuration
    def configuration_problem(
        self,
        machine: Machine,
        joint_limits: MotionLimits,
        tool_limits: MotionLimits,
        interpolation: str,
    ) -> str | None:
        """
        Say why a new machine cannot apply where the joints are, or None.

        The joints now, and at the end of the running move, must lie inside the new travel and
        stroke and be a pose of the new head.
        """
        joints = self.joints
        for label, where in (
            ('now', joints.state.position),
            (
                'at the end of the running move',
                self.goal_target if self.trajectory.moving else None,
            ),
        ):
            if where is None:
                continue
            bad = bounds_violation(joints.names, joints.bound_labels, machine.bounds, where)
            if bad is not None:
                return f'the new limits exclude the joints {label}: {bad}; move inside them first'
            try:
                machine.forward(where, (self._out.psi, self._out.theta, self._out.z))
            except (ConvergenceError, WorkspaceError) as exc:
                return f'the joints {label} are no pose of the new head: {exc}'
        return None

    def _check_configuration(self, machine, joint_limits, tool_limits, interpolation) -> None:
        self._check_interpolation(interpolation)

    def _configure_now(
        self,
        machine: Machine,
        joint_limits: MotionLimits,
        tool_limits: MotionLimits,
        interpolation: str,
    ) -> None:
        """Take a new machine, limits and interpolation (at rest, inside the new bounds)."""
        self.machine, self.joint_limits, self.tool_limits = machine, joint_limits, tool_limits
        self.interpolation = interpolation
        self.joints.set_limits(joint_limits, machine.bounds)
        self.tool.set_limits(tool_limits, self._tool_bounds())
        self.tracker.set_limits(joint_limits, machine.bounds)
        self._reset_to(self._out.state.position, self._solve_measured(self._out.state.position))

    def set_cycle_time(self, cycle_time_s: float) -> None:
        """Use a new control period from the next cycle on."""
        self.joints.set_cycle_time(cycle_time_s)
        self.tool.set_cycle_time(cycle_time_s)
        self.tracker.set_cycle_time(cycle_time_s)

    # ------------------------------------------------------------------ measured states
    def _solve_measured(self, position):
        return self.machine.forward(position, (self._out.psi, self._out.theta, self._out.z))

    def _reset_to(self, position, pose) -> None:
        self.joints.reset(position)
        self._out = self._previous = FiveAxisOutput(
            self.joints.state,
            pose.tip,
            pose.psi,
            pose.theta,
            pose.z,
            pose.x,
            pose.y,
            pose.phi,
            pose.iterations,
            False,
            0.0,
        )
        self._previous_gap_s = self.joints.cycle_time_s  # at rest: the same joints a period ago
        self._move = None
        self._joints_drive = False
        self._stop_stream()
        self._sync_tool()

    def _brake(self) -> None:
        """
        Stop as fast as the limits allow.

        In tool interpolation the stop stays on the tool path (a feed hold) when that keeps every
        joint inside its own velocity, acceleration and jerk limits; otherwise, and in joint
        interpolation, it is a joint-space stop, which ruckig holds to the joint limits exactly.
        """
        if self.interpolation == 'tool' and not self._joints_drive:
            try:
                trajectory = self.tool.stop_plan()
                if self._joint_limit_ratio(trajectory, self._before()) <= 1.0:
                    self.tool.start(trajectory, trajectory.at_time(trajectory.duration)[0])
                    return
            except (PlanError, WorkspaceError, ConvergenceError):
                pass
            self._joints_drive = True
            self._move = None  # the tip leaves the line while it brakes
        self.joints.hold()

    # ------------------------------------------------------------------ the cycle
    def step(self, now_s: float | None = None) -> FiveAxisOutput:
        """
        Run one control cycle for the time ``now_s`` (default: one period after the last).

        Never non-finite: a failed solve keeps the last pose.
        """
        if self._pending is not None:
            self._apply_pending()
        last = self._out
        try:
            state = self._stream_state(self._now(now_s))
            if state is not None:
                out = self._output_for(state, True)
            elif self.interpolation == 'tool' and not self._joints_drive:
                out = self._step_tool()
            else:
                out = self._step_joint()
        except (ConvergenceError, WorkspaceError):
            self.fk_failures += 1
            out = FiveAxisOutput(
                last.state,
                last.tip,
                last.psi,
                last.theta,
                last.z,
                last.x,
                last.y,
                last.phi,
                -1,
                self.trajectory.moving,
                self._deviation,
            )
        if self._move is not None:
            self._deviation = max(self._deviation, _segment_distance(out.tip, *self._move))
            out = FiveAxisOutput(
                out.state,
                out.tip,
                out.psi,
                out.theta,
                out.z,
                out.x,
                out.y,
                out.phi,
                out.fk_iterations,
                out.moving,
                self._deviation,
            )
            if not out.moving:
                self._finish_move()
        if self._elapsed_s > 0.0:
            self._previous, self._previous_gap_s = last, self._elapsed_s
        # else: a cycle at the last one's instant moved nothing; the cycle before stays the one
        # the jerk across the next plan's start is taken from (with it, that check was skipped)
        self._out = out
        if self._joints_drive and not self.moving:  # at rest: tool interpolation takes over again
            self._joints_drive = False
            self._sync_tool()
        return out

    def _step_joint(self) -> FiveAxisOutput:
        return self._output_for(self.joints.step(self._elapsed_s), self.moving)

    def _output_for(self, state: SliderState, moving: bool) -> FiveAxisOutput:
        """Solve the forward kinematics of commanded joints, seeded from the last cycles."""
        last, before = self._out, self._previous
        guess = (
            2.0 * last.psi - before.psi,
            2.0 * last.theta - before.theta,
            2.0 * last.z - before.z,
        )
        try:
            pose = self.machine.forward(state.position, guess)
        except ConvergenceError:
            pose = self.machine.forward(state.position, (last.psi, last.theta, last.z))
        self.last_jacobian = pose.jacobian
        return FiveAxisOutput(
            state,
            pose.tip,
            pose.psi,
            pose.theta,
            pose.z,
            pose.x,
            pose.y,
            pose.phi,
            pose.iterations,
            moving,
            0.0,
        )

    def _step_tool(self) -> FiveAxisOutput:
        s = self.tool.step(self._elapsed_s)
        q, vel, (_, _, z, _, _, _) = self._joints_at(s.position, s.velocity)
        # what is reported is the forward kinematics of the commanded joints, not the plan: an
        # inverse that is wrong then shows on tcp_pose (seeded from the plan: one Newton step)
        fk = self.machine.forward(q, (s.position[3], s.position[4], z))
        tip, psi, theta, z, x, y, phi = fk.tip, fk.psi, fk.theta, fk.z, fk.x, fk.y, fk.phi
        self.last_jacobian = fk.jacobian
        dt = self._elapsed_s
        last = self._out.state
        acc = (
            tuple((v - w) / dt for v, w in zip(vel, last.velocity))
            if dt > 0.0
            else last.acceleration
        )
        state = SliderState(q, vel, acc)
        self.joints.reset(q, vel, acc)  # the joint planner follows, to take over in joint mode
        return FiveAxisOutput(
            state, tuple(tip), psi, theta, z, x, y, phi, fk.iterations, self.tool.moving, 0.0
        )

    # ------------------------------------------------------------------ output helpers
    def sample(self, period_s: float) -> list[tuple[float, SliderState]]:
        """Sample the rest of the running plan as joint states every ``period_s``."""
        if self.tracker.active:  # a stream: the current command, one period ahead
            return [(self.joints.cycle_time_s, self.joints.state)]
        if self.trajectory is self.joints:
            return self.joints.sample(period_s)
        out = []
        prev_t, prev_v = 0.0, self._out.state.velocity
        for t, s in self.tool.sample(period_s):
            q, v, _ = self._joints_at(s.position, s.velocity)
            out.append(
                (t, SliderState(q, v, tuple((a - b) / (t - prev_t) for a, b in zip(v, prev_v))))
            )
            prev_t, prev_v = t, v
        return out

    def near_limits(self, out: FiveAxisOutput) -> list[str]:
        """List the limits the commanded joints are close to (as the head controller does)."""
        return near_limit_notes(
            self.joints, out.state.position, self.machine.head, out.psi, out.theta
        )
