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
The parameter schema's typed access and files, and each named rule of the configuration.

Every refusal word for word with the parameter it names, every rule at its edge (a bound is
inclusive, min < max is strict, 2 % is the margin), and every value of a whole set reaching the
field of :class:`~prs3_ros.config.Settings` it is meant for (each parameter given a value of its
own, so two swapped fields show). Mechanisms are compared with the factories called directly;
the two geometric checks with stub mechanisms whose answers the test chose.
"""

import math

from prs3_ros import config, parameters
from prs3_ros.config import (
    build_settings,
    check_fit_windows,
    check_frames,
    check_home,
    check_joint_names,
    check_plannable_limits,
    check_stroke,
    check_tilt_range,
    check_xy_travel,
    five_axis_limits_from_params,
    machine_from_params,
    mechanism_from_params,
    motion_limits_from_params,
    stream_settings_from_params,
)
from prs3_ros.datatypes import MotionLimits, StreamSettings
from prs3_ros.kinematics import ConvergenceError, pm1, pm2
from prs3_ros.parameters import (
    choice_of,
    coerce,
    ConfigError,
    DEFAULT_COMMAND_TOPICS,
    DEFAULTS,
    flatten,
    float_of,
    floats_of,
    load_parameters,
    PARAMETERS,
    ParamSpec,
    read_parameter_file,
    unknown_message,
    unknown_parameters,
    value_of,
)
import pytest


def refusal(call, *args):
    """Return ``(parameter, message)`` of the ConfigError ``call(*args)`` raises."""
    with pytest.raises(ConfigError) as err:
        call(*args)
    return err.value.parameter, str(err.value)


# ---------------------------------------------------------------- the schema's types
def test_a_specs_type_is_its_defaults():
    kinds = {
        True: 'bool',
        3: 'int',
        0.5: 'float',
        'x': 'str',
        ('a', 'b'): 'str[]',
        (0.1, 0.2): 'float[]',
        (): 'float[]',
    }
    for default, kind in kinds.items():
        assert ParamSpec(list(default) if isinstance(default, tuple) else default, '').kind == kind
    assert {name for name, spec in PARAMETERS.items() if spec.read_only} == {
        'realtime_priority',
        'axes',
        'start_from',
    }
    assert DEFAULT_COMMAND_TOPICS == {
        'Float64MultiArray': 'slider_position_controller/commands',
        'JointTrajectory': 'slider_trajectory_controller/joint_trajectory',
    }


def test_every_default_satisfies_its_own_spec():
    for name, spec in PARAMETERS.items():
        value = value_of({}, name)
        assert value == spec.default or list(value) == list(spec.default), name
        if spec.kind in ('int', 'float'):
            float_of({}, name)
        elif spec.kind == 'float[]':
            floats_of({}, name)
        elif spec.choices:
            assert choice_of({}, name) == spec.default


@pytest.mark.parametrize(
    'name, given, expected',
    [
        ('control_rate_hz', 250, 250.0),
        ('control_rate_hz', 250.5, 250.5),
        ('realtime_priority', 80.0, 80),
        ('realtime_priority', 7, 7),
        ('base_frame', 'head', 'head'),
        ('joint_names', ('a', 'b', 'c'), ['a', 'b', 'c']),
        ('limits.stroke_m', (1, 2), [1.0, 2.0]),
        ('limits.stroke_m', [], []),
    ],
)
def test_coerce_turns_what_ros_gives_into_the_declared_type(name, given, expected):
    value = coerce(name, given)
    assert value == expected and type(value) is type(expected)
    if isinstance(value, list):
        assert all(type(v) is type(e) for v, e in zip(value, expected))


@pytest.mark.parametrize(
    'name, given, message',
    [
        ('control_rate_hz', 'fast', "control_rate_hz takes numbers, got 'fast'"),
        ('control_rate_hz', True, 'control_rate_hz takes numbers, got True'),
        ('control_rate_hz', None, 'control_rate_hz takes numbers, got None'),
        ('realtime_priority', 80.5, 'realtime_priority takes an integer, got 80.5'),
        ('realtime_priority', False, 'realtime_priority takes numbers, got False'),
        ('base_frame', 3, 'base_frame takes a string, got 3'),
        ('limits.stroke_m', 0.1, 'limits.stroke_m takes a list, got 0.1'),
        ('limits.stroke_m', 'ab', "limits.stroke_m takes a list, got 'ab'"),
        ('limits.stroke_m', b'ab', "limits.stroke_m takes a list, got b'ab'"),
        ('limits.stroke_m', [0.1, 'x'], "limits.stroke_m takes numbers, got 'x'"),
        ('limits.stroke_m', [0.1, True], 'limits.stroke_m takes numbers, got True'),
        ('joint_names', ['a', 2], "joint_names takes a list of strings, got ['a', 2]"),
    ],
)
def test_coerce_refuses_a_wrong_type_naming_the_parameter(name, given, message):
    assert refusal(coerce, name, given) == (name, message)


def test_a_bool_parameter_takes_only_true_or_false(monkeypatch):
    monkeypatch.setitem(PARAMETERS, 'flag', ParamSpec(False, 'a flag'))
    assert coerce('flag', True) is True and coerce('flag', False) is False
    assert refusal(coerce, 'flag', 1) == ('flag', 'flag takes true or false, got 1')
    assert refusal(coerce, 'flag', 'true') == ('flag', "flag takes true or false, got 'true'")


def test_an_unknown_name_is_refused_by_coerce_and_the_getters():
    parameter, message = refusal(coerce, 'control_rate_hs', 1.0)
    assert parameter == 'control_rate_hs'
    assert message.startswith(
        "unknown parameter 'control_rate_hs' (did you mean 'control_rate_hz'?); known: "
    )


# ---------------------------------------------------------------- names
def test_rclpys_own_parameters_are_known_and_everything_else_is_listed_sorted():
    names = [
        'zeta',
        'use_sim_time',
        'start_type_description_service',
        'qos_overrides./joint_commands.publisher.depth',
        'qos_override',
        'alpha',
        'control_rate_hz',
    ]
    assert unknown_parameters(names) == ['alpha', 'qos_override', 'zeta']
    assert unknown_parameters([]) == []


def test_the_unknown_message_suggests_only_close_names_and_lists_every_known_one():
    known = ', '.join(PARAMETERS)
    assert unknown_message(['control_rate_hs']) == (
        f"unknown parameter 'control_rate_hs' (did you mean 'control_rate_hz'?); known: {known}"
    )
    assert unknown_message(['zzz', 'base_fram']) == (
        f"unknown parameters 'zzz', 'base_fram' (did you mean 'base_frame'?); known: {known}"
    )


# ---------------------------------------------------------------- files
def test_flatten_joins_nested_keys_with_dots():
    tree = {'a': {'b': {'c': 1}, 'd': [1, 2]}, 'e': 'x', 'f': {}}
    assert flatten(tree) == {'a.b.c': 1, 'a.d': [1, 2], 'e': 'x'}
    assert flatten({'b': 2}, 'p.') == {'p.b': 2}


def write(tmp_path, text):
    path = tmp_path / 'params.yaml'
    path.write_text(text)
    return path


def section(key, **values):
    body = ''.join(f'    {k}: {v}\n' for k, v in values.items())
    return f'{key}:\n  ros__parameters:\n{body}'


KEYS = (
    '/**',
    '/**/prs3_kinematics',
    'prs3_kinematics',
    '/prs3_kinematics',
    '/head1/prs3_kinematics',
    'head1/prs3_kinematics',
    '/*/prs3_kinematics',
    '/head1/*',
    '/*',
    '/**/*',
    '/**/head1/prs3_kinematics',
    '/a/**',
    '/**/a/**/prs3_kinematics',
    '/head2/prs3_kinematics',
    '/**/prs3_kinematic',
    '/**/prs3_kinematicsX',
    'other_node',
)
#: The keys that select prs3_kinematics in each namespace, as rclpy itself applied the file.
SELECTED = {
    '': {'/**', '/**/prs3_kinematics', 'prs3_kinematics', '/prs3_kinematics', '/*', '/**/*'},
    '/head1': {
        '/**',
        '/**/prs3_kinematics',
        '/head1/prs3_kinematics',
        'head1/prs3_kinematics',
        '/*/prs3_kinematics',
        '/head1/*',
        '/**/*',
        '/**/head1/prs3_kinematics',
    },
    '/a/head1': {
        '/**',
        '/**/prs3_kinematics',
        '/**/*',
        '/**/head1/prs3_kinematics',
        '/a/**',
        '/**/a/**/prs3_kinematics',
    },
}


def keyed_file(tmp_path, keys):
    """Each key sets a parameter of its own (its index) and ``last`` (so the last one shows)."""
    text = ''.join(
        f"'{key}':\n  ros__parameters:\n    p{i}: {i}\n    last: {i}\n"
        for i, key in enumerate(keys)
    )
    return write(tmp_path, text)


@pytest.mark.parametrize('namespace', sorted(SELECTED))
def test_a_section_selects_the_node_as_rcl_does(tmp_path, namespace):
    path = keyed_file(tmp_path, KEYS)
    chosen = [i for i, key in enumerate(KEYS) if key in SELECTED[namespace]]
    got = load_parameters(path, namespace=namespace)
    assert got == {**{f'p{i}': i for i in chosen}, 'last': chosen[-1]}
    # a namespace given with a trailing slash is the same namespace
    if namespace:
        assert load_parameters(path, namespace=namespace + '/') == got
    lone = keyed_file(tmp_path, [key for key in KEYS if key not in SELECTED[namespace]])
    parameter, message = refusal(load_parameters, lone, 'prs3_kinematics', namespace)
    assert parameter == '--params-file'
    assert message == (
        f'parameter file {lone} has no section for prs3_kinematics (expected '
        "'/**/prs3_kinematics:', 'prs3_kinematics:' or '/**:')"
    )


def test_a_later_section_overrides_an_earlier_one_whatever_their_wildcards(tmp_path):
    path = write(
        tmp_path,
        section('/head1/prs3_kinematics', base_frame='full', machine_frame='full')
        + section('/**/prs3_kinematics', base_frame='wild', axes='head')
        + section('/**', machine_frame='all', control_rate_hz=100.0),
    )
    assert load_parameters(path, namespace='/head1') == {
        'base_frame': 'wild',
        'machine_frame': 'all',
        'axes': 'head',
        'control_rate_hz': 100.0,
    }
    assert load_parameters(path, node_name='another') == {
        'machine_frame': 'all',
        'control_rate_hz': 100.0,
    }


def test_a_selected_section_must_hold_ros_parameters(tmp_path):
    for text in ('prs3_kinematics:\n  params:\n    a: 1\n', 'prs3_kinematics: 3\n'):
        path = write(tmp_path, text)
        assert refusal(load_parameters, path) == (
            '--params-file',
            f"parameter file {path}: 'prs3_kinematics' has no 'ros__parameters:'",
        )
    path = write(tmp_path, 'prs3_kinematics:\n  ros__parameters: [1, 2]\n')
    assert 'has no' in refusal(load_parameters, path)[1]
    # keys that are not strings (a YAML number) select nothing
    path = write(tmp_path, '5:\n  ros__parameters:\n    a: 1\n' + section('/**', a=2))
    assert load_parameters(path) == {'a': 2}


def test_a_file_that_is_not_a_mapping_or_not_yaml_is_one_line(tmp_path):
    for text in ('- a\n- b\n', '3\n', ''):
        path = write(tmp_path, text)
        assert refusal(read_parameter_file, path) == (
            '--params-file',
            f'parameter file {path} holds no node sections',
        )
    path = write(tmp_path, 'a: 1\nb: [1, 2\n')
    assert refusal(read_parameter_file, path) == (
        '--params-file',
        f"parameter file {path} is not valid YAML at line 3: expected ',' or ']', but got "
        "'<stream end>'",
    )
    missing = tmp_path / 'none.yaml'
    assert refusal(read_parameter_file, missing) == (
        '--params-file',
        f'cannot read parameter file {missing}: No such file or directory',
    )
    assert read_parameter_file(write(tmp_path, 'a: {b: 1}\n')) == {'a': {'b': 1}}


@pytest.mark.parametrize(
    'content, problem',
    [
        (b'a: 1\nb: \x07\n', 'unacceptable character #x0007: special characters are not allowed'),
        (b'a: caf\xe9\n', 'unacceptable character #x00e9: invalid continuation byte'),
    ],
    ids=['control character', 'latin-1'],
)
def test_a_file_yaml_cannot_decode_is_one_line_too(tmp_path, content, problem):
    """Both were a traceback (exit 1) or two lines at the node's start-up."""
    from prs3_ros.runtime import check_params_files

    path = tmp_path / 'bad.yaml'
    path.write_bytes(content)
    for call, arg in ((read_parameter_file, path), (check_params_files, ['--params-file', path])):
        parameter, message = refusal(call, arg)
        assert parameter == '--params-file' and '\n' not in message, message
        assert message.startswith(f'parameter file {path} is not valid YAML: {problem}'), message


