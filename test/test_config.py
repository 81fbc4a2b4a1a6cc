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

"""Parameters without ROS: schema, typed coercion, YAML selection, validation of a whole set."""

import math
from pathlib import Path

from prs3_ros.config import build_settings
from prs3_ros.parameters import (
    coerce,
    ConfigError,
    DEFAULTS,
    load_parameters,
    PARAMETERS,
    unknown_message,
    unknown_parameters,
)
import pytest

REPO = Path(__file__).resolve().parents[1]


def test_integers_are_accepted_for_doubles_and_wrong_types_refused():
    assert coerce('control_rate_hz', 1000) == 1000.0
    assert isinstance(coerce('control_rate_hz', 1000), float)
    assert coerce('limits.max_velocity_m_s', [1, 2, 3]) == [1.0, 2.0, 3.0]
    for name, bad in (
        ('control_rate_hz', 'fast'),
        ('control_rate_hz', True),
        ('limits.stroke_m', 0.1),
        ('joint_names', [1, 2, 3]),
        ('mechanism.preset', 3),
    ):
        with pytest.raises(ConfigError) as err:
            coerce(name, bad)
        assert err.value.parameter == name


def test_unknown_names_are_listed_with_the_nearest_known_one():
    assert unknown_parameters(
        [
            'control_rate_hz',
            'use_sim_time',
            'control_rate_hs',
            'qos_overrides./joint_commands.publisher.depth',
        ]
    ) == ['control_rate_hs']
    text = unknown_message(['control_rate_hs', 'limits.strok_m'])
    assert "'control_rate_hs' (did you mean 'control_rate_hz'?)" in text
    assert "'limits.strok_m' (did you mean 'limits.stroke_m'?)" in text
    assert 'known: mechanism.preset' in text
    with pytest.raises(ConfigError, match='did you mean'):
        build_settings({'control_rate_hs': 100.0})


@pytest.mark.parametrize(
    'name, value',
    [
        ('mechanism.pm1.R_m', 1e308),
        ('mechanism.pm1.r_m', 1e308),
        ('mechanism.pm1.r_m', -1e308),
        ('mechanism.pm1.r_m', math.nan),
        ('mechanism.leg_length_m', math.inf),
    ],
)
def test_extreme_geometry_is_refused_with_the_parameter_named(name, value):
    """Defect 1: these killed the node (ConvergenceError escaped the parameter callback)."""
    with pytest.raises(ConfigError) as err:
        build_settings({name: value})
    assert err.value.parameter == name


@pytest.mark.parametrize('value', [0.0, 5e-324, 1e-4])
def test_degenerate_pm2_is_refused(value):
    with pytest.raises(ConfigError) as err:
        build_settings({'mechanism.preset': 'pm2', 'mechanism.pm2.c_m': value})
    assert err.value.parameter == 'mechanism.pm2.c_m'


def test_geometry_inside_the_bounds_but_unusable_is_refused_as_a_family():
    # every value is in range, but links of 1 mm cannot reach a platform 80 mm across
    with pytest.raises(ConfigError) as err:
        build_settings({'mechanism.leg_length_m': 0.001})
    assert err.value.parameter == 'mechanism.pm1.*'
    assert 'home pose' in str(err.value)
    # a custom head of zero vectors (the defaults) cannot be built
    with pytest.raises(ConfigError) as err:
        build_settings({'mechanism.preset': 'custom'})
    assert err.value.parameter == 'mechanism.custom.*'


FOLDING_PM2 = {  # found by test_properties: every value in range, a singularity at psi = -0.33
    'mechanism.preset': 'pm2',
    'mechanism.leg_length_m': 0.228515625,
    'limits.tilt_max_rad': [0.34375, 0.34375],
    'limits.stroke_m': [0.0, 0.5],
    'mechanism.pm2.a_m': 0.25,
    'mechanism.pm2.b_m': 0.271484375,
    'mechanism.pm2.c_m': 0.25,
    'mechanism.pm2.e_m': 0.05859375,
}


