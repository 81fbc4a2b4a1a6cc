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
Jerk-limited joint motion with ruckig (no ROS): the three sliders, or any set of joints.

Each accepted goal is planned once, state to state, from the current commanded state (position,
velocity, acceleration) with ``Ruckig.calculate``; every control cycle samples the plan at the
elapsed time. That gives the whole plan before it starts, so its position extrema can be checked
against the stroke (community ruckig does not enforce position limits), and a rejected plan leaves
the running one untouched.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence

import numpy as np
from ruckig import (
    ControlInterface,
    InputParameter,
    Result,
    Ruckig,
    RuckigError,
    Synchronization,
    Trajectory,
)

from .datatypes import MotionLimits, SliderState
from .kinematics import LimitError

__all__ = [
    'Extremum',
    'PlanError',
    'SliderState',
    'SliderTrajectory',
    'calculate',
    'check_plannable',
    'phase_starts',
    'position_extrema',
]

#: Displacement, velocity and acceleration below which a joint counts as already at its target
#: (SI).
_SNAP = 1e-12
#: Relative reductions of the jerk limits for the retries of a plan ruckig failed, in turn (see
#: :func:`calculate`).
_JERK_RETRIES = (1e-9, 1e-4)


class PlanError(LimitError):
    """
    A plan that was refused: ruckig failed, or the motion would leave the bounds.

    ``reason`` (the same as ``limit``): ``"ruckig"``, ``"stroke"``, ``"non_finite"`` or
    ``"joint_limits"``; ``leg`` (1-based joint), ``value`` and ``bound`` for a bound violation.
    """

    def __init__(self, message: str, *, reason: str, **info) -> None:
        super().__init__(message, limit=reason, **info)

    @property
    def reason(self) -> str:
        return self.limit


def calculate(otg: Ruckig, inp: InputParameter, dofs: int) -> Trajectory:
    """
    Plan with ruckig, every way it can fail mapped to :class:`PlanError` (reason ``ruckig``).

    The Python binding throws ``RuckigError`` on invalid input, and ruckig 0.19's ``Result`` has
    no member for some codes (-101, a trajectory beyond its duration limit), so converting the
    result raises ``ValueError``; a finished plan must also have a finite duration.

    A failed plan is tried again with every jerk limit lower by each of :data:`_JERK_RETRIES`
    (relative) in turn: ruckig 0.19 fails "in step 1" for about half of the moves that sit on
    the border of two profile types, e.g. a rest-to-rest displacement of ``2 a^3 / j^2`` to
    rounding (0.15 m to 0.155 m at 0.1 m/s, 1 m/s^2, 20 m/s^3), and a jerk lower by 1e-9 moves
    them off it; it fails "in step 2" for a state on its own braking curve (a tool plan to the
    end of a LinuxCNC rapid: the setpoints brake at the limits the tool plan has), where the
    border is wider and 1e-4 moves it off (1e-5 does not). The plan then keeps the jerk limits
    (the lower ones), and the velocity and acceleration limits as ruckig keeps them from that
    state; ``inp`` is left as it was. When every retry fails, the first error is raised.
    """
    try:
        return _calculate_once(otg, inp, dofs)
    except PlanError as first:
        jerk = list(inp.max_jerk)
        try:
            for lower in _JERK_RETRIES:
                inp.max_jerk = [j * (1.0 - lower) for j in jerk]
                try:
                    return _calculate_once(otg, inp, dofs)
                except PlanError:
                    continue
            raise first from None
        finally:
            inp.max_jerk = jerk


def _calculate_once(otg: Ruckig, inp: InputParameter, dofs: int) -> Trajectory:
    trajectory = Trajectory(dofs)
    try:
        result = otg.calculate(inp, trajectory)
    except RuckigError as exc:
        raise PlanError(f'ruckig refused the plan: {exc}'.strip(), reason='ruckig') from None
    except ValueError as exc:  # a result code the binding's enum lacks
        raise PlanError(f'ruckig could not plan (result {exc})', reason='ruckig') from None
    if result not in (Result.Working, Result.Finished):
        raise PlanError(f'ruckig could not plan: {result.name}', reason='ruckig')
    if not math.isfinite(trajectory.duration):
        raise PlanError('ruckig returned a plan of non-finite duration', reason='ruckig')
    return trajectory