def test_a_utf16_file_with_its_byte_order_mark_is_read():
    import tempfile

    text = '/**/prs3_kinematics:\n  ros__parameters:\n    base_frame: b\n'
    with tempfile.NamedTemporaryFile(suffix='.yaml', delete=False) as f:
        f.write(text.encode('utf-16'))
    assert load_parameters(f.name) == {'base_frame': 'b'}


@pytest.mark.parametrize('namespace', ['head1', '/head1', '/head1/', 'head1/'])
def test_a_namespace_with_or_without_its_slashes_is_one_namespace(tmp_path, namespace):
    path = keyed_file(tmp_path, KEYS)
    chosen = [i for i, key in enumerate(KEYS) if key in SELECTED['/head1']]
    assert load_parameters(path, namespace=namespace) == {
        **{f'p{i}': i for i in chosen},
        'last': chosen[-1],
    }
    root = [i for i, key in enumerate(KEYS) if key in SELECTED['']]
    assert load_parameters(path, namespace='/')['last'] == root[-1]


def test_every_part_of_a_namespace_counts(tmp_path):
    path = write(
        tmp_path,
        section('/robotX/prs3_kinematics', a=1) + section('/robot/prs3_kinematics', b=2),
    )
    assert load_parameters(path, namespace='/robotX') == {'a': 1}
    assert load_parameters(path, namespace='/robot') == {'b': 2}


