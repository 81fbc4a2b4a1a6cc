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
Kinematic calibration: synthetic as-built heads measured with noise, identified, checked.

The truth is always measured and judged with :class:`Mechanism`'s own forward kinematics (the
node's solver); the identification uses its own vectorised solver, so the two check each other.
Rotations in the checks come from scipy, not from the module under test.
"""

import json
import math
from pathlib import Path

import numpy as np
from prs3_ros import calibrate as cli
from prs3_ros import calibration as cal
from prs3_ros.config import load_parameters, mechanism_from_params
from prs3_ros.kinematics import Leg, Mechanism
import pytest
from scipy.spatial.transform import Rotation

REPO = Path(__file__).resolve().parents[1]
PM1 = mechanism_from_params(load_parameters(REPO / 'config' / 'pm1.yaml'))
PM2 = mechanism_from_params(load_parameters(REPO / 'config' / 'pm2.yaml'))
TOOL = (0.0, 0.0, -0.12)


def custom_head() -> Mechanism:
    """Build an asymmetric head of no paper's arrangement: unequal legs, tilted rails."""
    legs = []
    for k, (angle, radius, length) in enumerate(
        ((0.1, 0.13, 0.21), (2.2, 0.12, 0.2), (4.3, 0.125, 0.19))
    ):  # noqa: E501
        c, s = math.cos(angle), math.sin(angle)
        rail = np.array([0.03 * c, 0.03 * s, 1.0])
        rail /= np.linalg.norm(rail)
        normal = np.cross(rail, [c, s, 0.0])
        normal /= np.linalg.norm(normal)
        legs.append(
            Leg(
                base=(radius * c, radius * s, 0.0),
                rail=tuple(rail),
                normal=tuple(normal),
                attach=(0.08 * math.cos(angle + 0.05 * k), 0.08 * math.sin(angle + 0.05 * k), 0.0),
                length=length,
            )
        )
    return Mechanism(legs=tuple(legs), stroke=(0.105, 0.195), tilt_max=(0.4, 0.4))


def held_out(mech, count, rng, span=(0.0, 0.9)):
    poses = cal.workspace(mech, count, rng, tilt_fraction=span)
    return np.array([mech.inverse(*p) for p in poses]), poses


@pytest.fixture(scope='module')
def plans():
    """60 planned poses per head (planning is the slow part: once per module)."""
    return {
        name: cal.plan(mech, 60, seed=3, candidates=1000)
        for name, mech in (('pm1', PM1), ('pm2', PM2), ('custom', custom_head()))
    }


@pytest.mark.parametrize('name', ['pm1', 'pm2', 'custom'])
def test_acceptance_poses_within_10_um_and_50_urad_100_times_better(plans, name):
    nominal = {'pm1': PM1, 'pm2': PM2, 'custom': custom_head()}[name]
    rng = np.random.default_rng(11)
    _, truth = cal.perturbed(nominal, rng)
    samples = cal.measure(truth, plans[name].d, rng)
    result = cal.fit(nominal, samples)
    d, poses = held_out(nominal, 500, rng)
    before = cal.prediction_errors(nominal, truth, d, guesses=poses)
    after = cal.prediction_errors(result.mechanism, truth, d, guesses=poses)
    assert after[0] < 10e-6 and after[1] < 50e-6, after
    assert before[0] > 100 * after[0] and before[1] > 100 * after[1], (before, after)
    # a little beyond the measured range (90-100 % of the tilt range): no blow-up
    d, poses = held_out(nominal, 200, rng, span=(0.9, 1.0))
    beyond = cal.prediction_errors(result.mechanism, truth, d, guesses=poses)
    assert beyond[0] < 30e-6 and beyond[1] < 150e-6, beyond


def test_acceptance_tip_only_samples_tip_within_10_um():
    rng = np.random.default_rng(5)
    _, truth = cal.perturbed(PM1, rng)
    plan = cal.plan(PM1, 60, kind='tip', tool=TOOL, seed=5, candidates=1000)
    samples = cal.measure(truth, plan.d, rng, tool=TOOL)
    result = cal.fit(PM1, samples, tool=TOOL)
    # the platform frame's three rotations about the tip are invisible: found, held
    assert result.identifiable <= cal.N_PARAMS - 3
    d, poses = held_out(PM1, 500, rng)
    before = cal.prediction_errors(PM1, truth, d, tool=TOOL, guesses=poses)
    after = cal.prediction_errors(result.mechanism, truth, d, tool=TOOL, guesses=poses)
    assert after < 10e-6 and before > 100 * after, (before, after)


