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
What the head's and the control loop's statuses say: level, message and values, without ROS.

:func:`head_status` and :func:`loop_status` are functions of a snapshot (:class:`HeadSnapshot`,
plain values the node gathers once per /diagnostics), as moveit_servo's status is of its state:
every precedence rule is here, testable without a node, and the node only copies the result into
a ``DiagnosticStatus``. Levels are ``diagnostic_msgs/DiagnosticStatus``'s: 0 OK, 1 WARN, 2 ERROR.

The head's message, from the weakest reason to the strongest: at rest or tracking (OK); near a
limit or a singularity, a stream that braked, a goal stamp replaced by its arrival time, staged
parameters (WARN); holding (WARN: goals refused while the head holds are expected, counted, never
an ERROR); inactive (a managed node: OK) or waiting for joint_states (WARN); a goal refused and a
measured state refused in the last :data:`REFUSAL_HOLD_S` (ERROR: both named when both happened,
each in its own value); another publisher on the command topics (ERROR).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

__all__ = [
    'ERROR',
    'HeadSnapshot',
    'LoopSnapshot',
    'OK',
    'REFUSAL_HOLD_S',
    'Refusal',
    'Status',
    'WARN',
    'head_status',
    'loop_status',
]

OK, WARN, ERROR = 0, 1, 2
#: How long a refused goal or measurement keeps the head's status at ERROR (s).
REFUSAL_HOLD_S = 1.0
#: The loop's status warns above this fraction of late cycles among the recent ones.
LATE_WARN_FRACTION = 0.01


@dataclass(frozen=True)
class Status:
    """A status: level (0 OK, 1 WARN, 2 ERROR), one-line message, key-value pairs (strings)."""

    level: int
    message: str
    values: dict[str, str]


@dataclass(frozen=True)
class Refusal:
    """A refused input: why, when (node-clock s), and for a goal its limit and leg."""

    reason: str
    at_s: float
    limit: str = ''
    leg: int | None = None


@dataclass(frozen=True)
class HeadSnapshot:
    """
    What the head's status is made of, gathered at one instant ``now_s`` (node-clock seconds).

    :param mode: ``'running'``, ``'waiting for joint_states'`` or ``'command conflict'``.
    :param commanding: False for a managed node that is not active.
    :param joint_states_topic: the resolved topic measured states come on.
    :param counters: goal, measurement, hold and suppressed-cycle counts, ``held``,
        ``in_position``, the commands published so far, the process id and the mechanism's
        name: reported as they are.
    :param output: the last published cycle (a controller's ``CycleOutput`` or
        ``FiveAxisOutput``), None before the first.
    :param condition_number: the singularity measure at that pose.
    :param singular_above: the condition number above which it is near a singularity.
    :param near_limits: the joint and tilt limits the pose is close to, one line each.
    :param measured: the last valid measured joints if fresh, else None.
    :param stream: the stream tracker's figures (``controller.stream_status``).
    :param stamp_fallbacks: goal stamps replaced by their arrival time so far.
    :param stamp_problem: the latest stamp not used as it was: what was wrong and when.
    :param stamps_corrected: goal stamps mapped from another clock so far.
    :param stamp_clock: that clock's learned ``(offset s, drift ppm)`` against the node's.
    :param brake: the latest stream brake: ``(count so far, cause, what failed, when)``.
    :param pending_reason: what staged parameters wait for, None when none are staged.
    :param five_axis: the five-axis figures (interpolation, tip, moves, line deviation, tool
        limit scale), None for the head alone.
    :param held: the head holds (goals refused until resume) and why (``last_hold``).
    :param refused_while_held: goals refused because the head holds, so far.
    :param rejection: the latest refused goal (never one refused because the head holds).
    :param measurement_refusal: the latest refused measured state.
    :param conflict: who else publishes on the command topics, in mode ``command conflict``.
    """

    now_s: float
    mode: str
    commanding: bool
    joint_states_topic: str
    counters: Mapping[str, Any]
    output: Any = None
    condition_number: float | None = None
    singular_above: float = float('inf')
    near_limits: tuple[str, ...] = ()
    measured: tuple[float, ...] | None = None
    stream: Mapping[str, Any] = field(default_factory=dict)
    stamp_fallbacks: int = 0
    stamp_problem: Refusal | None = None
    stamps_corrected: int = 0
    stamp_clock: tuple[float, float] | None = None
    brake: tuple[int, str, str, float] | None = None
    pending_reason: str | None = None
    five_axis: Mapping[str, Any] | None = None
    held: bool = False
    last_hold: str | None = None
    refused_while_held: int = 0
    rejection: Refusal | None = None
    measurement_refusal: Refusal | None = None
    conflict: str | None = None


def _g(value: float) -> str:
    return f'{value:.9g}'


def _recent(refusal: Refusal | None, now_s: float) -> bool:
    return refusal is not None and now_s - refusal.at_s < REFUSAL_HOLD_S