# ---------------------------------------------------------------- typed getters
def test_value_of_gives_the_default_for_an_absent_name_and_the_given_one_coerced():
    assert value_of({}, 'control_rate_hz') == 500.0
    assert value_of({'control_rate_hz': 250}, 'control_rate_hz') == 250.0
    assert value_of({'base_frame': ''}, 'base_frame') == ''


def test_number_bounds_are_inclusive_and_finite():
    lo, hi = PARAMETERS['control_rate_hz'].bounds
    assert float_of({'control_rate_hz': lo}, 'control_rate_hz') == lo
    assert float_of({'control_rate_hz': hi}, 'control_rate_hz') == hi
    assert refusal(float_of, {'control_rate_hz': math.nextafter(hi, 1e9)}, 'control_rate_hz') == (
        'control_rate_hz',
        'control_rate_hz value 2000 outside [1, 2000]',
    )
    assert refusal(float_of, {'control_rate_hz': 0.5}, 'control_rate_hz') == (
        'control_rate_hz',
        'control_rate_hz value 0.5 outside [1, 2000]',
    )
    for bad in (math.nan, math.inf, -math.inf):
        assert refusal(float_of, {'control_rate_hz': bad}, 'control_rate_hz') == (
            'control_rate_hz',
            f'control_rate_hz must be finite, got {bad!r}',
        )
    # a parameter without bounds takes any finite number
    spec = ParamSpec(0.0, 'free')
    assert spec.bounds is None