def test_noise_free_data_gives_residuals_below_1e_9_and_the_geometry_back():
    rng = np.random.default_rng(2)
    p_true, truth = cal.perturbed(PM1, rng)
    d, _ = held_out(PM1, 60, rng)
    # noise-free: a stated noise of 1e-12 makes every direction identifiable
    result = cal.fit(PM1, cal.measure(truth, d), noise=cal.Noise(1e-12, 1e-12))
    got = result.train['calibrated']
    assert got['position_max_m'] < 1e-9 and got['angle_max_rad'] < 1e-9
    assert result.identifiable == cal.N_PARAMS
    np.testing.assert_allclose(result.params, p_true, atol=1e-8)
    # and the written head is the as-built one for the node's own inverse kinematics
    for pose in cal.workspace(PM1, 20, rng, tilt_fraction=(0.0, 0.5), z_fraction=0.5):
        np.testing.assert_allclose(
            result.mechanism.inverse(*pose), truth.inverse(*pose), atol=1e-9
        )


def test_recovery_of_the_geometry_within_its_uncertainty(plans):
    """The error of every identifiable combination, in units of its standard deviation."""
    rng = np.random.default_rng(8)
    p_true, truth = cal.perturbed(PM1, rng)
    noise = cal.Noise()
    result = cal.fit(PM1, cal.measure(truth, plans['pm1'].d, rng, noise=noise), loss='linear')
    scale = result.model.scale
    k = result.identifiable
    err = result.basis[:k] @ ((result.params - p_true) * scale)
    z = err / result.singular_std_m[:k]
    assert np.abs(z).max() < 5.0, z
    assert abs(float(np.sum(z**2)) - k) < 6 * math.sqrt(2 * k)  # chi-square with k dof
    # parameters away from the held combinations: within 5 of their own std
    held = np.abs(result.basis[k:]).max(axis=0) if k < cal.N_PARAMS else np.zeros(cal.N_PARAMS)
    free = held < 0.05
    assert free.sum() >= 15
    assert np.all(np.abs(result.params - p_true)[free] < 5 * result.std[free])


def test_a_poor_pose_set_is_detected_and_its_blind_directions_held_at_nominal():
    rng = np.random.default_rng(4)
    _, truth = cal.perturbed(PM1, rng)
    z = np.linspace(PM1.home_z - 0.03, PM1.home_z + 0.03, 40)
    d = np.array([PM1.inverse(0.0, 0.0, zk) for zk in z])  # no tilt at all
    result = cal.fit(PM1, cal.measure(truth, d, rng))
    assert result.identifiable < 20
    assert len(result.held) == cal.N_PARAMS - result.identifiable
    k = result.identifiable
    blind = result.basis[k:]
    assert np.abs(blind @ (result.params * result.model.scale)).max() < 1e-12
    assert np.all(np.isfinite(result.params))
    # planned poses do better than random ones
    plan = cal.plan(PM1, 30, seed=1, candidates=600)
    assert plan.planned['log_det'] > plan.random['log_det']
    assert plan.planned['predicted_position_std_rms'] < plan.random['predicted_position_std_rms']


def test_outliers_are_down_weighted_and_reported(plans):
    rng = np.random.default_rng(9)
    _, truth = cal.perturbed(PM1, rng)
    samples = cal.measure(truth, plans['pm1'].d, rng)
    bad = [3, 17, 40]
    for k in bad:
        samples.position[k] += (0.0, 0.0, 1e-3)  # a 1 mm blunder
    d, poses = held_out(PM1, 300, rng)
    robust = cal.fit(PM1, samples)  # Cauchy, from the Huber solution
    huber = cal.fit(PM1, samples, loss='huber')
    plain = cal.fit(PM1, samples, loss='linear')
    err_robust = cal.prediction_errors(robust.mechanism, truth, d, guesses=poses)
    err_plain = cal.prediction_errors(plain.mechanism, truth, d, guesses=poses)
    assert err_robust[0] < 10e-6 and err_robust[1] < 50e-6, err_robust
    assert err_plain[0] > 3 * err_robust[0]
    err_huber = cal.prediction_errors(huber.mechanism, truth, d, guesses=poses)
    assert err_plain[0] > 3 * err_huber[0]
    assert sorted(robust.outliers) == sorted(int(samples.lines[k]) for k in bad)