@dataclass(frozen=True)
class Extremum:
    """The lowest and highest position of one joint along a plan, and when (s from its start)."""

    lowest: float
    t_lowest: float
    highest: float
    t_highest: float


def position_extrema(
    trajectory: Trajectory, *, velocity_interface: bool = False
) -> list[Extremum]:
    """
    Return each joint's exact position range along a ruckig plan, from its jerk profiles.

    ``velocity_interface``: the plan was made with ``ControlInterface.Velocity`` (its profiles
    then end at their last phase's position; a position plan ends exactly on its target).

    Not ruckig's own ``Trajectory.position_extrema``: community ruckig 0.19 gets it wrong for
    plans from a moving state (pantor/ruckig #215, open; fixed in Pro only). On random plans of
    the sliders from random velocities and accelerations it reported a range too narrow by up to
    2.8 mm for a third of the joints (a plan overshooting the stroke passed the check), and for a
    velocity-controlled stop a minimum of 0 (every stop near the stroke failed it). Here every
    phase (the brake and acceleration pre-phases too) is a cubic ``p + v t + a t^2/2 + j t^3/6``
    whose extremes lie at its ends or where its velocity is zero: exact to rounding.
    """
    out = []
    for profile in trajectory.profiles[0]:  # state-to-state plans have one section
        first = profile.brake.p[0] if profile.brake.duration > 0.0 else profile.p[0]
        found = [first, 0.0, first, 0.0]
        start = 0.0
        for part in (profile.brake, profile.accel):  # each ends where the next part starts
            if part.duration > 0.0:
                for k in range(2):
                    start = _cubic_extrema(
                        part.p[k], part.v[k], part.a[k], part.j[k], part.t[k], start, found
                    )
        for k in range(7):
            start = _cubic_extrema(
                profile.p[k], profile.v[k], profile.a[k], profile.j[k], profile.t[k], start, found
            )
        # where the plan ends: a position plan's target (its last phase may end ulps off it);
        # a velocity plan leaves pf unset
        _note(profile.p[7] if velocity_interface else profile.pf, start, found)
        end = trajectory.duration  # the phases' sum may exceed it by rounding
        out.append(Extremum(found[0], min(found[1], end), found[2], min(found[3], end)))
    return out


def phase_starts(trajectory: Trajectory) -> list[float]:
    """
    Return the times at which a phase of any joint's jerk profile starts, sorted, from 0.

    Along a ruckig plan (its brake and acceleration pre-phases too): each joint's jerk is
    constant between two of these times, so a check that must see every jerk phase samples
    between them (a joint done before the plan's end holds still from there: a phase too). The
    plan's end is not among them.
    """
    starts = set()
    for profile in trajectory.profiles[0]:  # state-to-state plans have one section
        start = 0.0
        for part in (profile.brake, profile.accel):
            if part.duration > 0.0:
                for k in range(2):
                    if part.t[k] > 0.0:
                        starts.add(start)
                        start += part.t[k]
        for k in range(7):
            if profile.t[k] > 0.0:
                starts.add(start)
                start += profile.t[k]
        starts.add(start)  # a joint that ends before the others holds still from there
    end = trajectory.duration
    return sorted(t for t in starts if t < end)


def _note(x: float, t: float, found: list) -> None:
    if x < found[0]:
        found[0], found[1] = x, t
    if x > found[2]:
        found[2], found[3] = x, t


#: A velocity zero this close to a phase's end (s) is that end, whose state ruckig stores exactly.
_PHASE_END_S = 1e-9


def _cubic_extrema(p: float, v: float, a: float, j: float, duration: float, start, found):
    """Widen ``found`` by one phase (its start and its inner extremes); return its end time."""
    if duration <= 0.0:
        return start
    _note(p, start, found)
    times = []
    if j != 0.0:  # where v + a t + j t^2 / 2 = 0
        disc = a * a - 2.0 * j * v
        if disc >= 0.0:
            root = math.sqrt(disc)
            times += [(-a + root) / j, (-a - root) / j]
    elif a != 0.0:
        times.append(-v / a)
    for t in times:
        if _PHASE_END_S < t < duration - _PHASE_END_S:
            _note(p + t * (v + t * (0.5 * a + t * j / 6.0)), start + t, found)
    return start + duration