def test_array_getters_check_the_count_and_every_element():
    assert floats_of({'limits.stroke_m': [0.1, 0.2]}, 'limits.stroke_m') == [0.1, 0.2]
    assert refusal(floats_of, {'limits.stroke_m': [0.1, 0.2, 0.3]}, 'limits.stroke_m') == (
        'limits.stroke_m',
        'limits.stroke_m must hold 2 numbers, got 3: [0.1, 0.2, 0.3]',
    )
    assert floats_of({'limits.stroke_m': [0.1]}, 'limits.stroke_m', count=1) == [0.1]
    assert refusal(floats_of, {'limits.max_jerk_m_s3': [20, 1e6, 20]}, 'limits.max_jerk_m_s3') == (
        'limits.max_jerk_m_s3',
        'limits.max_jerk_m_s3 value 1e+06 outside [0.001, 100000]',
    )
    assert refusal(floats_of, {'limits.stroke_m': [0.1, math.nan]}, 'limits.stroke_m') == (
        'limits.stroke_m',
        'limits.stroke_m must be finite, got nan',
    )
    # the joint names have no fixed count
    assert PARAMETERS['joint_names'].count is None


def test_choices_are_checked():
    assert choice_of({'tracking': 'point'}, 'tracking') == 'point'
    assert refusal(choice_of, {'tracking': 'Point'}, 'tracking') == (
        'tracking',
        "tracking must be one of stream | point, got 'Point'",
    )
    assert choice_of({'base_frame': 'anything'}, 'base_frame') == 'anything'  # no choices


# ---------------------------------------------------------------- the head
def test_the_stroke_must_be_min_below_max():
    assert check_stroke({'limits.stroke_m': [0.1, 0.2]}) == (0.1, 0.2)
    for bad in ([0.2, 0.1], [0.15, 0.15]):
        assert refusal(check_stroke, {'limits.stroke_m': bad}) == (
            'limits.stroke_m',
            f'limits.stroke_m must be [min, max] with min < max, got {bad}',
        )


def common(**kw):
    base = {
        'limits.stroke_m': [0.1, 0.21],
        'limits.tilt_max_rad': [0.4, 0.3],
        'limits.cone_max_rad': 0.0,
        'mechanism.mode': 'above',
    }
    base.update(kw)
    return base


def test_the_preset_heads_are_the_factories_with_every_parameter_in_its_place():
    params = common(
        **{
            'mechanism.pm1.R_m': 0.13,
            'mechanism.pm1.r_m': 0.075,
            'mechanism.leg_length_m': 0.21,
            'limits.cone_max_rad': 1.2,
        }
    )
    assert mechanism_from_params(params) == pm1(
        0.13, 0.075, 0.21, stroke=(0.1, 0.21), tilt_max=(0.4, 0.3), cone_max=1.2, mode='above'
    )
    params = common(
        **{
            'mechanism.preset': 'pm2',
            'mechanism.pm2.a_m': 0.12,
            'mechanism.pm2.b_m': 0.155,
            'mechanism.pm2.c_m': 0.085,
            'mechanism.pm2.e_m': 0.065,
            'mechanism.leg_length_m': 0.22,
        }
    )
    built = mechanism_from_params(params)
    assert mechanism_from_params({**params, 'limits.cone_max_rad': 0.5}).cone_max == 0.5
    assert built == pm2(
        0.12, 0.155, 0.085, 0.065, 0.22, stroke=(0.1, 0.21), tilt_max=(0.4, 0.3), cone_max=None
    )
    assert built.cone_max is None  # 0 turns the cone check off


def test_the_working_mode_reaches_the_mechanism():
    below = {
        'mechanism.mode': 'below',
        'limits.stroke_m': [0.3, 0.45],
        'limits.tilt_max_rad': [0.2, 0.2],
    }
    mech = mechanism_from_params(below)
    assert mech.mode == 'below'
    assert mech == pm1(stroke=(0.3, 0.45), tilt_max=(0.2, 0.2), mode='below')


def flat(vectors):
    return [float(v) for vec in vectors for v in vec]


def test_a_custom_head_takes_each_legs_three_values_in_order():
    """The custom arrays are leg 1 xyz, leg 2 xyz, leg 3 xyz: PM I's own legs, rebuilt."""
    ref = pm1(stroke=(0.1, 0.21), tilt_max=(0.4, 0.3))
    params = common(
        **{
            'mechanism.preset': 'custom',
            'mechanism.custom.base_m': flat(leg.base for leg in ref.legs),
            'mechanism.custom.rail': flat(leg.rail for leg in ref.legs),
            'mechanism.custom.normal': flat(leg.normal for leg in ref.legs),
            'mechanism.custom.attach_m': flat(leg.attach for leg in ref.legs),
            'mechanism.custom.length_m': [0.2, 0.2, 0.2],
        }
    )
    mech = mechanism_from_params(params)
    assert mech.legs == ref.legs
    assert (mech.stroke, mech.tilt_max, mech.cone_max) == ((0.1, 0.21), (0.4, 0.3), None)
    # a longer third link is the third leg's
    params['mechanism.custom.length_m'] = [0.2, 0.2, 0.202]
    assert [leg.length for leg in mechanism_from_params(params).legs] == [0.2, 0.2, 0.202]