def test_validation_split_reports_poses_not_used_for_the_fit(plans):
    rng = np.random.default_rng(12)
    _, truth = cal.perturbed(PM1, rng)
    samples = cal.measure(truth, plans['pm1'].d, rng)
    result = cal.fit(PM1, samples, validation_fraction=0.25)
    assert len(result.validation_lines) == 15
    assert not set(result.validation_lines) & set(result.train_lines)
    val = result.validation
    assert val['calibrated']['position_rms_m'] < 20e-6
    assert val['nominal']['position_rms_m'] > 10 * val['calibrated']['position_rms_m']


def true_position_errors(truth, samples, index):
    """Return the distance of each measured platform origin from the as-built head's own pose."""
    out = []
    for k in index:
        res = truth.forward_solve(samples.d[k], None)
        out.append(math.dist(samples.position[k], (res.x, res.y, res.z)))
    return np.array(out)


def rms(values):
    return float(np.sqrt(np.mean(np.square(values))))


def test_blunders_in_both_splits_are_flagged_by_line_and_excluded_from_the_headline(plans):
    """Issue 16 item 9: a blunder in the validation split is a blunder, not a failed fit."""
    rng = np.random.default_rng(21)
    _, truth = cal.perturbed(PM1, rng)
    noise = cal.Noise()
    samples = cal.measure(truth, plans['pm1'].d, rng, noise=noise)
    # the split is a seeded permutation: place one blunder in each part of seed 0's split
    train_i, val_i = cal.split(len(samples), 0.2, seed=0)
    k_fit, k_val = int(train_i[7]), int(val_i[3])
    samples.position[k_fit] += (0.8e-3, -0.3e-3, 0.0)
    samples.position[k_val] += (0.0, 0.6e-3, 1.0e-3)
    line_fit, line_val = int(samples.lines[k_fit]), int(samples.lines[k_val])
    result = cal.fit(PM1, samples, noise=noise, validation_fraction=0.2, seed=0)
    assert result.validation_lines == [int(samples.lines[k]) for k in val_i]
    assert result.outliers == [line_fit]
    assert result.validation_outliers == [line_val]
    assert result.warnings == []  # 1 of 48 and 1 of 12: no reason to distrust the fit
    # the figures against the as-built head's own forward kinematics (Mechanism.forward_solve)
    clean = [k for k in val_i if k != k_val]
    noise_rms = rms(true_position_errors(truth, samples, clean))  # what a perfect fit would show
    spoiled = float(true_position_errors(truth, samples, [k_val])[0])
    head = result.headline()
    assert head['split'] == 'validation'
    assert (head['samples'], head['excluded'], head['excluded_lines']) == (11, 1, [line_val])
    got = head['calibrated']['position_rms_m']
    assert got < 3 * math.sqrt(3) * noise.position_m  # a few noise sigmas (3-D distance)
    assert abs(got - noise_rms) < noise.position_m, (got, noise_rms)
    assert head['calibrated']['position_max_m'] < 5 * math.sqrt(3) * noise.position_m
    # the raw figure, still reported, is the blunder's
    raw = head['calibrated_all']
    assert raw == result.validation['calibrated']
    assert abs(raw['position_max_m'] - spoiled) < 3 * noise.position_m, (raw, spoiled)
    expected_raw_rms = math.sqrt((11 * noise_rms**2 + spoiled**2) / 12)
    assert raw['position_rms_m'] == pytest.approx(expected_raw_rms, rel=0.02)
    assert raw['position_rms_m'] > 30 * got
    # the report says the same, headline first, the count beside the figure, the raw after it
    rep = result.report()
    assert rep['outlier_lines'] == [line_fit] and rep['validation_outlier_lines'] == [line_val]
    assert rep['validation']['excluded_lines'] == [line_val]
    assert rep['train']['excluded_lines'] == [line_fit]
    assert json.loads(json.dumps(rep))['headline']['excluded_lines'] == [line_val]
    text = cli.format_fit(result, len(samples)).splitlines()
    assert f'fit 1 of 48 (line {line_fit}), validation 1 of 12 (line {line_val})' in text[1]
    assert text[2].startswith(
        f'validation error (11 of 12 samples, 1 blunder excluded: line {line_val}): '
        f'position {got * 1e6:.2f} / '
    )
    assert text[3].startswith(f'  with it: position {raw["position_rms_m"] * 1e6:.2f} / ')
    assert not any(t.startswith('WARN') for t in text)