def head_status(snap: HeadSnapshot) -> Status:
    """Return the head's status (``<node>: spindle head``) for a snapshot; see the module doc."""
    out = snap.output
    values: dict[str, str] = {'mode': snap.mode}
    values.update({k: str(v) for k, v in snap.counters.items()})
    level, message = OK, ('tracking' if out is not None and out.moving else 'at rest')
    if out is not None:
        values.update(
            {
                'psi_rad': _g(out.psi),
                'theta_rad': _g(out.theta),
                'z_m': _g(out.z),
                'parasitic_x_m': _g(out.x),
                'parasitic_y_m': _g(out.y),
                'parasitic_phi_rad': _g(out.phi),
                'fk_iterations': str(out.fk_iterations),
                'sliders_m': ' '.join(_g(v) for v in out.state.position),
            }
        )
        near = list(snap.near_limits)
        if snap.condition_number is not None:
            values['condition_number'] = f'{snap.condition_number:.4g}'
            if snap.condition_number > snap.singular_above:
                near.append(
                    f'near a singularity: condition number {snap.condition_number:.3g} > '
                    f'{snap.singular_above:g}'
                )
        if near:
            level, message = WARN, '; '.join(near)
        if snap.measured is not None:  # the largest distance of a measured joint from its command
            values['following_error_m'] = _g(
                max(abs(a - b) for a, b in zip(out.state.position, snap.measured))
            )
    values.update({k: str(v) for k, v in snap.stream.items()})
    values['stamp_fallbacks'] = str(snap.stamp_fallbacks)
    values['stamps_corrected'] = str(snap.stamps_corrected)
    if snap.stamp_clock is not None:
        values['stamp_clock_offset_s'] = f'{snap.stamp_clock[0]:.6f}'
        values['stamp_clock_drift_ppm'] = f'{snap.stamp_clock[1]:.2f}'
    if snap.brake is not None and snap.now_s - snap.brake[3] < REFUSAL_HOLD_S and level == OK:
        count, cause, why, _ = snap.brake
        level = WARN
        message = (
            f'stream braked, {why} ({count} times)'
            if cause == 'limits'
            else f'stream braked to stay inside the stroke, {why} ({count} times): without '
            'look-ahead a stream running into the stroke end is stopped short'
        )
    if _recent(snap.stamp_problem, snap.now_s) and level == OK:
        level, message = WARN, f'goal stamp {snap.stamp_problem.reason}'
    if snap.pending_reason is not None:
        values['pending_parameters'] = snap.pending_reason
        if level == OK:
            level, message = WARN, f'parameters staged: {snap.pending_reason}'
    if snap.five_axis is not None:
        values.update({k: str(v) for k, v in snap.five_axis.items()})
    if snap.last_hold is not None:
        values['last_hold'] = snap.last_hold
    values['goals_refused_while_held'] = str(snap.refused_while_held)
    if snap.held:
        level, message = max(level, WARN), f'holding: {snap.last_hold}'
        if snap.refused_while_held:
            message += f' ({snap.refused_while_held} goals refused while held)'
    if not snap.commanding:
        level, message = OK, 'inactive (managed node): nothing commanded'
    elif snap.mode == 'waiting for joint_states':
        level = WARN
        message = f'waiting for joint_states on {snap.joint_states_topic}: nothing commanded'
    refused = []
    goal = snap.rejection
    if _recent(goal, snap.now_s):
        refused.append(f'goal rejected: {goal.reason}')
        values['goal_rejected'] = goal.reason
        values['rejected_limit'] = goal.limit
        values['rejected_leg'] = '' if goal.leg is None else str(goal.leg)
    measurement = snap.measurement_refusal
    if _recent(measurement, snap.now_s):
        refused.append(f'joint_states refused: {measurement.reason}')
        values['measurement_refused'] = measurement.reason
    if refused:
        level, message = ERROR, '; '.join(refused)
    if snap.mode == 'command conflict':
        level = ERROR
        message = f'not commanding, another publisher: {snap.conflict} (resume when gone)'
    return Status(level, message, values)


@dataclass(frozen=True)
class LoopSnapshot:
    """
    What the control loop's status is made of.

    :param cycles: control cycles run since the start.
    :param late_recent: late cycles (a period over 1.5 control periods) among the last ``window``.
    :param window: the recent periods counted.
    :param rate_hz: the control rate.
    :param realtime: the scheduling obtained, one line.
    :param timing: figures already formatted or numbers (per-cycle compute time, period and
        /diagnostics cost percentiles in microseconds, late cycles since the start, goals taken,
        coalesced and dropped).
    """

    cycles: int
    late_recent: int
    window: int
    rate_hz: float
    realtime: str
    timing: Mapping[str, Any] = field(default_factory=dict)


def loop_status(snap: LoopSnapshot) -> Status:
    """Return the control loop's status (``<node>: control loop``): WARN above 1 % late."""
    values = {k: f'{v:.1f}' if isinstance(v, float) else str(v) for k, v in snap.timing.items()}
    window = max(1, snap.window)
    values.update(
        {
            'cycles': str(snap.cycles),
            'late_cycles_recent': f'{snap.late_recent} of {window}',
            'rate_hz': f'{snap.rate_hz:g}',
            'realtime': snap.realtime,
        }
    )
    if snap.late_recent > LATE_WARN_FRACTION * window:
        message = (
            f'{snap.late_recent} of the last {window} cycles late (> 1.5 periods): '
            'see realtime_priority'
        )
        return Status(WARN, message, values)
    return Status(OK, 'on time', values)