def test_an_unusable_geometry_is_refused_as_its_family():
    parameter, message = refusal(mechanism_from_params, {'mechanism.leg_length_m': 0.001})
    assert parameter == 'mechanism.pm1.*'
    assert message.startswith('mechanism.pm1.*: unusable geometry: the home pose (zero tilt, z = ')
    parameter, message = refusal(
        mechanism_from_params, {'mechanism.preset': 'pm2', 'mechanism.pm2.c_m': 0.0}
    )
    assert parameter == 'mechanism.pm2.c_m'  # outside its bounds: named itself
    parameter, message = refusal(
        mechanism_from_params, {'mechanism.preset': 'pm2', 'mechanism.leg_length_m': 0.001}
    )
    assert (parameter, message.split(': ')[0]) == ('mechanism.pm2.*', 'mechanism.pm2.*')
    parameter, message = refusal(mechanism_from_params, {'mechanism.preset': 'custom'})
    assert parameter == 'mechanism.custom.*'
    assert message.startswith('mechanism.custom.*: unusable geometry: ')
    # a refusal of a parameter itself keeps its own name
    assert refusal(mechanism_from_params, {'limits.stroke_m': [0.2, 0.1]})[0] == 'limits.stroke_m'


class StubHead:
    """A head that answers the checks as the test says."""

    def __init__(self, home=(0.0, 0.0, 0.3), back=None, unreachable=None):
        self.home = home
        self._back = back
        self._unreachable = unreachable

    def inverse_tuple(self, psi, theta, z):
        if self._unreachable:
            raise ValueError(self._unreachable)
        return (0.15, 0.15, 0.15)

    def forward(self, d, guess):
        return self._back if self._back is not None else self.home


def test_the_home_pose_must_be_finite_reachable_and_solve_back_to_itself():
    check_home(StubHead())
    check_home(StubHead(back=(0.0, 1e-9, 0.3)))  # within 1e-9
    for home in ((0.0, 0.0, math.nan), (math.inf, 0.0, 0.3)):
        with pytest.raises(ValueError, match='^no finite home height$'):
            check_home(StubHead(home=home))
    with pytest.raises(ValueError) as err:
        check_home(StubHead(home=(0.0, 0.0, 0.3456789), unreachable='leg 2 cannot reach'))
    assert str(err.value) == (
        'the home pose (zero tilt, z = 0.345679 m) is unreachable: leg 2 cannot reach'
    )
    for back in ((0.0, 0.0, 0.3 + 2e-9), (-2e-9, 0.0, 0.3), (0.0, 2e-9, 0.3)):
        with pytest.raises(ValueError, match='^forward kinematics does not return the home pose$'):
            check_home(StubHead(back=back))