def test_a_large_share_of_blunders_is_not_called_a_good_fit(plans):
    rng = np.random.default_rng(22)
    _, truth = cal.perturbed(PM1, rng)
    samples = cal.measure(truth, plans['pm1'].d, rng)
    _, val_i = cal.split(len(samples), 0.2, seed=0)
    for k in val_i[:4]:  # a third of the validation split
        samples.position[k] += (0.0, 0.0, 1e-3)
    result = cal.fit(PM1, samples, validation_fraction=0.2, seed=0)
    assert result.validation_outliers == sorted(int(samples.lines[k]) for k in val_i[:4])
    assert result.outliers == []
    assert len(result.warnings) == 1
    assert '4 of 12 validation samples (33 %)' in result.warnings[0]
    assert result.report()['warnings'] == result.warnings
    text = cli.format_fit(result, len(samples))
    assert f'WARN: {result.warnings[0]}' in text.splitlines()
    # a looser limit accepts it; a limit outside [0, 1] is refused
    assert cal.fit(PM1, samples, validation_fraction=0.2, max_excluded_fraction=0.5).warnings == []
    with pytest.raises(cal.CalibrationError, match='excluded fraction'):
        cal.fit(PM1, samples, max_excluded_fraction=1.5)


def test_a_fit_without_validation_split_says_its_headline_is_the_fit(plans):
    rng = np.random.default_rng(23)
    _, truth = cal.perturbed(PM1, rng)
    samples = cal.measure(truth, plans['pm1'].d, rng)
    samples.position[10] += (1e-3, 0.0, 0.0)
    result = cal.fit(PM1, samples)
    head = result.headline()
    assert head['split'] == 'fit' and head['excluded_lines'] == [int(samples.lines[10])]
    assert result.validation is None and result.validation_outliers == []
    assert 'fit (no validation split) error (59 of 60 samples' in cli.format_fit(result, 60)


def test_vectorised_forward_kinematics_and_sensitivity_against_references():
    """Check the fit's solver against Mechanism.forward_solve, its derivative by differences."""
    rng = np.random.default_rng(1)
    d, poses = held_out(PM2, 30, rng)
    model = cal.Model(PM2)
    ref = cal.seed_poses(PM2, d, poses)
    start = np.column_stack([poses, np.zeros((30, 3))])[:, [0, 1, 2, 3, 4, 5]]
    q = cal.solve_poses(model.geometry(np.zeros(cal.N_PARAMS)), d, start)
    np.testing.assert_allclose(q, ref, atol=1e-11)
    p = rng.normal(0, 1e-4, cal.N_PARAMS)
    q = cal.solve_poses(model.geometry(p), d, ref)
    sens = cal.pose_sensitivity(model, p, q, d)
    for k in (0, 4, 8, 19, 29):
        h = 1e-6 / model.scale[k]
        dp = np.zeros(cal.N_PARAMS)
        dp[k] = h
        hi = cal.solve_poses(model.geometry(p + dp), d, q)
        lo = cal.solve_poses(model.geometry(p - dp), d, q)
        np.testing.assert_allclose(sens[:, :, k], (hi - lo) / (2e-6), atol=1e-6)


