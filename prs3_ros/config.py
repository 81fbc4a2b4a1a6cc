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
Mechanism and motion configuration from flat parameter dictionaries (no ROS).

The same dotted names serve the node's ROS parameters and the YAML files in ``config/``
(``prs3_kinematics: ros__parameters: {mechanism: {preset: pm1, ...}}`` flattens to
``mechanism.preset``). SI units: metres, radians, seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
from typing import Any, Mapping

from .kinematics import Leg, Mechanism, pm1, pm2

__all__ = [
    'DEFAULTS',
    'MotionLimits',
    'flatten',
    'load_parameters',
    'machine_from_params',
    'mechanism_from_params',
    'motion_limits_from_params',
    'five_axis_limits_from_params',
]

NODE_NAME = 'prs3_kinematics'

#: Every parameter with its default. Dotted names; lists are per-slider or per-leg values.
DEFAULTS: dict[str, Any] = {
    'mechanism.preset': 'pm1',  # pm1 | pm2 | custom
    'mechanism.leg_length_m': 0.2,
    'mechanism.mode': 'above',  # working mode: spherical joint above | below the slider
    'mechanism.pm1.R_m': 0.125,
    'mechanism.pm1.r_m': 0.080,
    'mechanism.pm2.a_m': 0.125,
    'mechanism.pm2.b_m': 0.150,
    'mechanism.pm2.c_m': 0.080,
    'mechanism.pm2.e_m': 0.060,
    # custom legs: 9 values each (leg 1 xyz, leg 2 xyz, leg 3 xyz), lengths 3 values
    'mechanism.custom.base_m': [0.0] * 9,
    'mechanism.custom.rail': [0.0, 0.0, 1.0] * 3,
    'mechanism.custom.normal': [0.0] * 9,
    'mechanism.custom.attach_m': [0.0] * 9,
    'mechanism.custom.length_m': [0.2] * 3,
    'limits.stroke_m': [0.105, 0.195],
    'limits.tilt_max_rad': [math.radians(60.0), math.radians(60.0)],
    'limits.cone_max_rad': 0.0,  # 0 disables the spherical-joint cone check
    'limits.max_velocity_m_s': [0.1, 0.1, 0.1],
    'limits.max_acceleration_m_s2': [1.0, 1.0, 1.0],
    'limits.max_jerk_m_s3': [20.0, 20.0, 20.0],
    # five-axis (axes: head_xy): the head on the machine's X/Y axes, tool tip in the platform frame
    # tool tip at (tool_offset_xy_m, -tool_length_m) in the platform frame
    'machine.tool_length_m': 0.1,
    'machine.tool_offset_xy_m': [0.0, 0.0],
    # origin of the head's base frame in {M} at X = Y = 0
    'machine.base_offset_m': [0.0, 0.0, 0.0],
    'machine.xy_travel_m': [-0.3, 0.3, -0.3, 0.3],  # [x min, x max, y min, y max]
    'limits.xy_max_velocity_m_s': [0.2, 0.2],
    'limits.xy_max_acceleration_m_s2': [2.0, 2.0],
    'limits.xy_max_jerk_m_s3': [40.0, 40.0],
    # tool space (interpolation: tool): [tip x, tip y, tip z in m/s...; psi, theta in rad/s...]
    'limits.tool_max_velocity': [0.05, 0.05, 0.05, 0.5, 0.5],
    'limits.tool_max_acceleration': [0.5, 0.5, 0.5, 5.0, 5.0],
    'limits.tool_max_jerk': [10.0, 10.0, 10.0, 100.0, 100.0],
}


def flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Nested mapping -> dotted keys, as ROS does with a parameter YAML file."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            out.update(flatten(value, name + '.'))
        else:
            out[name] = value
    return out


def load_parameters(path: str | Path, node_name: str = NODE_NAME) -> dict[str, Any]:
    """
    Read a ROS 2 parameter YAML file and return the node's parameters as dotted keys.

    Accepts ``node_name``, ``/node_name`` or ``/**`` as the top-level key.
    """
    import yaml

    data = yaml.safe_load(Path(path).read_text()) or {}
    for key in (node_name, '/' + node_name, '/**'):
        if key in data:
            return flatten(data[key].get('ros__parameters', {}))
    raise ValueError(f"{path}: no '{node_name}: ros__parameters:' section")


def _get(params: Mapping[str, Any], name: str) -> Any:
    return params[name] if name in params else DEFAULTS[name]


def _floats(params: Mapping[str, Any], name: str, count: int) -> list[float]:
    values = [float(v) for v in _get(params, name)]
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise ValueError(f'{name} must hold {count} finite numbers, got {values!r}')
    return values


def _triples(values: list[float]) -> list[tuple[float, float, float]]:
    """Split nine values (leg 1 xyz, leg 2 xyz, leg 3 xyz) into three vectors."""
    return list(zip(values[0::3], values[1::3], values[2::3]))