def check_plannable(limits: MotionLimits, bounds) -> None:
    """
    Check that ruckig can plan with ``limits`` over ``bounds`` (one ``(min, max)`` per joint).

    Two plans must succeed: every joint from rest at one end of its bounds to rest at the other,
    and a stop from full velocity and full acceleration. Limits that are positive but so small (or
    so mismatched) that a plan exceeds ruckig's numerical range fail here, before a goal meets
    them. Raises ``ValueError`` saying which.
    """
    otg = Ruckig(dofs=limits.dofs)
    inp = InputParameter(limits.dofs)
    inp.max_velocity = list(limits.max_velocity)
    inp.max_acceleration = list(limits.max_acceleration)
    inp.max_jerk = list(limits.max_jerk)
    inp.current_position = [float(lo) for lo, _ in bounds]
    inp.target_position = [float(hi) for _, hi in bounds]
    try:
        duration = calculate(otg, inp, limits.dofs).duration
        inp.current_velocity = list(limits.max_velocity)
        inp.current_acceleration = list(limits.max_acceleration)
        inp.control_interface = ControlInterface.Velocity
        inp.target_velocity = [0.0] * limits.dofs
        calculate(otg, inp, limits.dofs)
    except PlanError as exc:
        raise ValueError(f'ruckig cannot plan with these limits: {exc}') from None
    if duration > 3600.0:
        raise ValueError(f'a full-stroke move would take {duration:.3g} s: limits too small')