def test_quaternions_against_scipy():
    rng = np.random.default_rng(3)
    for quat in Rotation.random(20, random_state=4).as_quat():
        m = cal._quaternion_matrix(*quat)
        np.testing.assert_allclose(m, Rotation.from_quat(quat).as_matrix(), atol=1e-14)
        back = np.array(cal._matrix_quaternion(m))
        assert np.allclose(back, quat, atol=1e-12) or np.allclose(back, -quat, atol=1e-12)
    v = rng.normal(0, 0.3, (10, 3))
    np.testing.assert_allclose(cal._rotvec(Rotation.from_rotvec(v).as_matrix()), v, atol=1e-12)


# ------------------------------------------------------------------------------ files and CLI
def write(path, text):
    path.write_text(text)
    return path


GOOD_ROW = '0.15,0.15,0.15,0.0,0.0,0.34,0.0,0.0,0.0,1.0'
HEADER = 'd1,d2,d3,x,y,z,qx,qy,qz,qw'


@pytest.mark.parametrize(
    'text, line, words',
    [
        ('d1,d2,x,y,z,qx,qy,qz,qw\n1,2,3,4,5,6,7,8,9\n', 1, 'columns needed'),
        (HEADER + ',temperature\n' + GOOD_ROW + ',20\n', 1, 'unknown column'),
        ('d1,d2,d3,x,y,z\n0.15,0.15,0.15,0,0,0.3\n', 1, 'incomplete column group'),
        (HEADER + '\n' + GOOD_ROW + '\n0.15,0.15,nan,0,0,0.34,0,0,0,1\n', 3, 'non-finite'),
        (HEADER + '\n' + GOOD_ROW + '\n0.15,0.15,inf,0,0,0.34,0,0,0,1\n', 3, 'non-finite'),
        (HEADER + '\n' + GOOD_ROW + '\n' + GOOD_ROW + '\n0.15,0.25,0.15,0,0,0.34,0,0,0,1\n', 4,
         'outside the stroke'),
        (HEADER + '\n0.15,0.15,0.15,0,0,0.34,0,0,0.1,1\n', 2, 'quaternion length'),
        (HEADER + '\n0.15,0.15,0.15,0,0,,0,0,0,1\n', 2, 'empty cell'),
        (HEADER + '\n0.15,0.15,0.15,0,0,abc,0,0,0,1\n', 2, 'not a number'),
        (HEADER + ',tip_x,tip_y,tip_z\n' + GOOD_ROW + ',0,0,0.2\n', 2, 'not both'),
        (HEADER + '\n' + GOOD_ROW + ',7\n', 2, 'cells'),
    ],
)  # fmt: skip
def test_bad_sample_files_are_refused_with_the_line_number(tmp_path, text, line, words):
    path = write(tmp_path / 's.csv', text)
    with pytest.raises(cal.CalibrationError) as exc:
        cal.read_samples(path, PM1)
    assert exc.value.line == line
    assert words in str(exc.value) and f'line {line}:' in str(exc.value)
    # the command says the same in one line, exit 2
    code = cli.main(['fit', str(path), '--config', str(REPO / 'config' / 'pm1.yaml')])
    assert code == cli.EXIT_BAD_INPUT


def test_mixed_pose_and_tip_samples_round_trip_through_csv(tmp_path):
    rng = np.random.default_rng(6)
    d, _ = held_out(PM1, 6, rng)
    poses = cal.measure(PM1, d[:3], rng)
    tips = cal.measure(PM1, d[3:], rng, tool=TOOL)
    both = cal.Samples.make(
        d,
        np.vstack([poses.position, tips.position]),
        np.vstack([poses.rotation, tips.rotation]),
        np.vstack([poses.tip, tips.tip]),
    )
    cal.write_samples(tmp_path / 'mixed.csv', both)
    back = cal.read_samples(tmp_path / 'mixed.csv', PM1)
    assert list(back.is_pose) == [True] * 3 + [False] * 3
    np.testing.assert_array_equal(back.d, d)
    np.testing.assert_allclose(back.position[:3], poses.position, atol=1e-15)
    np.testing.assert_allclose(back.rotation[:3], poses.rotation, atol=1e-15)
    np.testing.assert_array_equal(back.tip[3:], tips.tip)
    assert list(back.lines) == [2, 3, 4, 5, 6, 7]