def mechanism_from_params(params: Mapping[str, Any]) -> Mechanism:
    """
    Build the :class:`~prs3_ros.kinematics.Mechanism` the parameters describe.

    Raises ``ValueError`` with the parameter's name when a value is unusable.
    """
    preset = str(_get(params, 'mechanism.preset'))
    length = float(_get(params, 'mechanism.leg_length_m'))
    stroke = tuple(_floats(params, 'limits.stroke_m', 2))
    tilt = tuple(_floats(params, 'limits.tilt_max_rad', 2))
    cone = float(_get(params, 'limits.cone_max_rad'))
    common = {
        'stroke': stroke,
        'tilt_max': tilt,
        'cone_max': cone if cone > 0.0 else None,
        'mode': str(_get(params, 'mechanism.mode')),
    }
    if preset == 'pm1':
        return pm1(
            float(_get(params, 'mechanism.pm1.R_m')),
            float(_get(params, 'mechanism.pm1.r_m')),
            length,
            **common,
        )
    if preset == 'pm2':
        return pm2(
            *(float(_get(params, f'mechanism.pm2.{k}_m')) for k in 'abce'), length, **common
        )
    if preset == 'custom':
        base = _triples(_floats(params, 'mechanism.custom.base_m', 9))
        rail = _triples(_floats(params, 'mechanism.custom.rail', 9))
        normal = _triples(_floats(params, 'mechanism.custom.normal', 9))
        attach = _triples(_floats(params, 'mechanism.custom.attach_m', 9))
        lengths = _floats(params, 'mechanism.custom.length_m', 3)
        legs = tuple(
            Leg(base=base[i], rail=rail[i], normal=normal[i], attach=attach[i], length=lengths[i])
            for i in range(3)
        )
        return Mechanism(legs=legs, **common)
    raise ValueError(f'mechanism.preset must be pm1, pm2 or custom, got {preset!r}')


@dataclass(frozen=True)
class MotionLimits:
    """Per-joint kinematic limits for trajectory generation (SI units), one value per joint."""

    max_velocity: tuple[float, ...]
    max_acceleration: tuple[float, ...]
    max_jerk: tuple[float, ...]

    def __post_init__(self) -> None:
        count = len(tuple(self.max_velocity))
        for name in ('max_velocity', 'max_acceleration', 'max_jerk'):
            values = tuple(float(v) for v in getattr(self, name))
            if (
                len(values) != count
                or count == 0
                or not all(math.isfinite(v) and v > 0.0 for v in values)
            ):
                raise ValueError(
                    f'{name} must be {count or "some"} positive finite numbers, got {values!r}'
                )
            object.__setattr__(self, name, values)

    @property
    def dofs(self) -> int:
        return len(self.max_velocity)

    def scaled(self, k: float) -> 'MotionLimits':
        """
        Return the limits of the same motion slowed in time by ``1/k``.

        Velocity scales with k, acceleration with k^2, jerk with k^3.
        """
        return MotionLimits(
            tuple(v * k for v in self.max_velocity),
            tuple(a * k * k for a in self.max_acceleration),
            tuple(j * k**3 for j in self.max_jerk),
        )

    def __add__(self, other: 'MotionLimits') -> 'MotionLimits':
        """Concatenate the joints of two limit sets (e.g. X/Y axes and sliders)."""
        return MotionLimits(
            self.max_velocity + other.max_velocity,
            self.max_acceleration + other.max_acceleration,
            self.max_jerk + other.max_jerk,
        )


def motion_limits_from_params(params: Mapping[str, Any]) -> MotionLimits:
    """Build the :class:`MotionLimits` the parameters describe; ``ValueError`` when unusable."""
    return MotionLimits(
        max_velocity=tuple(_floats(params, 'limits.max_velocity_m_s', 3)),
        max_acceleration=tuple(_floats(params, 'limits.max_acceleration_m_s2', 3)),
        max_jerk=tuple(_floats(params, 'limits.max_jerk_m_s3', 3)),
    )


def machine_from_params(params: Mapping[str, Any], mechanism: Mechanism | None = None):
    """Build the five-axis :class:`~prs3_ros.tcp.Machine` (head on X/Y axes, tool)."""
    from .tcp import Machine

    head = mechanism_from_params(params) if mechanism is None else mechanism
    length = float(_get(params, 'machine.tool_length_m'))
    if not math.isfinite(length):
        raise ValueError(f'machine.tool_length_m must be finite, got {length!r}')
    ox, oy = _floats(params, 'machine.tool_offset_xy_m', 2)
    travel = _floats(params, 'machine.xy_travel_m', 4)
    return Machine(
        head,
        tool_offset=(ox, oy, -length),
        base_offset=tuple(_floats(params, 'machine.base_offset_m', 3)),
        x_travel=(travel[0], travel[1]),
        y_travel=(travel[2], travel[3]),
    )


def five_axis_limits_from_params(params: Mapping[str, Any]) -> tuple[MotionLimits, MotionLimits]:
    """``(joint limits of X, Y, d1, d2, d3; tool-space limits of x, y, z, psi, theta)``."""
    xy = MotionLimits(
        max_velocity=tuple(_floats(params, 'limits.xy_max_velocity_m_s', 2)),
        max_acceleration=tuple(_floats(params, 'limits.xy_max_acceleration_m_s2', 2)),
        max_jerk=tuple(_floats(params, 'limits.xy_max_jerk_m_s3', 2)),
    )
    tool = MotionLimits(
        max_velocity=tuple(_floats(params, 'limits.tool_max_velocity', 5)),
        max_acceleration=tuple(_floats(params, 'limits.tool_max_acceleration', 5)),
        max_jerk=tuple(_floats(params, 'limits.tool_max_jerk', 5)),
    )
    return xy + motion_limits_from_params(params), tool
