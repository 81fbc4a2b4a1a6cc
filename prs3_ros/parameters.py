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
The node's parameters without ROS: their schema, typed access, and the files that hold them.

The same dotted names serve the node's ROS parameters and the YAML files in ``config/``
(``/**/prs3_kinematics: ros__parameters: {mechanism: {preset: pm1, ...}}`` flattens to
``mechanism.preset``). SI units: metres, radians, seconds.

:data:`PARAMETERS` is the schema (default, description, bounds, choices, whether it is read at
start-up only). :func:`coerce` turns what ROS hands over into the declared type (an integer where
a double is declared is accepted, the most common ROS 2 parameter annoyance); the ``*_of``
getters read one parameter of a set, checked against its spec; :func:`unknown_message` names the
nearest known name of a misspelt one; :func:`load_parameters` reads a parameter file as rcl does.
What the parameters build (the head, the machine, the limits) is :mod:`prs3_ros.config`'s. Every
failure is a :class:`ConfigError` that names the parameter. Imports nothing of the package.
"""

from __future__ import annotations

from dataclasses import dataclass
import difflib
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

__all__ = [
    'ConfigError',
    'DEFAULT_COMMAND_TOPICS',
    'DEFAULTS',
    'NODE_NAME',
    'PARAMETERS',
    'ParamSpec',
    'choice_of',
    'coerce',
    'flatten',
    'float_of',
    'floats_of',
    'load_parameters',
    'read_parameter_file',
    'unknown_message',
    'unknown_parameters',
    'value_of',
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
        0.0,
        'stream: the reference is evaluated this long in the past (0, or at least 1e-4) [s]',
        (0.0, 0.5),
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
        'stream: a goal stamp further than this from its arrival time is on another clock, '
        'whose offset and drift are learned (its goals take their arrival times until then) [s]',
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
    """
    Tell whether a YAML top-level key selects the node, as rcl matches it.

    The key is a node's full name (one without a leading ``/`` is taken from the root, so a bare
    ``node_name`` selects only the node outside any namespace), each ``/``-separated part equal
    to the name's, ``*`` standing for one part and ``**`` for any number of them (none too):
    ``/**``, ``/**/node_name``, ``/head1/*``. The namespace is given with or without its
    leading and trailing ``/`` (``''`` or ``'/'`` for none).
    """
    name = [part for part in namespace.split('/') if part] + [node_name]
    pattern = key if key.startswith('/') else f'/{key}'
    return _parts_match(pattern.split('/')[1:], name)


def _parts_match(pattern: list[str], name: list[str]) -> bool:
    if not pattern:
        return not name
    head, rest = pattern[0], pattern[1:]
    if head == '**':
        return any(_parts_match(rest, name[i:]) for i in range(len(name) + 1))
    return bool(name) and head in ('*', name[0]) and _parts_match(rest, name[1:])


def read_parameter_file(path: str | Path) -> Mapping[str, Any]:
    """
    Read a ROS 2 parameter YAML file; :class:`ConfigError` (one line) if unreadable.

    The file is given to the YAML reader as bytes, as rcl gives it to libyaml: the reader finds
    the encoding (UTF-8, or UTF-16 with its byte order mark), and a file in none of them is
    refused as invalid YAML, as a stray control character is.
    """
    import yaml

    try:
        data = yaml.safe_load(Path(path).read_bytes())
    except OSError as exc:
        raise ConfigError(
            f'cannot read parameter file {path}: {exc.strerror}', parameter='--params-file'
        ) from None
    except yaml.YAMLError as exc:
        where = getattr(exc, 'problem_mark', None)
        line = f' at line {where.line + 1}' if where is not None else ''
        problem = getattr(exc, 'problem', None) or ' '.join(str(exc).split())
        raise ConfigError(
            f'parameter file {path} is not valid YAML{line}: {problem}',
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

    Keys select the node as rcl does (:func:`_matches`: ``/**``, ``/**/node_name``,
    ``/namespace/node_name``, ``node_name`` for a node outside any namespace), and where several
    set a parameter the one later in the file wins, as it does for the node itself (rcl applies
    the sections in file order, whatever their wildcards). Raises :class:`ConfigError` (one line,
    with the file's name) for a missing or malformed file or one with no section for the node.
    """
    data = read_parameter_file(path)
    found: dict[str, Any] = {}
    matched = False
    for key in data:  # in file order: a later section overrides an earlier one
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
def value_of(params: Mapping[str, Any], name: str) -> Any:
    """Return parameter ``name`` of ``params`` (its default when absent) as its declared type."""
    value = params[name] if name in params else DEFAULTS[name]
    return coerce(name, value)


def floats_of(params: Mapping[str, Any], name: str, count: int | None = None) -> list[float]:
    """Return a float array parameter, checked for its length, finiteness and bounds."""
    values = value_of(params, name)
    spec = PARAMETERS[name]
    count = spec.count if count is None else count
    if count is not None and len(values) != count:
        raise ConfigError(
            f'{name} must hold {count} numbers, got {len(values)}: {values!r}', parameter=name
        )
    for v in values:
        _check_number(name, v, spec)
    return values


def float_of(params: Mapping[str, Any], name: str) -> float:
    """Return a number parameter, checked for finiteness and its bounds."""
    value = value_of(params, name)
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


def choice_of(params: Mapping[str, Any], name: str) -> str:
    """Return a string parameter, checked against its choices."""
    value = value_of(params, name)
    choices = PARAMETERS[name].choices
    if choices is not None and value not in choices:
        raise ConfigError(
            f'{name} must be one of {" | ".join(choices)}, got {value!r}', parameter=name
        )
    return value
