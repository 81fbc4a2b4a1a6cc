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
The spindle-head control step without ROS.

Goal checking, compensated inverse kinematics, ruckig slider motion, and forward kinematics of the
commanded sliders every cycle.

The node (:mod:`prs3_ros.node`) only converts messages and calls this class, so everything here is
testable and measurable without DDS.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence

from .config import MotionLimits
from .kinematics import ConvergenceError, LimitError, Mechanism, WorkspaceError
from .trajectory import PlanError, SliderState, SliderTrajectory

__all__ = ['CycleOutput', 'GoalRejected', 'SpindleHeadController']

#: Fraction of the stroke (and of the tilt limits) within which a state counts as "near a limit".
NEAR_LIMIT_FRACTION = 0.02


class GoalRejected(LimitError):
    """
    A goal that was not accepted; the running motion is untouched.

    ``limit``: ``"non_finite"``, ``"quaternion"``, ``"frame"``, ``"axes"``, ``"tilt"``,
    ``"reach"``, ``"stroke"``, ``"cone"``, ``"xy_travel"``, ``"trajectory_stroke"``,
    ``"joint_limits"`` or ``"ruckig"``.
    """


class GoalLog:
    """What both controllers count and remember about goals, for /diagnostics."""

    def __init__(self) -> None:
        self.goals_accepted = 0
        self.goals_rejected = 0
        self.fk_failures = 0
        self.holds = 0
        self.last_rejection: GoalRejected | None = None
        self.last_hold_reason: str | None = None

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
        """Turn a refused plan into a rejected goal; a ruckig failure also makes the head hold."""
        if exc.reason == 'ruckig':
            trajectory.hold()
            self.holds += 1
            self.last_hold_reason = str(exc)
        return self._rejected_limit(
            exc, limit='trajectory_stroke' if exc.reason == 'stroke' else None
        )

    def _accepted(self) -> None:
        self.goals_accepted += 1
        self.last_rejection = None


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


class SpindleHeadController(GoalLog):
    """
    Goal -> compensated IK -> ruckig -> commanded sliders -> seeded forward kinematics.

    :param mechanism: the head's kinematics and limits.
    :param limits: per-slider velocity, acceleration and jerk limits.
    :param cycle_time_s: control period (s).
    :param start: initial slider positions (m); default the mechanism's home.
    """

    def __init__(
        self,
        mechanism: Mechanism,
        limits: MotionLimits,
        *,
        cycle_time_s: float,
        start: Sequence[float] | None = None,
    ) -> None:
        super().__init__()
        self.mechanism = mechanism
        self.limits = limits
        home = mechanism.inverse_tuple(*mechanism.home)
        self.trajectory = SliderTrajectory(
            limits,
            mechanism.stroke,
            cycle_time_s=cycle_time_s,
            start=home if start is None else start,
        )
        self._pending: tuple[Mechanism, MotionLimits] | None = None
        self._pose = self._solve_pose(self.trajectory.state.position, None)
        self._previous_pose = self._pose
        self._last_iterations = 0

    # ------------------------------------------------------------------ inputs
    def set_measured(self, position: Sequence[float]) -> bool:
        """
        Start from measured slider positions (m).

        Only before the first accepted goal, and only at positions forward kinematics can
        resolve; returns whether they were taken.
        """
        if self.goals_accepted or self.trajectory.moving:
            return False
        pos = tuple(float(v) for v in position)
        if len(pos) != 3 or not all(math.isfinite(v) for v in pos):
            return False
        try:
            pose = self._solve_pose(pos, self._pose[:3])
        except (ConvergenceError, WorkspaceError):
            return False
        self.trajectory.reset(pos)
        self._pose = self._previous_pose = pose
        return True

    def submit(self, psi: float, theta: float, z: float) -> tuple[float, float, float]:
        """
        Check a goal and, if it passes, re-plan towards it from the current commanded state.

        Returns the slider targets (m). Raises :class:`GoalRejected` with the reason otherwise; the
        running motion then continues unchanged. A ruckig failure makes the head hold (decelerate
        to rest).
        """
        try:
            target = self.mechanism.inverse_tuple(psi, theta, z)
        except WorkspaceError as exc:
            raise self._rejected_limit(exc) from None
        try:
            self.trajectory.plan(target)
        except PlanError as exc:
            raise self._rejected_plan(exc, self.trajectory) from None
        self._accepted()
        return target

    def configure(self, mechanism: Mechanism, limits: MotionLimits) -> bool:
        """
        Stage a new mechanism and limits.

        They take effect at the start of a cycle while the head is at rest (never mid-motion:
        ruckig would otherwise brake 'as fast as possible' to the new limits).

        Returns True when applied at once.
        """
        self._pending = (mechanism, limits)
        return self._apply_pending()

    def _apply_pending(self) -> bool:
        if self._pending is None or self.trajectory.moving:
            return False
        mechanism, limits = self._pending
        self._pending = None
        self.mechanism = mechanism
        self.limits = limits
        self.trajectory.set_limits(limits, mechanism.stroke)
        try:
            self._pose = self._previous_pose = self._solve_pose(
                self.trajectory.state.position, self._pose[:3]
            )
        except (ConvergenceError, WorkspaceError):
            self.fk_failures += 1
        return True

    @property
    def pending_configuration(self) -> bool:
        """Tell whether a staged configuration waits for the head to come to rest."""
        return self._pending is not None

    # ------------------------------------------------------------------ the cycle
    def _solve_pose(self, position, guess):
        res = self.mechanism.forward_solve(position, guess)
        self._last_iterations = res.iterations
        return (res.psi, res.theta, res.z, res.x, res.y, res.phi)

    def step(self) -> CycleOutput:
        """
        Run one control cycle.

        Advance the plan, then solve the forward kinematics of the commanded sliders, seeded from
        the previous cycle.

        Never returns a non-finite value: a failed forward solve keeps the last valid pose
        (and counts in :attr:`fk_failures`).
        """
        self._apply_pending()
        state = self.trajectory.step()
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
        return CycleOutput(state, psi, theta, z, x, y, phi, iterations, self.trajectory.moving)

    def set_cycle_time(self, cycle_time_s: float) -> None:
        """Use a new control period from the next cycle on."""
        self.trajectory.set_cycle_time(cycle_time_s)

    def sample(self, period_s: float):
        """Sample the rest of the running plan every ``period_s`` (for JointTrajectory output)."""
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
