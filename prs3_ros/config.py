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
What the node's parameters build: the head, the machine, the limits, the stream settings.

Each builder takes a parameter set (dotted names, :mod:`prs3_ros.parameters`' schema) and returns
a domain object, or raises :class:`~prs3_ros.parameters.ConfigError` naming the parameter. The
rules between parameters are named functions beside them (``check_*``, as ros2_controllers'
``validate_jtc_parameters.hpp`` is beside its YAML schema): a stroke's order, a geometry that
reaches its home pose without a singularity in its tilt range, joint names that fit the axes,
travels, fit windows, frames, limits ruckig can plan with. :func:`build_settings` applies them all
and returns the :class:`Settings` the node runs on.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Mapping

import numpy as np

from .datatypes import MIN_STREAM_DELAY_S, MotionLimits, StreamSettings
from .kinematics import ConvergenceError, Leg, Mechanism, pm1, pm2
from .machine import Machine
from .parameters import (
    choice_of,
    ConfigError,
    DEFAULT_COMMAND_TOPICS,
    DEFAULTS,
    float_of,
    floats_of,
    load_parameters,
    PARAMETERS,
    read_parameter_file,
    unknown_message,
    unknown_parameters,
    value_of,
)
from .trajectory import check_plannable

__all__ = [
    'ConfigError',
    'DEFAULTS',
    'PARAMETERS',
    'Settings',
    'build_settings',
    'check_fit_windows',
    'check_frames',
    'check_home',
    'check_joint_names',
    'check_plannable_limits',
    'check_stroke',
    'check_tilt_range',
    'check_xy_travel',
    'five_axis_limits_from_params',
    'load_parameters',
    'machine_from_params',
    'mechanism_from_params',
    'motion_limits_from_params',
    'read_parameter_file',
    'stream_settings_from_params',
]
# ConfigError, DEFAULTS, PARAMETERS, load_parameters and read_parameter_file live in
# prs3_ros.parameters; they are named here too for the tools that read a config and build from it.


# ---------------------------------------------------------------------- the head
def _triples(values: list[float]) -> list[tuple[float, float, float]]:
    """Split nine values (leg 1 xyz, leg 2 xyz, leg 3 xyz) into three vectors."""
    return list(zip(values[0::3], values[1::3], values[2::3]))


def check_stroke(params: Mapping[str, Any]) -> tuple[float, float]:
    """Return ``limits.stroke_m`` as ``(min, max)``; refuse it unless min < max."""
    stroke = tuple(floats_of(params, 'limits.stroke_m'))
    if not stroke[0] < stroke[1]:
        raise ConfigError(
            f'limits.stroke_m must be [min, max] with min < max, got {list(stroke)}',
            parameter='limits.stroke_m',
        )
    return stroke


def mechanism_from_params(params: Mapping[str, Any]) -> Mechanism:
    """
    Build the :class:`~prs3_ros.kinematics.Mechanism` the parameters describe.

    Raises :class:`ConfigError` naming the parameter when a value is unusable, including a
    geometry whose home pose the head cannot take (every failure of the kinematics is mapped).
    """
    preset = choice_of(params, 'mechanism.preset')
    stroke = check_stroke(params)
    cone = float_of(params, 'limits.cone_max_rad')
    common = {
        'stroke': stroke,
        'tilt_max': tuple(floats_of(params, 'limits.tilt_max_rad')),
        'cone_max': cone if cone > 0.0 else None,
        'mode': choice_of(params, 'mechanism.mode'),
    }
    family = f'mechanism.{preset}.*'
    try:
        if preset == 'pm1':
            mech = pm1(
                float_of(params, 'mechanism.pm1.R_m'),
                float_of(params, 'mechanism.pm1.r_m'),
                float_of(params, 'mechanism.leg_length_m'),
                **common,
            )
        elif preset == 'pm2':
            mech = pm2(
                *(float_of(params, f'mechanism.pm2.{k}_m') for k in 'abce'),
                float_of(params, 'mechanism.leg_length_m'),
                **common,
            )
        else:
            base = _triples(floats_of(params, 'mechanism.custom.base_m'))
            rail = _triples(floats_of(params, 'mechanism.custom.rail'))
            normal = _triples(floats_of(params, 'mechanism.custom.normal'))
            attach = _triples(floats_of(params, 'mechanism.custom.attach_m'))
            lengths = floats_of(params, 'mechanism.custom.length_m')
            legs = tuple(
                Leg(
                    base=base[i],
                    rail=rail[i],
                    normal=normal[i],
                    attach=attach[i],
                    length=lengths[i],
                )
                for i in range(3)
            )
            mech = Mechanism(legs=legs, **common)
        check_home(mech)
        check_tilt_range(mech)
    except ConfigError:
        raise
    except Exception as exc:  # noqa: B902 - any failure of the kinematics is a refused geometry
        raise ConfigError(f'{family}: unusable geometry: {exc}', parameter=family) from None
    return mech


def check_home(mech: Mechanism) -> None:
    """Refuse a mechanism whose home pose is unreachable or does not solve back to itself."""
    home = mech.home
    if not all(math.isfinite(v) for v in home):
        raise ValueError('no finite home height')
    try:
        d = mech.inverse_tuple(*home)
    except ValueError as exc:
        raise ValueError(
            f'the home pose (zero tilt, z = {home[2]:.6g} m) is unreachable: {exc}'
        ) from None
    back = mech.forward(d, home)
    if max(abs(a - b) for a, b in zip(back, home)) > 1e-9:
        raise ValueError('forward kinematics does not return the home pose')


#: Grid of the tilt range searched for a singularity at start-up (per tilt, per height).
TILT_CHECK_POINTS = 9


def check_tilt_range(mech: Mechanism) -> None:
    """
    Refuse a mechanism with a singularity inside its tilt range.

    Across a singularity the sliders fold back: two poses a few hundredths of a radian apart
    take the same slider positions, and the forward kinematics may return either. The
    Jacobian's determinant keeps the sign it has at home everywhere on a grid of the tilt
    range at three heights (home, and a quarter of the stroke above and below it), or the
    range crosses a singularity. Poses the inverse refuses are left out.
    """
    home = mech.home
    sign = math.copysign(1.0, float(np.linalg.det(mech.jacobian(*home))))
    quarter = 0.25 * (mech.stroke[1] - mech.stroke[0])
    tilts = [np.linspace(-t, t, TILT_CHECK_POINTS) for t in mech.tilt_max]
    for z in (home[2], home[2] - quarter, home[2] + quarter):
        for psi in tilts[0]:
            for theta in tilts[1]:
                try:
                    mech.inverse_tuple(psi, theta, z)
                    det = float(np.linalg.det(mech.jacobian(psi, theta, z)))
                except (ValueError, ConvergenceError):  # unreachable there: left out
                    continue
                if not det * sign > 0.0:
                    raise ValueError(
                        f'the tilt range crosses a singularity: at psi = {psi:.4g} rad, '
                        f'theta = {theta:.4g} rad, z = {z:.4g} m the sliders fold back (the '
                        "Jacobian's determinant changed sign from home); reduce "
                        'limits.tilt_max_rad or change the geometry'
                    )


# ---------------------------------------------------------------------- limits and the machine
def motion_limits_from_params(params: Mapping[str, Any]) -> MotionLimits:
    """Build the slider :class:`MotionLimits`; :class:`ConfigError` when unusable."""
    return MotionLimits(
        max_velocity=tuple(floats_of(params, 'limits.max_velocity_m_s')),
        max_acceleration=tuple(floats_of(params, 'limits.max_acceleration_m_s2')),
        max_jerk=tuple(floats_of(params, 'limits.max_jerk_m_s3')),
    )


def check_xy_travel(params: Mapping[str, Any]) -> tuple[tuple[float, float], tuple[float, float]]:
    """Return ``machine.xy_travel_m`` as ``((x min, x max), (y min, y max))``, each min < max."""
    travel = floats_of(params, 'machine.xy_travel_m')
    if not (travel[0] < travel[1] and travel[2] < travel[3]):
        raise ConfigError(
            f'machine.xy_travel_m must be [x min, x max, y min, y max] with each '
            f'min < max, got {travel}',
            parameter='machine.xy_travel_m',
        )
    return (travel[0], travel[1]), (travel[2], travel[3])


def machine_from_params(params: Mapping[str, Any], mechanism: Mechanism | None = None) -> Machine:
    """Build the five-axis :class:`~prs3_ros.machine.Machine` (head on X/Y axes, tool)."""
    head = mechanism_from_params(params) if mechanism is None else mechanism
    ox, oy = floats_of(params, 'machine.tool_offset_xy_m')
    x_travel, y_travel = check_xy_travel(params)
    return Machine(
        head,
        tool_offset=(ox, oy, -float_of(params, 'machine.tool_length_m')),
        base_offset=tuple(floats_of(params, 'machine.base_offset_m')),
        x_travel=x_travel,
        y_travel=y_travel,
    )


def five_axis_limits_from_params(params: Mapping[str, Any]) -> tuple[MotionLimits, MotionLimits]:
    """Return ``(joint limits of X, Y, d1, d2, d3; tool-space limits of x, y, z, psi, theta)``."""
    xy = MotionLimits(
        max_velocity=tuple(floats_of(params, 'limits.xy_max_velocity_m_s')),
        max_acceleration=tuple(floats_of(params, 'limits.xy_max_acceleration_m_s2')),
        max_jerk=tuple(floats_of(params, 'limits.xy_max_jerk_m_s3')),
    )
    tool = MotionLimits(
        max_velocity=tuple(floats_of(params, 'limits.tool_max_velocity')),
        max_acceleration=tuple(floats_of(params, 'limits.tool_max_acceleration')),
        max_jerk=tuple(floats_of(params, 'limits.tool_max_jerk')),
    )
    return xy + motion_limits_from_params(params), tool


def check_plannable_limits(limits: MotionLimits, bounds, family: str) -> None:
    """Refuse limits ruckig cannot plan with over ``bounds`` (``family`` names the parameters)."""
    try:
        check_plannable(limits, bounds)
    except ValueError as exc:
        raise ConfigError(f'{family}: {exc}', parameter=family) from None


# ---------------------------------------------------------------------- streams, names, frames
def check_fit_windows(params: Mapping[str, Any]) -> None:
    """Refuse a ``stream.max_fit_window_s`` below ``stream.fit_window_s``."""
    low = float_of(params, 'stream.fit_window_s')
    high = float_of(params, 'stream.max_fit_window_s')
    if high < low:
        raise ConfigError(
            f'stream.max_fit_window_s ({high:g} s) must be at least stream.fit_window_s '
            f'({low:g} s): the window only grows from it',
            parameter='stream.max_fit_window_s',
        )


def stream_settings_from_params(params: Mapping[str, Any]) -> StreamSettings:
    """Build the :class:`~prs3_ros.datatypes.StreamSettings` of ``stream.*``."""
    check_fit_windows(params)
    delay = float_of(params, 'stream.delay_s')
    if 0.0 < delay < MIN_STREAM_DELAY_S:
        raise ConfigError(
            f'stream.delay_s ({delay:g} s) must be 0 or at least {MIN_STREAM_DELAY_S:g} s: the '
            "stream is averaged over a window of the delay's order",
            parameter='stream.delay_s',
        )
    try:
        return StreamSettings(
            fit_window_s=float_of(params, 'stream.fit_window_s'),
            delay_s=float_of(params, 'stream.delay_s'),
            timeout_s=float_of(params, 'stream.timeout_s'),
            max_fit_window_s=float_of(params, 'stream.max_fit_window_s'),
            step_threshold_m=float_of(params, 'stream.step_threshold_m'),
            bandwidth_hz=float_of(params, 'stream.bandwidth_hz'),
            jerk_bandwidth_hz=float_of(params, 'stream.jerk_bandwidth_hz'),
        )
    except ValueError as exc:  # the schema's bounds keep every value valid: a safety net
        raise ConfigError(f'stream.*: {exc}', parameter='stream.*') from None


def check_joint_names(params: Mapping[str, Any], axes: str) -> tuple[str, ...]:
    """Return ``joint_names``: distinct, non-empty, three (``head``) or five (``head_xy``)."""
    count = 5 if axes == 'head_xy' else 3
    names = tuple(value_of(params, 'joint_names'))
    if len(names) != count or len(set(names)) != count or not all(names):
        what = 'X, Y, then the sliders' if count == 5 else 'the sliders'
        raise ConfigError(
            f'joint_names must be {count} distinct non-empty names for axes '
            f"'{axes}' ({what}), got {list(names)!r}",
            parameter='joint_names',
        )
    return names


def check_frames(params: Mapping[str, Any]) -> None:
    """Refuse an empty ``base_frame`` or ``machine_frame``."""
    for name in ('base_frame', 'machine_frame'):
        if not value_of(params, name):
            raise ConfigError(f'{name} must not be empty', parameter=name)


# ---------------------------------------------------------------------- the whole set
@dataclass(frozen=True)
class Settings:
    """Everything the node runs on, validated (SI units)."""

    mechanism: Mechanism
    limits: MotionLimits
    machine: Machine | None  # head_xy only
    five_axis_limits: tuple[MotionLimits, MotionLimits] | None  # head_xy: (joints, tool space)
    control_rate_hz: float
    joint_names: tuple[str, ...]
    base_frame: str
    command_out_type: str
    command_out_topic: str
    trajectory_sample_period_s: float
    diagnostics_rate_hz: float
    axes: str
    interpolation: str
    machine_frame: str
    start_from: str
    in_position_tolerance_m: float
    tracking: str
    stream: StreamSettings
    stamp_tolerance_s: float
    realtime_priority: int = 0
    markers_rate_hz: float = 0.0
    tool_offset: tuple[float, float, float] = (0.0, 0.0, -0.12)

    @property
    def five_axis(self) -> bool:
        """Tell whether the node drives X, Y and the sliders (``axes: head_xy``)."""
        return self.axes == 'head_xy'


def build_settings(params: Mapping[str, Any]) -> Settings:
    """
    Validate a whole parameter set and build what it describes.

    Unknown names, wrong types, out-of-bound or non-finite numbers, a mechanism that cannot take
    its home pose and motion limits ruckig cannot plan with are all :class:`ConfigError`.
    """
    unknown = unknown_parameters(list(params))
    if unknown:
        raise ConfigError(unknown_message(unknown), parameter=unknown[0])
    axes = choice_of(params, 'axes')
    mechanism = mechanism_from_params(params)
    limits = motion_limits_from_params(params)
    names = check_joint_names(params, axes)
    machine = five_limits = None
    if axes == 'head_xy':
        machine = machine_from_params(params, mechanism)
        five_limits = five_axis_limits_from_params(params)
        check_plannable_limits(five_limits[0], machine.bounds, 'limits.xy_* / limits.max_*')
    else:
        check_plannable_limits(limits, [mechanism.stroke] * limits.dofs, 'limits.max_*')
    out_type = choice_of(params, 'command_out_type')
    topic = value_of(params, 'command_out_topic') or DEFAULT_COMMAND_TOPICS.get(out_type, '')
    check_frames(params)
    return Settings(
        mechanism=mechanism,
        limits=limits,
        machine=machine,
        five_axis_limits=five_limits,
        control_rate_hz=float_of(params, 'control_rate_hz'),
        joint_names=names,
        base_frame=value_of(params, 'base_frame'),
        command_out_type=out_type,
        command_out_topic=topic,
        trajectory_sample_period_s=float_of(params, 'trajectory_sample_period_s'),
        diagnostics_rate_hz=float_of(params, 'diagnostics_rate_hz'),
        axes=axes,
        interpolation=choice_of(params, 'interpolation'),
        machine_frame=value_of(params, 'machine_frame'),
        start_from=choice_of(params, 'start_from'),
        in_position_tolerance_m=float_of(params, 'in_position_tolerance_m'),
        tracking=choice_of(params, 'tracking'),
        stream=stream_settings_from_params(params),
        stamp_tolerance_s=float_of(params, 'stream.stamp_tolerance_s'),
        realtime_priority=int(float_of(params, 'realtime_priority')),
        markers_rate_hz=float_of(params, 'markers_rate_hz'),
        tool_offset=(
            *floats_of(params, 'machine.tool_offset_xy_m'),
            -float_of(params, 'machine.tool_length_m'),
        ),
    )