class FoldingHead:
    """Jacobian determinants of the test's choice over the tilt grid; some poses unreachable."""

    def __init__(self, det, unreachable=lambda psi, theta, z: False, tilt_max=(0.4, 0.2)):
        self.home = (0.0, 0.0, 0.3)
        self.stroke = (0.1, 0.2)
        self.tilt_max = tilt_max
        self._det = det
        self._unreachable = unreachable
        self.visited = []

    def inverse_tuple(self, psi, theta, z):
        if self._unreachable(psi, theta, z):
            raise ValueError('unreachable')
        return (0.15, 0.15, 0.15)

    def jacobian(self, psi, theta, z):
        if (psi, theta, z) != self.home:
            self.visited.append((round(psi, 12), round(theta, 12), round(z, 12)))
        d = self._det(psi, theta, z)
        if d is None:
            raise ConvergenceError('no', reason='singular', iterations=1, residual=1.0)
        return [[d, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]


def test_the_tilt_range_is_searched_on_its_grid_at_three_heights():
    head = FoldingHead(lambda psi, theta, z: -1.0 + 0.0 * psi)  # negative everywhere: no fold
    check_tilt_range(head)
    psis = [round(float(v), 12) for v in __import__('numpy').linspace(-0.4, 0.4, 9)]
    thetas = [round(float(v), 12) for v in __import__('numpy').linspace(-0.2, 0.2, 9)]
    heights = [0.3, 0.275, 0.325]  # home, and a quarter of the stroke below and above it
    expected = [(p, t, round(z, 12)) for z in heights for p in psis for t in thetas]
    assert (
        head.visited == [e for e in expected if e != (0.0, 0.0, 0.3)] or head.visited == expected
    )
    assert config.TILT_CHECK_POINTS == 9


def test_a_sign_change_or_a_zero_determinant_in_the_range_is_a_fold():
    def det(psi, theta, z):
        return 0.0 if (psi > 0.3 and theta < -0.15 and z > 0.31) else 2.0

    with pytest.raises(ValueError) as err:
        check_tilt_range(FoldingHead(det))
    assert str(err.value) == (
        'the tilt range crosses a singularity: at psi = 0.3 rad, theta = -0.2 rad, z = 0.325 m '
        "the sliders fold back (the Jacobian's determinant changed sign from home); reduce "
        'limits.tilt_max_rad or change the geometry'
    )

    def negative(psi, theta, z):
        return -1.0 if psi < -0.35 and z < 0.29 else 1.0

    with pytest.raises(ValueError, match='at psi = -0.4 rad, theta = -0.2 rad, z = 0.275 m'):
        check_tilt_range(FoldingHead(negative))


def test_poses_the_inverse_refuses_or_the_jacobian_cannot_give_are_left_out():
    def det(psi, theta, z):
        if abs(psi) > 0.3:
            return -1.0  # folded, but unreachable
        if abs(theta) > 0.15:
            return None  # no Jacobian there
        return 1.0

    check_tilt_range(FoldingHead(det, unreachable=lambda psi, theta, z: abs(psi) > 0.3))
    # an unreachable pose leaves out itself, not the rest of its row: a fold after it is found
    with pytest.raises(ValueError, match='at psi = -0.4 rad, theta = 0.15 rad, z = 0.3 m'):
        check_tilt_range(
            FoldingHead(
                lambda psi, theta, z: -1.0 if psi < -0.35 and theta > 0.15 else 1.0,
                unreachable=lambda psi, theta, z: theta < -0.15,
            )
        )


# ---------------------------------------------------------------- limits and the machine
def test_motion_limits_are_each_parameters_own():
    limits = motion_limits_from_params(
        {
            'limits.max_velocity_m_s': [0.1, 0.2, 0.3],
            'limits.max_acceleration_m_s2': [1.0, 2.0, 3.0],
            'limits.max_jerk_m_s3': [10.0, 20.0, 30.0],
        }
    )
    assert limits == MotionLimits((0.1, 0.2, 0.3), (1.0, 2.0, 3.0), (10.0, 20.0, 30.0))


def test_the_xy_travel_needs_each_min_below_its_max():
    assert check_xy_travel({'machine.xy_travel_m': [-1, 2, -3, 4]}) == ((-1.0, 2.0), (-3.0, 4.0))
    for bad in ([0.0, 0.0, -1.0, 1.0], [1.0, 0.0, -1.0, 1.0], [-1.0, 1.0, 0.5, 0.5], [0, 1, 2, 1]):
        assert refusal(check_xy_travel, {'machine.xy_travel_m': bad}) == (
            'machine.xy_travel_m',
            'machine.xy_travel_m must be [x min, x max, y min, y max] with each min < max, '
            f'got {[float(v) for v in bad]}',
        )


def test_the_machine_takes_its_tool_base_and_travels_in_their_places():
    params = {
        'machine.tool_length_m': 0.13,
        'machine.tool_offset_xy_m': [0.01, -0.02],
        'machine.base_offset_m': [0.1, 0.2, 0.3],
        'machine.xy_travel_m': [-0.4, 0.5, -0.6, 0.7],
    }
    machine = machine_from_params(params)
    assert tuple(machine.tool_offset) == (0.01, -0.02, -0.13)
    assert tuple(machine.base_offset) == (0.1, 0.2, 0.3)
    assert (machine.x_travel, machine.y_travel) == ((-0.4, 0.5), (-0.6, 0.7))
    assert machine.head == pm1(stroke=(0.105, 0.195), tilt_max=(math.radians(30.0),) * 2)
    head = pm2()
    assert machine_from_params(params, head).head is head


def test_five_axis_limits_put_x_and_y_before_the_sliders_and_the_tool_apart():
    params = {
        'limits.xy_max_velocity_m_s': [0.21, 0.22],
        'limits.xy_max_acceleration_m_s2': [2.1, 2.2],
        'limits.xy_max_jerk_m_s3': [41.0, 42.0],
        'limits.max_velocity_m_s': [0.11, 0.12, 0.13],
        'limits.max_acceleration_m_s2': [1.1, 1.2, 1.3],
        'limits.max_jerk_m_s3': [21.0, 22.0, 23.0],
        'limits.tool_max_velocity': [0.01, 0.02, 0.03, 0.4, 0.5],
        'limits.tool_max_acceleration': [0.1, 0.2, 0.3, 4.0, 5.0],
        'limits.tool_max_jerk': [1.0, 2.0, 3.0, 40.0, 50.0],
    }
    joints, tool = five_axis_limits_from_params(params)
    assert joints == MotionLimits(
        (0.21, 0.22, 0.11, 0.12, 0.13), (2.1, 2.2, 1.1, 1.2, 1.3), (41.0, 42.0, 21.0, 22.0, 23.0)
    )
    assert tool == MotionLimits(
        (0.01, 0.02, 0.03, 0.4, 0.5), (0.1, 0.2, 0.3, 4.0, 5.0), (1.0, 2.0, 3.0, 40.0, 50.0)
    )


def test_limits_ruckig_cannot_plan_with_are_refused_as_their_family():
    slow = MotionLimits((2e-5,) * 3, (1.0,) * 3, (20.0,) * 3)
    parameter, message = refusal(check_plannable_limits, slow, [(0.105, 0.195)] * 3, 'my.family')
    assert (parameter, message) == (
        'my.family',
        'my.family: a full-stroke move would take 4.5e+03 s: limits too small',
    )
    check_plannable_limits(
        MotionLimits((0.1,) * 3, (1.0,) * 3, (20.0,) * 3), [(0.1, 0.2)] * 3, 'x'
    )


# ---------------------------------------------------------------- streams, names, frames
def test_the_fit_window_may_grow_but_not_start_above_its_maximum():
    check_fit_windows({'stream.fit_window_s': 0.05, 'stream.max_fit_window_s': 0.05})
    assert refusal(
        check_fit_windows, {'stream.fit_window_s': 0.05, 'stream.max_fit_window_s': 0.04}
    ) == (
        'stream.max_fit_window_s',
        'stream.max_fit_window_s (0.04 s) must be at least stream.fit_window_s (0.05 s): the '
        'window only grows from it',
    )
    assert refusal(stream_settings_from_params, {'stream.max_fit_window_s': 0.01})[0] == (
        'stream.max_fit_window_s'
    )


def test_a_stream_delay_is_none_or_long_enough_to_average_over():
    """A delay below 1e-4 s would average the stream over a window the stamps cannot resolve."""
    assert stream_settings_from_params({'stream.delay_s': 0.0}).delay_s == 0.0
    assert stream_settings_from_params({'stream.delay_s': 1e-4}).delay_s == 1e-4
    for tiny in (1e-12, 2.5e-16, 9.99e-5):
        assert refusal(stream_settings_from_params, {'stream.delay_s': tiny}) == (
            'stream.delay_s',
            f'stream.delay_s ({tiny:g} s) must be 0 or at least 0.0001 s: the stream is '
            "averaged over a window of the delay's order",
        )
        with pytest.raises(ValueError, match='delay_s must be 0 or at least 0.0001 s'):
            StreamSettings(delay_s=tiny)


def test_every_stream_parameter_reaches_its_own_setting():
    params = {
        'stream.fit_window_s': 0.041,
        'stream.delay_s': 0.003,
        'stream.timeout_s': 0.2,
        'stream.max_fit_window_s': 0.31,
        'stream.step_threshold_m': 2e-3,
        'stream.bandwidth_hz': 25.0,
        'stream.jerk_bandwidth_hz': 1.5,
    }
    assert stream_settings_from_params(params) == StreamSettings(
        fit_window_s=0.041,
        delay_s=0.003,
        timeout_s=0.2,
        max_fit_window_s=0.31,
        step_threshold_m=2e-3,
        bandwidth_hz=25.0,
        jerk_bandwidth_hz=1.5,
    )
    assert stream_settings_from_params({}) == StreamSettings()


def test_stream_settings_that_refuse_themselves_are_a_config_error(monkeypatch):
    """The schema's bounds keep every value valid today; a rule StreamSettings adds is named."""

    def refusing(**kw):
        raise ValueError('a new rule')

    monkeypatch.setattr(config, 'StreamSettings', refusing)
    assert refusal(stream_settings_from_params, {}) == ('stream.*', 'stream.*: a new rule')


@pytest.mark.parametrize(
    'axes, names, ok',
    [
        ('head', ['a', 'b', 'c'], True),
        ('head_xy', ['x', 'y', 'a', 'b', 'c'], True),
        ('head', ['a', 'b'], False),
        ('head', ['a', 'b', 'c', 'd', 'e'], False),
        ('head_xy', ['a', 'b', 'c'], False),
        ('head', ['a', 'a', 'b'], False),
        ('head', ['a', '', 'b'], False),
        ('head_xy', ['x', 'y', 'a', 'b', 'b'], False),
    ],
)
def test_joint_names_are_distinct_non_empty_and_as_many_as_the_axes_drive(axes, names, ok):
    params = {'joint_names': names}
    if ok:
        assert check_joint_names(params, axes) == tuple(names)
        return
    count, what = (5, 'X, Y, then the sliders') if axes == 'head_xy' else (3, 'the sliders')
    assert refusal(check_joint_names, params, axes) == (
        'joint_names',
        f"joint_names must be {count} distinct non-empty names for axes '{axes}' ({what}), got "
        f'{names!r}',
    )


def test_frames_must_not_be_empty():
    check_frames({})
    for name in ('base_frame', 'machine_frame'):
        assert refusal(check_frames, {name: ''}) == (name, f'{name} must not be empty')


# ---------------------------------------------------------------- the whole set
EVERYTHING = {
    'control_rate_hz': 400.0,
    'joint_names': ['j1', 'j2', 'j3'],
    'base_frame': 'base_b',
    'command_out_type': 'JointTrajectory',
    'command_out_topic': '',
    'trajectory_sample_period_s': 0.02,
    'diagnostics_rate_hz': 7.0,
    'axes': 'head',
    'interpolation': 'tool',
    'machine_frame': 'machine_m',
    'start_from': 'home',
    'in_position_tolerance_m': 2e-6,
    'tracking': 'point',
    'stream.fit_window_s': 0.035,
    'stream.stamp_tolerance_s': 0.7,
    'realtime_priority': 12,
    'markers_rate_hz': 3.0,
    'machine.tool_offset_xy_m': [0.004, -0.005],
    'machine.tool_length_m': 0.14,
    'limits.max_velocity_m_s': [0.09, 0.08, 0.07],
}


def test_every_parameter_of_a_whole_set_reaches_its_own_field():
    s = build_settings(EVERYTHING)
    assert s.mechanism == pm1(stroke=(0.105, 0.195), tilt_max=(math.radians(30.0),) * 2)
    assert s.limits == MotionLimits((0.09, 0.08, 0.07), (1.0,) * 3, (20.0,) * 3)
    assert (s.machine, s.five_axis_limits, s.five_axis) == (None, None, False)
    assert (
        s.control_rate_hz,
        s.joint_names,
        s.base_frame,
        s.command_out_type,
        s.command_out_topic,
        s.trajectory_sample_period_s,
        s.diagnostics_rate_hz,
        s.axes,
        s.interpolation,
        s.machine_frame,
        s.start_from,
        s.in_position_tolerance_m,
        s.tracking,
        s.stamp_tolerance_s,
        s.realtime_priority,
        s.markers_rate_hz,
        s.tool_offset,
    ) == (
        400.0,
        ('j1', 'j2', 'j3'),
        'base_b',
        'JointTrajectory',
        'slider_trajectory_controller/joint_trajectory',
        0.02,
        7.0,
        'head',
        'tool',
        'machine_m',
        'home',
        2e-6,
        'point',
        0.7,
        12,
        3.0,
        (0.004, -0.005, -0.14),
    )
    assert type(s.realtime_priority) is int
    assert s.stream == StreamSettings(fit_window_s=0.035)


def test_the_command_topic_is_the_given_one_or_the_outputs_default():
    topic = build_settings({'command_out_type': 'Float64MultiArray'}).command_out_topic
    assert topic == 'slider_position_controller/commands'
    given = {'command_out_type': 'Float64MultiArray', 'command_out_topic': 'my/commands'}
    assert build_settings(given).command_out_topic == 'my/commands'
    assert build_settings({}).command_out_topic == ''


def test_a_five_axis_set_builds_the_machine_and_checks_its_joint_limits():
    params = {'axes': 'head_xy', 'joint_names': ['x', 'y', 'a', 'b', 'c']}
    s = build_settings(params)
    assert s.five_axis and s.axes == 'head_xy'
    assert s.machine.head is s.mechanism
    assert s.five_axis_limits == five_axis_limits_from_params(params)
    assert s.machine.bounds == [(-0.3, 0.3), (-0.3, 0.3)] + [(0.105, 0.195)] * 3
    # the X/Y travel, not the stroke, is what X must cross: 600 mm at 0.1 mm/s is over an hour
    long_xy = dict(params, **{'limits.xy_max_velocity_m_s': [1e-4, 0.2]})
    assert refusal(build_settings, long_xy) == (
        'limits.xy_* / limits.max_*',
        'limits.xy_* / limits.max_*: a full-stroke move would take 6e+03 s: limits too small',
    )
    build_settings(dict(long_xy, **{'machine.xy_travel_m': [-0.1, 0.1, -0.3, 0.3]}))


def test_a_head_set_checks_its_limits_over_the_stroke():
    # 90 mm at 24 um/s is just over an hour; a 40 mm stroke is not
    assert refusal(build_settings, {'limits.max_velocity_m_s': [2.4e-5, 0.1, 0.1]}) == (
        'limits.max_*',
        'limits.max_*: a full-stroke move would take 3.75e+03 s: limits too small',
    )
    build_settings({'limits.max_velocity_m_s': [2.4e-5, 0.1, 0.1], 'limits.stroke_m': [0.1, 0.14]})


def test_a_whole_set_refuses_unknown_names_first_and_each_rule_by_its_parameter():
    parameter, message = refusal(build_settings, {'control_rate_hs': 1.0, 'axes': 'bad'})
    assert parameter == 'control_rate_hs' and 'did you mean' in message
    for params, name in (
        ({'axes': 'bad'}, 'axes'),
        ({'base_frame': ''}, 'base_frame'),
        ({'machine_frame': ''}, 'machine_frame'),
        ({'command_out_type': 'x'}, 'command_out_type'),
        ({'interpolation': 'x'}, 'interpolation'),
        ({'start_from': 'x'}, 'start_from'),
        ({'tracking': 'x'}, 'tracking'),
        ({'stream.stamp_tolerance_s': 0.0}, 'stream.stamp_tolerance_s'),
        ({'realtime_priority': 100}, 'realtime_priority'),
        ({'markers_rate_hz': -1.0}, 'markers_rate_hz'),
        ({'machine.tool_length_m': 2.0}, 'machine.tool_length_m'),
        ({'machine.tool_offset_xy_m': [0.0]}, 'machine.tool_offset_xy_m'),
        ({'in_position_tolerance_m': 0.0}, 'in_position_tolerance_m'),
        ({'trajectory_sample_period_s': 0.0}, 'trajectory_sample_period_s'),
        ({'diagnostics_rate_hz': 0.0}, 'diagnostics_rate_hz'),
        ({'joint_names': ['a']}, 'joint_names'),
        ({'limits.max_velocity_m_s': [0.1]}, 'limits.max_velocity_m_s'),
    ):
        assert refusal(build_settings, params)[0] == name, params
    assert DEFAULTS['axes'] == 'head'
    assert parameters.NODE_NAME == 'prs3_kinematics'
