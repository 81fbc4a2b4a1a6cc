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
The node's parameters without ROS: one schema, typed validation, and what they build.

The same dotted names serve the node's ROS parameters and the YAML files in ``config/``
(``/**/prs3_kinematics: ros__parameters: {mechanism: {preset: pm1, ...}}`` flattens to
``mechanism.preset``). SI units: metres, radians, seconds.

:data:`PARAMETERS` is the schema (default, description, bounds, choices, whether it is read at
start-up only). :func:`coerce` turns what ROS hands over into the declared type (an integer where a
double is declared is accepted, the most common ROS 2 parameter annoyance), and
:func:`build_settings` validates a whole parameter set and builds everything the node runs on.
Every failure is a :class:`ConfigError` that names the parameter; nothing else escapes.
"""

from __future__ import annotations

from dataclasses import dataclass
import difflib
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .kinematics import ConvergenceError, Leg, Mechanism, pm1, pm2

__all__ = [
    'ConfigError',
    'DEFAULTS',
    'MotionLimits',
    'PARAMETERS',
    'ParamSpec',
    'Settings',
    'build_settings',
    'coerce',
    'five_axis_limits_from_params',
    'flatten',
    'load_parameters',
    'read_parameter_file',
    'machine_from_params',
    'mechanism_from_params',
    'motion_limits_from_params',
    'unknown_parameters',
]

NODE_NAME = 'prs3_kinematics'
#: Parameters rclpy itself declares on every node, and prefixes of families it owns.
ROS_OWNED = ('use_sim_time', 'start_type_description_service')
ROS_OWNED_PREFIXES = ('qos_overrides.',)


class ConfigError(ValueError):
    """
    A parameter value the node cannot run on.

    :ivar parameter: the parameter's dotted name (or a family such as ``mechanism.*``).
    """

    def __init__(self, message: str, *, parameter: str) -> None:
        super().__init__(message)
        self.parameter = parameter


@dataclass(frozen=True)
class ParamSpec:
    """
    One parameter: default, meaning, and what values it takes.

    :param default: default value; its type is the parameter's type (a list of floats is a double
        array, of strings a string array).
    :param description: what it is, with the unit in brackets.
    :param bounds: ``(lo, hi)`` every number (each element of an array) must lie in.
    :param count: the array length, where it is fixed.
    :param choices: the allowed strings.
    :param read_only: read at start-up only (``ros2 param set`` refuses it).
    """

    default: Any
    description: str
    bounds: tuple[float, float] | None = None
    count: int | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = False

    @property
    def kind(self) -> str:
        """Return the type: ``bool``, ``int``, ``float``, ``str``, ``float[]`` or ``str[]``."""
        d = self.default
        if isinstance(d, bool):
            return 'bool'
        if isinstance(d, int):
            return 'int'
        if isinstance(d, float):
            return 'float'
        if isinstance(d, str):
            return 'str'
        return 'str[]' if d and isinstance(d[0], str) else 'float[]'


_LEN = (1e-3, 10.0)  # any link, radius or distance of the head [m]
_COORD = (-10.0, 10.0)  # any coordinate of the head or machine [m]
_V, _A, _J = (1e-5, 10.0), (1e-4, 1e3), (1e-3, 1e5)  # m/s, m/s^2, m/s^3 (rad for tool tilts)

#: The schema of every node parameter.
PARAMETERS: dict[str, ParamSpec] = {
    'mechanism.preset': ParamSpec(
        'pm1',
        'pm1 | pm2 | custom (legs from mechanism.custom.*)',
        choices=('pm1', 'pm2', 'custom'),
    ),
    'mechanism.leg_length_m': ParamSpec(0.2, 'link length of pm1/pm2 legs [m]', _LEN),
    'mechanism.mode': ParamSpec(
        'above',
        "working mode: 'above' (spherical joint above the slider) or 'below'",
        choices=('above', 'below'),
    ),
    'mechanism.pm1.R_m': ParamSpec(0.125, 'PM I base circumradius R [m]', _LEN),
    'mechanism.pm1.r_m': ParamSpec(0.080, 'PM I platform circumradius r [m]', _LEN),
    'mechanism.pm2.a_m': ParamSpec(0.125, 'PM II half distance B1B2 a [m]', _LEN),
    'mechanism.pm2.b_m': ParamSpec(0.150, 'PM II distance O_B B3 b [m]', _LEN),
    'mechanism.pm2.c_m': ParamSpec(0.080, 'PM II half distance S1S2 c [m]', _LEN),
    'mechanism.pm2.e_m': ParamSpec(0.060, 'PM II distance O_m S3 e [m]', _LEN),
    'mechanism.custom.base_m': ParamSpec(
        [0.0] * 9, 'custom legs: rail origins in the base frame, 3 x xyz [m]', _COORD, 9
    ),
    'mechanism.custom.rail': ParamSpec(
        [0.0, 0.0, 1.0] * 3, 'custom legs: unit rail directions, 3 x xyz', (-1.0, 1.0), 9
    ),
    'mechanism.custom.normal': ParamSpec(
        [0.0] * 9, 'custom legs: unit leg-plane normals (revolute axes), 3 x xyz', (-1.0, 1.0), 9
    ),
    'mechanism.custom.attach_m': ParamSpec(
        [0.0] * 9, 'custom legs: spherical joints in the platform frame, 3 x xyz [m]', _COORD, 9
    ),
    'mechanism.custom.length_m': ParamSpec([0.2] * 3, 'custom legs: link lengths [m]', _LEN, 3),
    'limits.stroke_m': ParamSpec([0.105, 0.195], 'slider stroke [min, max] [m]', _COORD, 2),
    'limits.tilt_max_rad': ParamSpec(
        [math.radians(30.0)] * 2, 'tilt limits [|psi| max, |theta| max] [rad]', (1e-3, 1.4), 2
    ),
    'limits.cone_max_rad': ParamSpec(
        0.0, 'spherical-joint cone half-angle [rad]; 0 disables the check', (0.0, math.pi)
    ),
    'limits.max_velocity_m_s': ParamSpec([0.1] * 3, 'per-slider velocity limit [m/s]', _V, 3),
    'limits.max_acceleration_m_s2': ParamSpec(
        [1.0] * 3, 'per-slider acceleration limit [m/s^2]', _A, 3
    ),
    'limits.max_jerk_m_s3': ParamSpec([20.0] * 3, 'per-slider jerk limit [m/s^3]', _J, 3),
    # five-axis (axes: head_xy): the head on the machine's X/Y axes, tool tip in the platform frame
    'machine.tool_length_m': ParamSpec(
        0.1,
        'head_xy: tool tip at (tool_offset_xy_m, -tool_length_m) in the platform frame [m]',
        (-1.0, 1.0),
    ),
    'machine.tool_offset_xy_m': ParamSpec(
        [0.0, 0.0], 'head_xy: lateral tool tip offset in the platform frame [m]', (-1.0, 1.0), 2
    ),
    'machine.base_offset_m': ParamSpec(
        [0.0, 0.0, 0.0],
        "head_xy: origin of the head's base frame in the machine frame at X = Y = 0 [m]",
        _COORD,
        3,
    ),
    'machine.xy_travel_m': ParamSpec(
        [-0.3, 0.3, -0.3, 0.3],
        'head_xy: [x min, x max, y min, y max] travel of the X/Y axes [m]',
        (-100.0, 100.0),
        4,
    ),
    'limits.xy_max_velocity_m_s': ParamSpec(
        [0.2, 0.2], 'head_xy: X, Y velocity limits [m/s]', _V, 2
    ),
    'limits.xy_max_acceleration_m_s2': ParamSpec(
        [2.0, 2.0], 'head_xy: X, Y acceleration limits [m/s^2]', _A, 2
    ),
    'limits.xy_max_jerk_m_s3': ParamSpec([40.0, 40.0], 'head_xy: X, Y jerk limits [m/s^3]', _J, 2),
    'limits.tool_max_velocity': ParamSpec(
        [0.05, 0.05, 0.05, 0.5, 0.5], 'interpolation tool: [x, y, z m/s; psi, theta rad/s]', _V, 5
    ),
    'limits.tool_max_acceleration': ParamSpec(
        [0.5, 0.5, 0.5, 5.0, 5.0], 'interpolation tool: [x, y, z m/s^2; psi, theta rad/s^2]', _A, 5
    ),
    'limits.tool_max_jerk': ParamSpec(
        [10.0, 10.0, 10.0, 100.0, 100.0],
        'interpolation tool: [x, y, z m/s^3; psi, theta rad/s^3]',
        _J,
        5,
    ),
    # the node
    'control_rate_hz': ParamSpec(500.0, 'control loop rate [Hz]', (1.0, 2000.0)),
    'joint_names': ParamSpec(
        ['slider_1', 'slider_2', 'slider_3'],
        'joint names: the sliders (head), or X, Y then the sliders (head_xy)',
    ),
    'base_frame': ParamSpec('prs3_base', 'frame of pose goals and of every published pose'),
    'command_out_type': ParamSpec(
        'none',
        'extra ros2_control output: none | Float64MultiArray | JointTrajectory',
        choices=('none', 'Float64MultiArray', 'JointTrajectory'),
    ),
    'command_out_topic': ParamSpec(
        '',
        "topic of that output ('' = slider_position_controller/commands or "
        'slider_trajectory_controller/joint_trajectory)',
    ),
    'trajectory_sample_period_s': ParamSpec(
        0.01, 'point spacing of JointTrajectory output [s]', (0.001, 1.0)
    ),
    'diagnostics_rate_hz': ParamSpec(10.0, 'rate of /diagnostics [Hz]', (0.1, 100.0)),
    'markers_rate_hz': ParamSpec(
        10.0,
        'rate of the RViz MarkerArray on markers (rails, sliders, links, joints, platform, '
        'tool, parasitic offset x10); 0: none [Hz]',
        (0.0, 100.0),
    ),
    'realtime_priority': ParamSpec(
        0,
        'SCHED_FIFO priority of the control thread, with memory locked (0: normal scheduling); '
        'refused by the system: a WARN and normal scheduling; start-up only',
        (0, 99),
        read_only=True,
    ),
    'axes': ParamSpec(
        'head',
        "joints driven: 'head' (three sliders, pose_goal) or 'head_xy' (X, Y and the "
        'sliders, tool_goal with tool-centre-point compensation); start-up only',
        choices=('head', 'head_xy'),
        read_only=True,
    ),
    'interpolation': ParamSpec(
        'joint',
        "head_xy: 'joint' (ruckig in joint space) or 'tool' (ruckig in tool space, the "
        'tip on the straight line)',
        choices=('joint', 'tool'),
    ),
    'machine_frame': ParamSpec('prs3_machine', 'head_xy: frame of tool_goal and tcp_pose'),
    'start_from': ParamSpec(
        'joint_states',
        "what is commanded first: 'joint_states' (nothing until a valid measured "
        "state arrives, then that state) or 'home' (home at once); start-up only",
        choices=('joint_states', 'home'),
        read_only=True,
    ),
    'tracking': ParamSpec(
        'stream',
        "'stream': stamped goals that form a stream are followed without lag (a single goal, "
        "a step and a stream's end are planned to rest); 'point': every goal planned to rest",
        choices=('stream', 'point'),
    ),
    'stream.fit_window_s': ParamSpec(
        0.03, 'stream: goals stamped this long before the newest are fitted [s]', (0.001, 1.0)
    ),
    'stream.delay_s': ParamSpec(
        0.0, 'stream: the reference is evaluated this long in the past [s]', (0.0, 0.5)
    ),
    'stream.timeout_s': ParamSpec(
        0.1,
        'stream: a stream without a goal for this long has ended and is brought to rest on its '
        'last goal; shorter holes are bridged by extrapolation [s]',
        (0.001, 10.0),
    ),
    'stream.max_fit_window_s': ParamSpec(
        0.1,
        'stream: where goals are noisy the fit window grows up to this [s]',
        (0.001, 1.0),
    ),
    'stream.step_threshold_m': ParamSpec(
        1e-3,
        'stream: a goal this far from where the stream was going, in any joint, is a step '
        'and planned to rest [m]',
        (1e-7, 1.0),
    ),
    'stream.bandwidth_hz': ParamSpec(
        30.0,
        'stream: bandwidth of the small-error correction (lowered automatically where '
        'goals are noisy) [Hz]',
        (0.0, 200.0),
    ),
    'stream.jerk_bandwidth_hz': ParamSpec(
        2.0, "stream: bandwidth of the estimate of the stream's jerk [Hz]", (0.0, 100.0)
    ),
    'stream.stamp_tolerance_s': ParamSpec(
        0.5,
        'stream: a goal stamp further than this from its arrival time is replaced by the '
        'arrival time, with a WARN [s]',
        (1e-3, 60.0),
    ),
    'in_position_tolerance_m': ParamSpec(
        1e-6,
        'in_position is true at rest within this distance of the last goal, commanded and '
        'measured joints [m]',
        (1e-9, 1e-2),
    ),
}

#: Every parameter with its default.
DEFAULTS: dict[str, Any] = {name: spec.default for name, spec in PARAMETERS.items()}

DEFAULT_COMMAND_TOPICS = {
    'Float64MultiArray': 'slider_position_controller/commands',
    'JointTrajectory': 'slider_trajectory_controller/joint_trajectory',
}


# ---------------------------------------------------------------------- types and names
def coerce(name: str, value: Any) -> Any:
    """
    Return ``value`` as the type :data:`PARAMETERS` declares for ``name``.

    Integers are accepted where a double is declared (and integral doubles where an integer is);
    anything else of the wrong type is a :class:`ConfigError`. Bounds are not checked here.
    """
    spec = PARAMETERS.get(name)
    if spec is None:
        raise ConfigError(unknown_message([name]), parameter=name)
    kind = spec.kind

    def number(v: Any, integer: bool) -> float | int:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(f'{name} takes numbers, got {v!r}', parameter=name)
        if integer:
            if isinstance(v, float) and not v.is_integer():
                raise ConfigError(f'{name} takes an integer, got {v!r}', parameter=name)
            return int(v)
        return float(v)

    if kind == 'bool':
        if not isinstance(value, bool):
            raise ConfigError(f'{name} takes true or false, got {value!r}', parameter=name)
        return value
    if kind in ('int', 'float'):
        return number(value, kind == 'int')
    if kind == 'str':
        if not isinstance(value, str):
            raise ConfigError(f'{name} takes a string, got {value!r}', parameter=name)
        return value
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
        raise ConfigError(f'{name} takes a list, got {value!r}', parameter=name)
    if kind == 'str[]':
        if not all(isinstance(v, str) for v in value):
            raise ConfigError(f'{name} takes a list of strings, got {value!r}', parameter=name)
        return list(value)
    return [number(v, False) for v in value]


def _known(name: str) -> bool:
    return name in PARAMETERS or name in ROS_OWNED or name.startswith(ROS_OWNED_PREFIXES)


def unknown_parameters(names: Sequence[str]) -> list[str]:
    """Return the names in ``names`` that are neither the node's nor rclpy's own, sorted."""
    return sorted(n for n in names if not _known(n))


def unknown_message(names: Sequence[str]) -> str:
    """Say which parameter names are unknown, each with the nearest known name."""
    parts = []
    for name in names:
        near = difflib.get_close_matches(name, list(PARAMETERS), n=1, cutoff=0.6)
        parts.append(f"'{name}'" + (f" (did you mean '{near[0]}'?)" if near else ''))
    return (
        f'unknown parameter{"s" if len(names) > 1 else ""} {", ".join(parts)}; known: '
        + ', '.join(PARAMETERS)
    )


# ---------------------------------------------------------------------- YAML files
def flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Flatten a nested mapping into dotted keys, as ROS does with a parameter YAML file."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            out.update(flatten(value, name + '.'))
        else:
            out[name] = value
    return out


def _matches(key: str, node_name: str, namespace: str) -> bool:
    """Tell whether a YAML top-level key selects the node (rcl's forms, wildcard ``/**``)."""
    full = f'{namespace.rstrip("/")}/{node_name}' if namespace else f'/{node_name}'
    if key in ('/**', node_name, full):
        return True
    if key.startswith('/**/'):
        return key[4:] == node_name
    return False


def read_parameter_file(path: str | Path) -> Mapping[str, Any]:
    """Read a ROS 2 parameter YAML file; :class:`ConfigError` (one line) if unreadable."""
    import yaml

    try:
        data = yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        raise ConfigError(
            f'cannot read parameter file {path}: {exc.strerror}', parameter='--params-file'
        ) from None
    except yaml.YAMLError as exc:
        where = getattr(exc, 'problem_mark', None)
        line = f' at line {where.line + 1}' if where is not None else ''
        raise ConfigError(
            f'parameter file {path} is not valid YAML{line}: {getattr(exc, "problem", exc)}',
            parameter='--params-file',
        ) from None
    if not isinstance(data, Mapping):
        raise ConfigError(
            f'parameter file {path} holds no node sections', parameter='--params-file'
        )
    return data


def load_parameters(
    path: str | Path, node_name: str = NODE_NAME, namespace: str = ''
) -> dict[str, Any]:
    """
    Read a ROS 2 parameter YAML file and return the node's parameters as dotted keys.

    Keys select the node as rcl does: ``/**``, ``/**/node_name``, ``node_name`` or
    ``/namespace/node_name``; where several match, the more specific one wins. Raises
    :class:`ConfigError` (one line, with the file's name) for a missing or malformed file or one
    with no section for the node.
    """
    data = read_parameter_file(path)
    found: dict[str, Any] = {}
    matched = False

    def rank(key: Any) -> int:  # applied in this order, so the most specific key wins
        return 0 if key == '/**' else 1 if str(key).startswith('/**/') else 2

    for key in sorted(data, key=rank):
        if isinstance(key, str) and _matches(key, node_name, namespace):
            section = data[key]
            params = section.get('ros__parameters') if isinstance(section, Mapping) else None
            if not isinstance(params, Mapping):
                raise ConfigError(
                    f"parameter file {path}: '{key}' has no 'ros__parameters:'",
                    parameter='--params-file',
                )
            found.update(flatten(params))
            matched = True
    if not matched:
        raise ConfigError(
            f'parameter file {path} has no section for {node_name} (expected '
            f"'/**/{node_name}:', '{node_name}:' or '/**:')",
            parameter='--params-file',
        )
    return found


# ---------------------------------------------------------------------- values
def _get(params: Mapping[str, Any], name: str) -> Any:
    value = params[name] if name in params else DEFAULTS[name]
    return coerce(name, value)


def _floats(params: Mapping[str, Any], name: str, count: int | None = None) -> list[float]:
    """Return a float array parameter, checked for its length, finiteness and bounds."""
    values = _get(params, name)
    spec = PARAMETERS[name]
    count = spec.count if count is None else count
    if count is not None and len(values) != count:
        raise ConfigError(
            f'{name} must hold {count} numbers, got {len(values)}: {values!r}', parameter=name
        )
    for v in values:
        _check_number(name, v, spec)
    return values


def _float(params: Mapping[str, Any], name: str) -> float:
    value = _get(params, name)
    _check_number(name, value, PARAMETERS[name])
    return value


def _check_number(name: str, value: float, spec: ParamSpec) -> None:
    if not math.isfinite(value):
        raise ConfigError(f'{name} must be finite, got {value!r}', parameter=name)
    if spec.bounds is not None and not (spec.bounds[0] <= value <= spec.bounds[1]):
        raise ConfigError(
            f'{name} value {value:.6g} outside [{spec.bounds[0]:g}, {spec.bounds[1]:g}]',
            parameter=name,
        )


def _choice(params: Mapping[str, Any], name: str) -> str:
    value = _get(params, name)
    choices = PARAMETERS[name].choices
    if choices is not None and value not in choices:
        raise ConfigError(
            f'{name} must be one of {" | ".join(choices)}, got {value!r}', parameter=name
        )
    return value


def _triples(values: list[float]) -> list[tuple[float, float, float]]:
    """Split nine values (leg 1 xyz, leg 2 xyz, leg 3 xyz) into three vectors."""
    return list(zip(values[0::3], values[1::3], values[2::3]))


def mechanism_from_params(params: Mapping[str, Any]) -> Mechanism:
    """
    Build the :class:`~prs3_ros.kinematics.Mechanism` the parameters describe.

    Raises :class:`ConfigError` naming the parameter when a value is unusable, including a
    geometry whose home pose the head cannot take (every failure of the kinematics is mapped).
    """
    preset = _choice(params, 'mechanism.preset')
    stroke = tuple(_floats(params, 'limits.stroke_m'))
    if not stroke[0] < stroke[1]:
        raise ConfigError(
            f'limits.stroke_m must be [min, max] with min < max, got {list(stroke)}',
            parameter='limits.stroke_m',
        )
    cone = _float(params, 'limits.cone_max_rad')
    common = {
        'stroke': stroke,
        'tilt_max': tuple(_floats(params, 'limits.tilt_max_rad')),
        'cone_max': cone if cone > 0.0 else None,
        'mode': _choice(params, 'mechanism.mode'),
    }
    family = f'mechanism.{preset}.*' if preset != 'custom' else 'mechanism.custom.*'
    try:
        if preset == 'pm1':
            mech = pm1(
                _float(params, 'mechanism.pm1.R_m'),
                _float(params, 'mechanism.pm1.r_m'),
                _float(params, 'mechanism.leg_length_m'),
                **common,
            )
        elif preset == 'pm2':
            mech = pm2(
                *(_float(params, f'mechanism.pm2.{k}_m') for k in 'abce'),
                _float(params, 'mechanism.leg_length_m'),
                **common,
            )
        else:
            base = _triples(_floats(params, 'mechanism.custom.base_m'))
            rail = _triples(_floats(params, 'mechanism.custom.rail'))
            normal = _triples(_floats(params, 'mechanism.custom.normal'))
            attach = _triples(_floats(params, 'mechanism.custom.attach_m'))
            lengths = _floats(params, 'mechanism.custom.length_m')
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
        _check_home(mech)
        _check_tilt_range(mech)
    except ConfigError:
        raise
    except Exception as exc:  # noqa: B902 - any failure of the kinematics is a refused geometry
        raise ConfigError(f'{family}: unusable geometry: {exc}', parameter=family) from None
    return mech


def _check_home(mech: Mechanism) -> None:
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


def _check_tilt_range(mech: Mechanism) -> None:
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
        """Return the number of joints."""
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
    """Build the slider :class:`MotionLimits`; :class:`ConfigError` when unusable."""
    return MotionLimits(
        max_velocity=tuple(_floats(params, 'limits.max_velocity_m_s')),
        max_acceleration=tuple(_floats(params, 'limits.max_acceleration_m_s2')),
        max_jerk=tuple(_floats(params, 'limits.max_jerk_m_s3')),
    )


def machine_from_params(params: Mapping[str, Any], mechanism: Mechanism | None = None):
    """Build the five-axis :class:`~prs3_ros.tcp.Machine` (head on X/Y axes, tool)."""
    from .tcp import Machine

    head = mechanism_from_params(params) if mechanism is None else mechanism
    ox, oy = _floats(params, 'machine.tool_offset_xy_m')
    travel = _floats(params, 'machine.xy_travel_m')
    if not (travel[0] < travel[1] and travel[2] < travel[3]):
        raise ConfigError(
            f'machine.xy_travel_m must be [x min, x max, y min, y max] with each '
            f'min < max, got {travel}',
            parameter='machine.xy_travel_m',
        )
    return Machine(
        head,
        tool_offset=(ox, oy, -_float(params, 'machine.tool_length_m')),
        base_offset=tuple(_floats(params, 'machine.base_offset_m')),
        x_travel=(travel[0], travel[1]),
        y_travel=(travel[2], travel[3]),
    )


def five_axis_limits_from_params(params: Mapping[str, Any]) -> tuple[MotionLimits, MotionLimits]:
    """Return ``(joint limits of X, Y, d1, d2, d3; tool-space limits of x, y, z, psi, theta)``."""
    xy = MotionLimits(
        max_velocity=tuple(_floats(params, 'limits.xy_max_velocity_m_s')),
        max_acceleration=tuple(_floats(params, 'limits.xy_max_acceleration_m_s2')),
        max_jerk=tuple(_floats(params, 'limits.xy_max_jerk_m_s3')),
    )
    tool = MotionLimits(
        max_velocity=tuple(_floats(params, 'limits.tool_max_velocity')),
        max_acceleration=tuple(_floats(params, 'limits.tool_max_acceleration')),
        max_jerk=tuple(_floats(params, 'limits.tool_max_jerk')),
    )
    return xy + motion_limits_from_params(params), tool


# ---------------------------------------------------------------------- the whole set
@dataclass(frozen=True)
class Settings:
    """Everything the node runs on, validated (SI units)."""

    mechanism: Mechanism
    limits: MotionLimits
    machine: Any  # prs3_ros.tcp.Machine in head_xy, else None
    five_axis_limits: tuple[MotionLimits, MotionLimits] | None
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
    stream: Any  # prs3_ros.tracking.StreamSettings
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
    from .trajectory import check_plannable

    axes = _choice(params, 'axes')
    mechanism = mechanism_from_params(params)
    limits = motion_limits_from_params(params)
    count = 5 if axes == 'head_xy' else 3
    names = tuple(_get(params, 'joint_names'))
    if len(names) != count or len(set(names)) != count or not all(names):
        what = 'X, Y, then the sliders' if count == 5 else 'the sliders'
        raise ConfigError(
            f'joint_names must be {count} distinct non-empty names for axes '
            f"'{axes}' ({what}), got {list(names)!r}",
            parameter='joint_names',
        )
    machine = five_limits = None
    if axes == 'head_xy':
        machine = machine_from_params(params, mechanism)
        five_limits = five_axis_limits_from_params(params)
        checks = ((five_limits[0], machine.bounds, 'limits.xy_* / limits.max_*'),)
    else:
        checks = ((limits, [mechanism.stroke] * 3, 'limits.max_*'),)
    for lim, bounds, family in checks:
        try:
            check_plannable(lim, bounds)
        except ValueError as exc:
            raise ConfigError(f'{family}: {exc}', parameter=family) from None
    out_type = _choice(params, 'command_out_type')
    topic = _get(params, 'command_out_topic') or DEFAULT_COMMAND_TOPICS.get(out_type, '')
    for name in ('base_frame', 'machine_frame'):
        if not _get(params, name):
            raise ConfigError(f'{name} must not be empty', parameter=name)
    return Settings(
        mechanism=mechanism,
        limits=limits,
        machine=machine,
        five_axis_limits=five_limits,
        control_rate_hz=_float(params, 'control_rate_hz'),
        joint_names=names,
        base_frame=_get(params, 'base_frame'),
        command_out_type=out_type,
        command_out_topic=topic,
        trajectory_sample_period_s=_float(params, 'trajectory_sample_period_s'),
        diagnostics_rate_hz=_float(params, 'diagnostics_rate_hz'),
        axes=axes,
        interpolation=_choice(params, 'interpolation'),
        machine_frame=_get(params, 'machine_frame'),
        start_from=_choice(params, 'start_from'),
        in_position_tolerance_m=_float(params, 'in_position_tolerance_m'),
        tracking=_choice(params, 'tracking'),
        stream=_stream_settings(params),
        stamp_tolerance_s=_float(params, 'stream.stamp_tolerance_s'),
        realtime_priority=int(_float(params, 'realtime_priority')),
        markers_rate_hz=_float(params, 'markers_rate_hz'),
        tool_offset=(
            *_floats(params, 'machine.tool_offset_xy_m'),
            -_float(params, 'machine.tool_length_m'),
        ),
    )


def _stream_settings(params: dict):
    from .tracking import StreamSettings  # ruckig; imported here, config stays light

    try:
        return StreamSettings(
            fit_window_s=_float(params, 'stream.fit_window_s'),
            delay_s=_float(params, 'stream.delay_s'),
            timeout_s=_float(params, 'stream.timeout_s'),
            max_fit_window_s=_float(params, 'stream.max_fit_window_s'),
            step_threshold_m=_float(params, 'stream.step_threshold_m'),
            bandwidth_hz=_float(params, 'stream.bandwidth_hz'),
            jerk_bandwidth_hz=_float(params, 'stream.jerk_bandwidth_hz'),
        )
    except ValueError as exc:
        raise ConfigError(f'stream: {exc}') from None