def test_simulate_names_the_lines_it_spoiled(plans, tmp_path, capsys):
    config = str(REPO / 'config' / 'pm1.yaml')
    poses, samples_csv, truth_yaml = tmp_path / 'p.csv', tmp_path / 's.csv', tmp_path / 't.yaml'
    cal.write_plan(poses, plans['pm1'])
    args = ['simulate', '--config', config, '--poses', str(poses), '--out', str(samples_csv),
            '--truth-out', str(truth_yaml), '--outliers', '3', '--seed', '4']  # fmt: skip
    assert cli.main([*args, '--json']) == 0
    report = json.loads(capsys.readouterr().out)
    # the spoiled lines, found independently: measured minus the as-built head's own pose
    truth = mechanism_from_params(load_parameters(truth_yaml))
    samples = cal.read_samples(samples_csv, PM1)
    err = true_position_errors(truth, samples, range(len(samples)))
    spoiled = [int(v) for v in samples.lines[err > 50 * 5e-6]]
    assert len(spoiled) == 3
    assert report['outlier_lines'] == spoiled
    sizes = dict(zip(samples.lines.tolist(), err))
    for line, size in zip(report['outlier_lines'], report['outlier_size_m']):
        assert abs(size - sizes[line]) < 30e-6  # the blunder, give or take the noise
    assert report['samples'] == len(samples) and report['out'] == str(samples_csv)
    # the text report says the same lines
    assert cli.main(args) == 0
    out = capsys.readouterr().out
    assert f'blunders added on 3 line(s): {spoiled[0]} (' in out
    assert all(f' {line} (' in out for line in spoiled)
    # and the fit finds each of them, in whichever split it fell
    assert cli.main(['fit', str(samples_csv), '--config', config, '--json']) == 0
    fit = json.loads(capsys.readouterr().out)
    assert sorted(fit['outlier_lines'] + fit['validation_outlier_lines']) == spoiled


def test_the_command_end_to_end_and_the_config_loads_in_the_node(tmp_path, capsys):
    from node_harness import make_node
    import rclpy
    from rclpy.context import Context
    from ros_probe import domain_id

    config = str(REPO / 'config' / 'pm1.yaml')
    poses, samples = tmp_path / 'poses.csv', tmp_path / 'samples.csv'
    truth_yaml, out = tmp_path / 'as_built.yaml', tmp_path / 'calibrated.yaml'
    assert cli.main(['plan', '--config', config, '--count', '60', '--out', str(poses),
                     '--candidates', '800']) == 0  # fmt: skip
    simulate = ['simulate', '--config', config, '--poses', str(poses), '--out', str(samples)]
    assert (
        cli.main([*simulate, '--truth-out', str(truth_yaml), '--seed', '3', '--outliers', '2'])
        == 0
    )
    capsys.readouterr()
    assert cli.main(['fit', str(samples), '--config', config, '--out', str(out), '--json']) == 0
    report = json.loads(capsys.readouterr().out)
    assert report['identifiable_combinations'] >= 24
    assert len(report['parameters']) == cal.N_PARAMS
    assert report['validation']['calibrated']['angle_rms_rad'] < 50e-6
    assert cli.main(['compare', str(out), str(truth_yaml), '--json']) == 0
    cmp = json.loads(capsys.readouterr().out)
    assert cmp['in range']['position_max_m'] < 10e-6
    # every parameter of the source file kept but the mechanism
    src, got = load_parameters(config), load_parameters(out)
    assert got['mechanism.preset'] == 'custom'
    for key, value in src.items():
        if not key.startswith('mechanism.'):
            assert got[key] == value, key
    # the node runs on it, with the as-built inverse (to what the fit left: micrometres)
    truth = mechanism_from_params(load_parameters(truth_yaml))
    params = dict(got)
    context = Context()
    rclpy.init(context=context, domain_id=domain_id(91))
    node = make_node(context, **params)
    try:
        head = node._settings.mechanism
        inner = cal.workspace(
            PM1, 10, np.random.default_rng(1), tilt_fraction=(0.0, 0.5), z_fraction=0.5
        )
        for pose in inner:
            np.testing.assert_allclose(head.inverse(*pose), truth.inverse(*pose), atol=10e-6)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
