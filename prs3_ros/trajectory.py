"""Jerk-limited slider motion with ruckig (no ROS).

Each accepted goal is planned once, state to state, from the current commanded state (position, velocity,
acceleration) with ``Ruckig.calculate``; every control cycle samples the plan at the elapsed time. That
gives the whole plan before it starts, so its position extrema can be checked against the stroke
(community ruckig does not enforce position limits), and a rejected plan leaves the running one untouched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from ruckig import ControlInterface, InputParameter, Result, Ruckig, RuckigError, Trajectory

from .config import MotionLimits

__all__ = ["PlanError", "SliderState", "SliderTrajectory"]


class PlanError(ValueError):
    """A plan that was refused: ruckig failed, or the motion would leave the stroke.

    Attributes: ``reason`` (``"ruckig"``, ``"stroke"`` or ``"non_finite"``), ``leg`` (1-based or None),
    ``value`` and ``bound`` (metres) for a stroke violation.
    """

    def __init__(self, message: str, *, reason: str, leg: int | None = None, value: float | None = None,
                 bound: float | None = None) -> None:
        super().__init__(message)
        self.reason = reason
        self.leg = leg
        self.value = value
        self.bound = bound


@dataclass(frozen=True)
class SliderState:
    """Commanded slider state: positions (m), velocities (m/s), accelerations (m/s^2), per slider."""

    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    acceleration: tuple[float, float, float]


class SliderTrajectory:
    """Plans and samples jerk-limited motion of the three sliders.

    Args:
        limits: per-slider velocity, acceleration and jerk limits.
        stroke: ``(min_m, max_m)`` every planned position must stay inside.
        cycle_time_s: control period; :meth:`step` advances by it.
        start: initial slider positions at rest (m).
    """

    def __init__(self, limits: MotionLimits, stroke: tuple[float, float], *, cycle_time_s: float,
                 start: Sequence[float]) -> None:
        if not (math.isfinite(cycle_time_s) and cycle_time_s > 0.0):
            raise ValueError(f"cycle_time_s must be positive, got {cycle_time_s!r}")
        self.cycle_time_s = float(cycle_time_s)
        self._otg = Ruckig(3)
        self.limits = limits
        self.stroke = (float(stroke[0]), float(stroke[1]))
        self._trajectory: Trajectory | None = None
        self._elapsed = 0.0
        self.reset(start)

    # ------------------------------------------------------------------ state
    def reset(self, position: Sequence[float], velocity: Sequence[float] = (0.0, 0.0, 0.0),
              acceleration: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        """Drop any plan and take the given state (m, m/s, m/s^2); at rest by default."""
        values = [tuple(float(v) for v in vec) for vec in (position, velocity, acceleration)]
        if any(len(vec) != 3 or not all(math.isfinite(v) for v in vec) for vec in values):
            raise PlanError(f"state must be three finite numbers each, got {values!r}", reason="non_finite")
        self._state = SliderState(*values)
        self._trajectory = None
        self._elapsed = 0.0

    @property
    def state(self) -> SliderState:
        """The commanded state of the last cycle."""
        return self._state

    @property
    def target(self) -> tuple[float, float, float] | None:
        """Target of the running plan, or None when idle."""
        return self._target if self._trajectory is not None else None

    @property
    def moving(self) -> bool:
        """True while a plan is running (not yet at its end)."""
        return self._trajectory is not None

    @property
    def remaining_s(self) -> float:
        """Time left in the running plan (s)."""
        if self._trajectory is None:
            return 0.0
        return max(0.0, self._trajectory.duration - self._elapsed)

    # ------------------------------------------------------------------ planning
    def _input(self) -> InputParameter:
        inp = InputParameter(3)
        inp.current_position = list(self._state.position)
        inp.current_velocity = list(self._state.velocity)
        inp.current_acceleration = list(self._state.acceleration)
        inp.max_velocity = list(self.limits.max_velocity)
        inp.max_acceleration = list(self.limits.max_acceleration)
        inp.max_jerk = list(self.limits.max_jerk)
        return inp

    def _calculate(self, inp: InputParameter) -> Trajectory:
        trajectory = Trajectory(3)
        try:
            result = self._otg.calculate(inp, trajectory)
        except RuckigError as exc:  # the Python binding throws on invalid input
            raise PlanError(f"ruckig refused the plan: {exc}".strip(), reason="ruckig") from None
        if result not in (Result.Working, Result.Finished):
            raise PlanError(f"ruckig could not plan: {result.name}", reason="ruckig")
        return trajectory

    def _check_stroke(self, trajectory: Trajectory) -> None:
        lo, hi = self.stroke
        for i, ext in enumerate(trajectory.position_extrema):
            if ext.min < lo - 1e-12:
                raise PlanError(f"leg {i + 1} trajectory reaches {ext.min:.6g} m below stroke min {lo:.6g} m "
                                f"(overshoot at t = {ext.t_min:.3f} s)", reason="stroke", leg=i + 1,
                                value=ext.min, bound=lo)
            if ext.max > hi + 1e-12:
                raise PlanError(f"leg {i + 1} trajectory reaches {ext.max:.6g} m above stroke max {hi:.6g} m "
                                f"(overshoot at t = {ext.t_max:.3f} s)", reason="stroke", leg=i + 1,
                                value=ext.max, bound=hi)

    def plan(self, target: Sequence[float]) -> float:
        """Re-plan from the current commanded state to ``target`` (m) at rest; returns the duration (s).

        Raises :class:`PlanError` (and keeps the running plan) when ruckig fails or the motion would leave
        the stroke.
        """
        tgt = tuple(float(v) for v in target)
        if len(tgt) != 3 or not all(math.isfinite(v) for v in tgt):
            raise PlanError(f"target must be three finite numbers, got {tgt!r}", reason="non_finite")
        inp = self._input()
        inp.target_position = list(tgt)
        inp.target_velocity = [0.0, 0.0, 0.0]
        inp.target_acceleration = [0.0, 0.0, 0.0]
        trajectory = self._calculate(inp)
        self._check_stroke(trajectory)
        self._trajectory = trajectory
        self._target = tgt
        self._elapsed = 0.0
        return trajectory.duration

    def hold(self) -> float:
        """Decelerate to rest within the limits (velocity control to zero); returns the time to stop (s).

        Used when a plan cannot be made: the head stops where it can, smoothly, rather than jumping.
        """
        inp = self._input()
        inp.control_interface = ControlInterface.Velocity
        inp.target_velocity = [0.0, 0.0, 0.0]
        inp.target_acceleration = [0.0, 0.0, 0.0]
        try:
            trajectory = self._calculate(inp)
        except PlanError:
            # Cannot even plan a stop (limits unusable): freeze the commanded position.
            self.reset(self._state.position)
            return 0.0
        self._trajectory = trajectory
        end, _, _ = trajectory.at_time(trajectory.duration)
        self._target = tuple(end)
        self._elapsed = 0.0
        return trajectory.duration

    def set_limits(self, limits: MotionLimits, stroke: tuple[float, float]) -> None:
        """New limits for the next plan (the running plan keeps the limits it was made with)."""
        self.limits = limits
        self.stroke = (float(stroke[0]), float(stroke[1]))

    def set_cycle_time(self, cycle_time_s: float) -> None:
        """New control period for the next :meth:`step`."""
        if not (math.isfinite(cycle_time_s) and cycle_time_s > 0.0):
            raise ValueError(f"cycle_time_s must be positive, got {cycle_time_s!r}")
        self.cycle_time_s = float(cycle_time_s)

    # ------------------------------------------------------------------ sampling
    def step(self) -> SliderState:
        """Advance one control period and return the new commanded state."""
        if self._trajectory is None:
            return self._state
        self._elapsed += self.cycle_time_s
        duration = self._trajectory.duration
        if self._elapsed >= duration:
            pos, _, _ = self._trajectory.at_time(duration)
            self._state = SliderState(tuple(pos), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
            self._trajectory = None
            return self._state
        pos, vel, acc = self._trajectory.at_time(self._elapsed)
        self._state = SliderState(tuple(pos), tuple(vel), tuple(acc))
        return self._state

    def sample(self, period_s: float, horizon_s: float | None = None) -> list[tuple[float, SliderState]]:
        """The rest of the running plan sampled every ``period_s`` (s): ``[(time_from_now, state), ...]``,
        strictly increasing times, ending exactly at the plan's end (at rest). Empty when idle."""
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