class SliderTrajectory:
    """
    Plans and samples jerk-limited motion of ``limits.dofs`` joints (the three sliders by default).

    :param limits: per-joint velocity, acceleration and jerk limits.
    :param bounds: ``(min, max)`` every planned position must stay inside: one pair for all joints
        (the stroke) or one pair per joint.
    :param cycle_time_s: control period; :meth:`step` advances by it.
    :param start: initial positions at rest.
    :param names: joint names for messages (default ``leg 1``, ``leg 2``, ...).
    :param bound_labels: what each joint's bounds are called in messages (default ``stroke``).
    :param units: each joint's unit in messages (default ``m``).
    :param phase_sync: plan phase-synchronised motion (every joint's profile a scaled copy of the
        others', so from rest to rest the motion is a straight line in joint space), where ruckig
        can.
    """

    def __init__(
        self,
        limits: MotionLimits,
        bounds,
        *,
        cycle_time_s: float,
        start: Sequence[float],
        names: Sequence[str] | None = None,
        bound_labels: Sequence[str] | None = None,
        units: Sequence[str] | None = None,
        phase_sync: bool = False,
    ) -> None:
        self.set_cycle_time(cycle_time_s)
        self.dofs = limits.dofs
        self._otg = Ruckig(dofs=self.dofs)  # offline: calculate() whole plans, no delta_time
        self.names = (
            tuple(names) if names is not None else tuple(f'leg {i + 1}' for i in range(self.dofs))
        )
        self.bound_labels = (
            tuple(bound_labels) if bound_labels is not None else ('stroke',) * self.dofs
        )
        self.units = tuple(units) if units is not None else ('m',) * self.dofs
        self.phase_sync = phase_sync
        self._trajectory: Trajectory | None  # the running plan; set by reset() and start()
        self._elapsed: float  # time into the running plan (s); set by start()
        self.set_limits(limits, bounds)
        self.reset(start)

    # ------------------------------------------------------------------ state
    def reset(
        self,
        position: Sequence[float],
        velocity: Sequence[float] | None = None,
        acceleration: Sequence[float] | None = None,
    ) -> None:
        """Drop any plan and take the given state (m, m/s, m/s^2); at rest by default."""
        n = self.dofs
        velocity = (0.0,) * n if velocity is None else velocity
        acceleration = (0.0,) * n if acceleration is None else acceleration
        values = [tuple(float(v) for v in vec) for vec in (position, velocity, acceleration)]
        if any(len(vec) != n or not all(math.isfinite(v) for v in vec) for vec in values):
            raise PlanError(
                f'state must be {n} finite numbers each, got {values!r}', reason='non_finite'
            )
        self._state = SliderState(*values)
        self._trajectory = None

    def adopt(self, state: SliderState) -> None:
        """Take a state computed elsewhere (the stream tracker's) as commanded; drop any plan."""
        self._state = state
        self._trajectory = None

    @property
    def state(self) -> SliderState:
        """Return the commanded state of the last cycle."""
        return self._state

    @property
    def target(self) -> tuple[float, ...] | None:
        """Target of the running plan, or None when idle."""
        return self._target if self._trajectory is not None else None

    @property
    def moving(self) -> bool:
        """Tell whether a plan is running (not yet at its end)."""
        return self._trajectory is not None

    # ------------------------------------------------------------------ planning
    def _input(self, limits: MotionLimits | None = None) -> InputParameter:
        limits = self.limits if limits is None else limits
        inp = InputParameter(self.dofs)
        if self.phase_sync:
            inp.synchronization = Synchronization.Phase
        inp.current_position = list(self._state.position)
        inp.current_velocity = list(self._state.velocity)
        inp.current_acceleration = list(self._state.acceleration)
        inp.max_velocity = list(limits.max_velocity)
        inp.max_acceleration = list(limits.max_acceleration)
        inp.max_jerk = list(limits.max_jerk)
        return inp

    def _calculate(self, inp: InputParameter) -> Trajectory:
        return calculate(self._otg, inp, self.dofs)

    def _check_stroke(self, trajectory: Trajectory) -> None:
        for i, ext in enumerate(position_extrema(trajectory)):
            lo, hi = self.bounds[i]
            label, unit = self.bound_labels[i], self.units[i]
            if ext.lowest < lo - 1e-12:
                raise PlanError(
                    f'{self.names[i]} trajectory reaches {ext.lowest:.6g} {unit} below '
                    f'{label} min {lo:.6g} {unit} (overshoot at t = {ext.t_lowest:.3f} s)',
                    reason='stroke',
                    leg=i + 1,
                    value=ext.lowest,
                    bound=lo,
                )
            if ext.highest > hi + 1e-12:
                raise PlanError(
                    f'{self.names[i]} trajectory reaches {ext.highest:.6g} {unit} above '
                    f'{label} max {hi:.6g} {unit} (overshoot at t = {ext.t_highest:.3f} s)',
                    reason='stroke',
                    leg=i + 1,
                    value=ext.highest,
                    bound=hi,
                )

    def preview(self, target: Sequence[float], limits: MotionLimits | None = None) -> Trajectory:
        """
        Return the plan :meth:`plan` would start, without starting it.

        From the current state to ``target`` at rest, inside the bounds; ``limits`` overrides the
        limits for this plan only.
        """
        tgt = tuple(float(v) for v in target)
        if len(tgt) != self.dofs or not all(math.isfinite(v) for v in tgt):
            raise PlanError(
                f'target must be {self.dofs} finite numbers, got {tgt!r}', reason='non_finite'
            )
        inp = self._input(limits)
        # A joint already at its target (to 1e-12) and at rest (to 1e-12) is put there exactly:
        # ruckig's profile for a displacement of a few ulps can swing by micrometres (seen with
        # phase sync).
        pos, vel, acc = (
            list(inp.current_position),
            list(inp.current_velocity),
            list(inp.current_acceleration),
        )
        for i in range(self.dofs):
            if abs(tgt[i] - pos[i]) <= _SNAP and abs(vel[i]) <= _SNAP and abs(acc[i]) <= _SNAP:
                pos[i], vel[i], acc[i] = tgt[i], 0.0, 0.0
        inp.current_position, inp.current_velocity, inp.current_acceleration = pos, vel, acc
        inp.target_position = list(tgt)
        inp.target_velocity = [0.0] * self.dofs
        inp.target_acceleration = [0.0] * self.dofs
        trajectory = self._calculate(inp)
        self._check_stroke(trajectory)
        return trajectory

    def start(self, trajectory: Trajectory, target: Sequence[float]) -> float:
        """Run a previewed plan from now; returns its duration (s)."""
        self._trajectory = trajectory
        self._target = tuple(float(v) for v in target)
        self._elapsed = 0.0
        return trajectory.duration

    def plan(self, target: Sequence[float]) -> float:
        """
        Re-plan from the current commanded state to ``target`` (m) at rest.

        Returns the duration (s).

        Raises :class:`PlanError` (and keeps the running plan) when ruckig fails or the motion
        would leave the bounds.
        """
        return self.start(self.preview(target), target)

    def stop_plan(self) -> Trajectory:
        """
        Return the fastest stop within the limits from the current state, without starting it.

        Velocity control to zero; raises :class:`PlanError` when ruckig cannot plan it.
        """
        inp = self._input()
        inp.control_interface = ControlInterface.Velocity
        inp.target_velocity = [0.0] * self.dofs
        inp.target_acceleration = [0.0] * self.dofs
        return self._calculate(inp)

    def hold(self) -> float:
        """
        Decelerate to rest within the limits (velocity control to zero).

        Returns the time to stop (s).

        Used when a plan cannot be made: the head stops where it can, smoothly, rather than
        jumping.
        """
        try:
            trajectory = self.stop_plan()
        except PlanError:
            # Cannot even plan a stop (limits unusable): freeze the commanded position.
            self.reset(self._state.position)
            return 0.0
        return self.start(trajectory, trajectory.at_time(trajectory.duration)[0])

    def set_limits(self, limits: MotionLimits, bounds) -> None:
        """Set limits and position bounds for the next plan (the running plan keeps its own)."""
        if limits.dofs != self.dofs:
            raise ValueError(
                f'limits for {limits.dofs} joints given to a {self.dofs}-joint trajectory'
            )
        pairs = (
            [tuple(float(v) for v in b) for b in bounds]
            if np.ndim(bounds) == 2
            else [(float(bounds[0]), float(bounds[1]))] * self.dofs
        )
        if len(pairs) != self.dofs:
            raise ValueError(f'bounds must be one (min, max) pair or {self.dofs} of them')
        self.limits = limits
        self.bounds = pairs

    def set_cycle_time(self, cycle_time_s: float) -> None:
        """Set the control period for the next :meth:`step`."""
        if not (math.isfinite(cycle_time_s) and cycle_time_s > 0.0):
            raise ValueError(f'cycle_time_s must be positive, got {cycle_time_s!r}')
        self.cycle_time_s = float(cycle_time_s)

    # ------------------------------------------------------------------ sampling
    def step(self, elapsed_s: float | None = None) -> SliderState:
        """
        Advance by ``elapsed_s`` (default one control period); return the new commanded state.

        The node passes the time since the last cycle, so each command is the plan's state at its
        own cycle's time: a late cycle commands where the plan is by then.
        """
        if self._trajectory is None:
            return self._state
        self._elapsed += self.cycle_time_s if elapsed_s is None else elapsed_s
        duration = self._trajectory.duration
        if self._elapsed >= duration:
            pos, _, _ = self._trajectory.at_time(duration)
            self._state = SliderState(tuple(pos), (0.0,) * self.dofs, (0.0,) * self.dofs)
            self._trajectory = None
            return self._state
        pos, vel, acc = self._trajectory.at_time(self._elapsed)
        self._state = SliderState(tuple(pos), tuple(vel), tuple(acc))
        return self._state

    def sample(
        self, period_s: float, horizon_s: float | None = None
    ) -> list[tuple[float, SliderState]]:
        """
        Sample the rest of the running plan every ``period_s`` (s).

        Returns ``[(time_from_now, state), ...]``: strictly increasing times, ending exactly at
        the plan's end (at rest).

        Empty when idle.
        """
        if self._trajectory is None:
            return []
        remaining = self._trajectory.duration - self._elapsed
        if horizon_s is not None:
            remaining = min(remaining, horizon_s)
        count = max(1, int(math.ceil(remaining / period_s - 1e-9)))
        out = []
        for k in range(1, count + 1):
            t = min(k * period_s, remaining)
            pos, vel, acc = self._trajectory.at_time(self._elapsed + t)
            out.append((t, SliderState(tuple(pos), tuple(vel), tuple(acc))))
        return out