def test_a_tilt_range_across_a_singularity_is_refused():
    with pytest.raises(ConfigError) as err:
        build_settings(FOLDING_PM2)
    assert err.value.parameter == 'mechanism.pm2.*'
    assert 'singularity' in str(err.value) and 'limits.tilt_max_rad' in str(err.value)
    # the same geometry with a tilt range that stops short of the fold builds (ill-conditioned
    # near its edge, which the node reports at run time)
    narrower = build_settings({**FOLDING_PM2, 'limits.tilt_max_rad': [0.3, 0.3]}).mechanism
    assert narrower.condition_number(-0.3, 0.0, narrower.home_z) > 50.0


@pytest.mark.parametrize(
    'name, value',
    [
        ('limits.max_velocity_m_s', [1e-7, 0.1, 0.1]),  # below the bound
        ('limits.max_velocity_m_s', [1e-5, 1e-5, 1e-5]),  # in bounds, but a 9000 s move
        ('limits.max_acceleration_m_s2', [1e-10, 1.0, 1.0]),
        ('limits.max_jerk_m_s3', [1e-15, 20.0, 20.0]),
        ('limits.max_jerk_m_s3', [20.0, -1.0, 20.0]),
    ],
)
def test_limits_ruckig_cannot_plan_with_are_refused(name, value):
    """Defect 2: accepted, then the next goal killed the node (ruckig result -101)."""
    with pytest.raises(ConfigError) as err:
        build_settings({name: value})
    assert err.value.parameter in (name, 'limits.max_*')


def test_stroke_and_sizes_are_checked():
    for params, name in (
        ({'limits.stroke_m': [0.2, 0.1]}, 'limits.stroke_m'),
        ({'limits.stroke_m': [0.1]}, 'limits.stroke_m'),
        ({'joint_names': ['a', 'a', 'b']}, 'joint_names'),
        ({'axes': 'head_xy'}, 'joint_names'),
        ({'control_rate_hz': 5000.0}, 'control_rate_hz'),
        ({'command_out_type': 'Float32'}, 'command_out_type'),
    ):
        with pytest.raises(ConfigError) as err:
            build_settings(params)
        assert err.value.parameter == name, params


def test_defaults_and_shipped_configs_build():
    assert build_settings({}).mechanism.name == 'pm1'
    for path in sorted((REPO / 'config').glob('*.yaml')):
        params = load_parameters(path)
        assert not unknown_parameters(list(params)), path
        assert build_settings(params).control_rate_hz > 0, path
    assert set(DEFAULTS) == set(PARAMETERS)


def test_yaml_sections_select_the_node_as_rcl_does(tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text(
        '/**:\n  ros__parameters:\n    control_rate_hz: 100.0\n    base_frame: a\n'
        '/**/prs3_kinematics:\n  ros__parameters:\n    base_frame: b\n'
        '/head1/prs3_kinematics:\n  ros__parameters:\n    base_frame: c\n'
        'other_node:\n  ros__parameters:\n    base_frame: d\n'
    )
    assert load_parameters(f) == {'control_rate_hz': 100.0, 'base_frame': 'b'}
    assert load_parameters(f, namespace='/head1')['base_frame'] == 'c'
    assert load_parameters(f, namespace='/head2')['base_frame'] == 'b'
    shipped = load_parameters(REPO / 'config' / 'pm1.yaml', namespace='/head1')
    assert shipped['limits.tilt_max_rad'] == pytest.approx([math.radians(30)] * 2)


def test_bad_parameter_files_are_one_line_errors(tmp_path):
    missing = tmp_path / 'nope.yaml'
    bad = tmp_path / 'bad.yaml'
    bad.write_text('prs3_kinematics:\n  ros__parameters:\n    a: [1, 2\n')
    other = tmp_path / 'other.yaml'
    other.write_text('someone_else:\n  ros__parameters:\n    a: 1\n')
    for path, text in (
        (missing, 'cannot read'),
        (bad, 'not valid YAML at line'),
        (other, 'no section for prs3_kinematics'),
    ):
        with pytest.raises(ConfigError) as err:
            load_parameters(path)
        assert text in str(err.value) and str(path) in str(err.value)
        assert '\n' not in str(err.value)
