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
The calibration's pieces one by one, on few samples: fast enough for its mutation run.

Each piece against a reference of the test's own: rotations against scipy, the vectorised solver
against :meth:`Mechanism.forward_solve`, derivatives against differences of the solved poses,
weights and statistics against their formulas written out here, every refusal word for word.
``test_calibration.py`` holds the whole identification to its accuracy on 60 planned poses.
"""

import math
import warnings

import numpy as np
from prs3_ros import calibration as cal
from prs3_ros.kinematics import ConvergenceError, pm1, pm2
import pytest
from scipy.spatial.transform import Rotation

PM1 = pm1(stroke=(0.105, 0.195), tilt_max=(math.radians(30.0),) * 2)
PM2 = pm2(stroke=(0.105, 0.195), tilt_max=(math.radians(30.0),) * 2)
TOOL = np.array([0.003, -0.002, -0.12])


def poses_of(mech, count, seed=0, span=(0.0, 0.9)):
    """Return random reachable poses and their sliders (psi, theta, z), (d1, d2, d3)."""
    poses = cal.workspace(mech, count, np.random.default_rng(seed), tilt_fraction=span)
    return poses, np.array([mech.inverse(*p) for p in poses])


def reference_poses(mech, d, guesses):
    """Return (N, 6) poses by Mechanism.forward_solve, each from its own guess."""
    out = []
    for dk, g in zip(d, guesses):
        r = mech.forward_solve(dk, tuple(g))
        out.append((r.psi, r.theta, r.z, r.x, r.y, r.phi))
    return np.array(out)


def scipy_rotation(psi, theta, phi):
    return Rotation.from_euler('YXZ', [theta, psi, phi]).as_matrix()


def refusal(call, *args, **kw):
    with pytest.raises(cal.CalibrationError) as err:
        call(*args, **kw)
    return err.value.line, str(err.value)


# ---------------------------------------------------------------- samples and files
def test_an_error_names_its_line_when_it_has_one():
    assert str(cal.CalibrationError('bad', line=7)) == 'line 7: bad'
    assert cal.CalibrationError('bad', line=7).line == 7
    assert str(cal.CalibrationError('bad')) == 'bad' and cal.CalibrationError('bad').line is None


def test_samples_are_made_of_floats_from_integers_and_lines_of_integers():
    s = cal.Samples.make(
        [[1, 2, 3]], [[0, 0, 1]], [[[1, 0, 0], [0, 1, 0], [0, 0, 1]]], [[2, 3, 4]], lines=[7.0]
    )
    for values in (s.d, s.position, s.rotation, s.tip):
        assert values.dtype == np.float64
    assert s.lines.dtype.kind == 'i' and s.lines.tolist() == [7]
    assert (s.d.shape, s.position.shape, s.rotation.shape, s.tip.shape) == (
        (1, 3), (1, 3), (1, 3, 3), (1, 3)
    )
    # floats, not integers: a measured value keeps its fraction when a sample is changed
    s.d[0, 0] += 0.5
    s.tip[0, 2] /= 3
    assert s.d[0, 0] == 1.5 and s.tip[0, 2] == 4 / 3


def test_samples_are_made_with_nan_where_a_kind_has_no_value():
    d = [[0.15, 0.16, 0.17], [0.14, 0.15, 0.16]]
    s = cal.Samples.make(d, position=[[1, 2, 3], [np.nan] * 3], tip=[[np.nan] * 3, [4, 5, 6]])
    assert len(s) == 2 and list(s.is_pose) == [True, False]
    assert list(s.lines) == [2, 3]  # the lines write_samples gives them
    assert np.isnan(s.rotation).all() and s.d.shape == (2, 3)
    only = cal.Samples.make(np.array(d).ravel(), lines=[5, 9])
    assert np.isnan(only.position).all() and np.isnan(only.tip).all()
    assert list(only.lines) == [5, 9] and only.lines.dtype.kind == 'i'
    sub = s.subset([1])
    assert len(sub) == 1 and list(sub.lines) == [3] and sub.tip[0].tolist() == [4, 5, 6]
    assert np.isnan(sub.position).all() and sub.d[0].tolist() == d[1]


@pytest.mark.parametrize('seed', range(4))
def test_quaternions_both_ways_in_every_branch_against_scipy(seed):
    rng = np.random.default_rng(seed)
    # a random rotation, and rotations by nearly pi about x, y and z (each diagonal the largest)
    rotations = [Rotation.random(random_state=seed)]
    for axis in np.eye(3):
        rotations.append(Rotation.from_rotvec((axis + rng.normal(0, 0.05, 3)) * 3.0))
    for rot in rotations:
        quat = rot.as_quat()
        np.testing.assert_allclose(cal._quaternion_matrix(*quat), rot.as_matrix(), atol=1e-14)
        back = np.array(cal._matrix_quaternion(rot.as_matrix()))
        assert back[3] >= 0.0  # the one with a non-negative w
        np.testing.assert_allclose(back, quat if quat[3] >= 0 else -quat, atol=1e-12)


H = math.sqrt(0.5)


@pytest.mark.parametrize('angle', [math.pi, math.pi - 1e-9, math.pi - 1e-3, 1e-9])
@pytest.mark.parametrize(
    'axis',
    [
        (1, 0, 0),
        (0, 1, 0),
        (0, 0, 1),
        (0.6, 0.0, -0.8),
        (0, H, H),
        (0, H, -H),
        (H, 0, H),
        (-H, 0, H),
    ],
)
def test_quaternions_take_the_branch_that_keeps_their_precision(axis, angle):
    # Near pi w is (nearly) zero and so is the component across the axis: a branch dividing by
    # one of those (Shepperd's w branch divides by 4 w ~ 2e-9) errs by 1e-8 or fails; the
    # largest diagonal's branch is exact. The diagonal axes make off-diagonal entries tie with
    # or beat the diagonal ones, which a branch picked from the wrong entries would follow.
    rot = Rotation.from_rotvec(np.array(axis, float) / np.linalg.norm(axis) * angle)
    quat = rot.as_quat()
    quat = quat if quat[3] > 0 else -quat
    back = np.array(cal._matrix_quaternion(rot.as_matrix()))
    assert back[3] >= 0.0
    if angle == math.pi:  # w = 0: q and -q are the same rotation
        back = back if np.dot(back, quat) >= 0 else -back
    np.testing.assert_allclose(back, quat, atol=1e-15, rtol=0)


def test_rotation_vectors_both_ways_against_scipy():
    rng = np.random.default_rng(2)
    for v in [*rng.normal(0, 0.5, (6, 3)), np.array([1e-13, -2e-13, 3e-13]), np.zeros(3)]:
        np.testing.assert_allclose(
            cal._rodrigues(v), Rotation.from_rotvec(v).as_matrix(), atol=1e-15
        )
    # below 1e-12 rad the series: its second-order term is what the off-diagonal entries hold
    # beyond the first (6e-13 of them here), and scipy's to the bit
    tiny = np.array([1e-13, -2e-13, 3e-13])
    np.testing.assert_allclose(
        cal._rodrigues(tiny), Rotation.from_rotvec(tiny).as_matrix(), rtol=1e-15, atol=0
    )
    v = np.vstack([rng.normal(0, 0.8, (5, 3)), [[2.9, 0.3, -0.2]], [[1e-10, 0, 0]], [[0, 0, 0]]])
    np.testing.assert_allclose(cal._rotvec(Rotation.from_rotvec(v).as_matrix()), v, atol=1e-9)
    # one matrix as well as a stack of them
    one = cal._rotvec(Rotation.from_rotvec(v[0]).as_matrix())
    assert one.shape == (3,)
    np.testing.assert_allclose(one, v[0], atol=1e-9)


def write(tmp_path, text, name='s.csv'):
    path = tmp_path / name
    path.write_text(text)
    return path


HEADER = 'd1,d2,d3,x,y,z,qx,qy,qz,qw'
ROW = '0.15,0.16,0.17,0.001,-0.002,0.34,0.0,0.0,0.0,1.0'


@pytest.mark.parametrize(
    'text, line, message',
    [
        ('', None, 'EMPTY: empty, a header line is needed'),
        (HEADER + ',t\n' + ROW + ',1\n', 1,
         "unknown column(s) ['t']; known: d1, d2, d3, x, y, z, qx, qy, qz, qw, tip_x, tip_y, "
         'tip_z'),
        (HEADER + ',d1\n' + ROW + ',1\n', 1, 'a column appears twice'),
        ('d1,d2,x,y,z,qx,qy,qz,qw\n', 1, 'columns needed: d1,d2,d3 and the pose x,y,z,qx,qy,qz,qw '
         "and/or the tip tip_x,tip_y,tip_z (missing ['d3'])"),
        ('d1,d2,d3\n', 1, 'columns needed: d1,d2,d3 and the pose x,y,z,qx,qy,qz,qw and/or the tip '
         "tip_x,tip_y,tip_z (missing ['x', 'y', 'z', 'qx', 'qy', 'qz', 'qw'])"),
        ('d1,d2,d3,x,y,z,tip_x\n', 1, "incomplete column group: ['x', 'y', 'z', 'tip_x']"),
        (HEADER + '\n' + ROW + ',7\n', 2, '11 cells, the header has 10'),
        (HEADER + '\n\n' + ROW.replace('0.34', '') + '\n', 3, "empty cell(s) ['z']"),
        (HEADER + '\n' + ROW.replace('0.34', 'abc') + '\n', 2,
         "not a number in ['x', 'y', 'z', 'qx', 'qy', 'qz', 'qw']: "
         "['0.001', '-0.002', 'abc', '0.0', '0.0', '0.0', '1.0']"),
        (HEADER + '\n' + ROW.replace('0.34', 'nan').replace('-0.002', 'inf') + '\n', 2,
         "non-finite value(s) in ['y', 'z']"),
        (HEADER + '\n,,,0,0,0.3,0,0,0,1\n', 2, 'no slider readings d1,d2,d3'),
        (HEADER + '\n0.15,0.16,0.17,,,,,,,\n', 2,
         'a sample has either a pose (x..qw) or a tip (tip_x..tip_z), found neither'),
        (HEADER + ',tip_x,tip_y,tip_z\n' + ROW + ',0,0,0.2\n', 2,
         'a sample has either a pose (x..qw) or a tip (tip_x..tip_z), not both'),
        (HEADER + '\n0.15,0.1,0.196,0,0,0.3,0,0,0,1\n', 2,
         'slider(s) outside the stroke [0.105, 0.195] m: d2=0.1, d3=0.196'),
        (HEADER + '\n0.15,0.16,0.17,0,0,0.3,0,0,0.002,1\n', 2,
         'quaternion length 1.000002, a unit quaternion is needed'),
        (HEADER + '\n \n', None, 'EMPTY: no samples after the header'),
    ],
)  # fmt: skip
def test_a_bad_sample_file_is_refused_word_for_word(tmp_path, text, line, message):
    path = write(tmp_path, text)
    got_line, got = refusal(cal.read_samples, path, PM1)
    expected = message.replace('EMPTY', str(path))
    assert (got_line, got) == (line, expected if line is None else f'line {line}: {expected}')


def test_a_missing_sample_file_is_one_line(tmp_path):
    assert refusal(cal.read_samples, tmp_path / 'no.csv') == (
        None,
        f'cannot read {tmp_path / "no.csv"}: No such file or directory',
    )


def test_a_sample_file_is_read_as_written(tmp_path):
    text = (
        ' d1 , d2 ,d3,x,y,z,qx,qy,qz,qw,tip_x,tip_y,tip_z\n'
        '0.15,0.16,0.17,0.001,-0.002,0.34,0,0,0.0000005,1.0,,,\n'
        '\n'
        '0.14,0.15,0.18,,,,,,,,0.01,0.02,0.2\n'
        '0.15,0.16,0.17,0,0,0.34,0.6000006,0,0,0.8000008,,,\n'
    )
    s = cal.read_samples(write(tmp_path, text), PM1)
    assert list(s.lines) == [2, 4, 5] and list(s.is_pose) == [True, False, True]
    assert s.d.tolist() == [[0.15, 0.16, 0.17], [0.14, 0.15, 0.18], [0.15, 0.16, 0.17]]
    assert s.position[0].tolist() == [0.001, -0.002, 0.34] and np.isnan(s.position[1]).all()
    q = np.array([0, 0, 5e-7, 1.0]) / np.linalg.norm([0, 0, 5e-7, 1.0])  # normalised
    np.testing.assert_allclose(s.rotation[0], Rotation.from_quat(q).as_matrix(), atol=1e-16)
    assert s.rotation.dtype == np.float64 and np.isnan(s.rotation[1]).all()
    # 1e-6 off unit length, within the tolerance: divided by its length, a rotation again
    np.testing.assert_allclose(s.rotation[2], Rotation.from_quat([0.6, 0, 0, 0.8]).as_matrix(),
                               atol=1e-15)  # fmt: skip
    assert s.tip[1].tolist() == [0.01, 0.02, 0.2] and np.isnan(s.tip[0]).all()
    # a reading exactly at an end of the stroke is inside it
    ends = write(tmp_path, HEADER + '\n0.105,0.195,0.15,0,0,0.3,0,0,0,1\n', 'ends.csv')
    assert cal.read_samples(ends, PM1).d.tolist() == [[0.105, 0.195, 0.15]]
    # no stroke check without a head
    wide = write(tmp_path, HEADER + '\n0.05,0.3,0.15,0,0,0.3,0,0,0,1\n', 'w.csv')
    assert cal.read_samples(wide).d.tolist() == [[0.05, 0.3, 0.15]]


def test_written_samples_have_the_columns_their_kinds_need(tmp_path):
    rot = Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix()
    poses = cal.Samples.make([[0.15, 0.16, 0.17]], [[0.001, 0.002, 0.3]], [rot])
    tips = cal.Samples.make([[0.15, 0.16, 0.171]], tip=[[0.01, -0.02, 0.2]])
    for samples, header in ((poses, HEADER), (tips, 'd1,d2,d3,tip_x,tip_y,tip_z')):
        path = tmp_path / 'out.csv'
        cal.write_samples(path, samples)
        assert path.read_text().splitlines()[0] == header
        back = cal.read_samples(path)
        assert back.d.tolist() == samples.d.tolist()  # full precision
        np.testing.assert_array_equal(back.tip, samples.tip)
        np.testing.assert_allclose(back.rotation, samples.rotation, atol=1e-15)
    both = cal.Samples.make(
        np.vstack([poses.d, tips.d]),
        np.vstack([poses.position, tips.position]),
        np.vstack([poses.rotation, tips.rotation]),
        np.vstack([poses.tip, tips.tip]),
    )
    path = tmp_path / 'both.csv'
    cal.write_samples(path, both)
    lines = path.read_text().splitlines()
    assert lines[0] == HEADER + ',tip_x,tip_y,tip_z'
    assert lines[1].endswith(',,,') and lines[2].split(',')[3:10] == [''] * 7
    assert [len(line.split(',')) for line in lines] == [13] * 3  # every row as wide as its header
    q = cal._matrix_quaternion(rot)
    assert lines[1].split(',')[6:10] == [repr(float(v)) for v in q]


# ---------------------------------------------------------------- the parameterised head
def test_the_zero_parameters_are_the_nominal_head():
    for mech in (PM1, PM2):
        model = cal.Model(mech)
        g = model.geometry(np.zeros(cal.N_PARAMS))
        for i, leg in enumerate(mech.legs):
            np.testing.assert_allclose(g.base[i], leg.base, atol=1e-16)
            np.testing.assert_allclose(g.rail[i], leg.rail, atol=1e-16)
            np.testing.assert_allclose(g.normal[i], leg.normal, atol=1e-16)
            np.testing.assert_allclose(g.attach[i], leg.attach, atol=1e-16)
            assert g.length[i] == leg.length and g.zero[i] == 0.0
        head = model.mechanism(np.zeros(cal.N_PARAMS), name=mech.name)
        assert head.legs == mech.legs and head.name == mech.name
        assert model.length_scale == mech.characteristic_length
        assert model.scale.tolist() == [
            mech.characteristic_length if n.endswith('_rad') else 1.0 for n in cal.PARAM_NAMES
        ]


def test_each_parameter_moves_its_own_part_of_its_own_leg():
    model = cal.Model(PM2)
    legs = PM2.legs
    for i in range(3):
        u, n = np.array(legs[i].rail), np.array(legs[i].normal)
        w = np.cross(u, n)
        p = np.zeros((3, 10))
        p[i] = [1e-3, 2e-3, -3e-3, 0.01, -0.02, 0.03, 4e-4, -5e-4, 6e-4, 7e-4]
        g = model.geometry(p.ravel())
        turn = Rotation.from_rotvec(0.01 * u - 0.02 * n + 0.03 * w).as_matrix()
        np.testing.assert_allclose(g.base[i], np.array(legs[i].base) + 2e-3 * n - 3e-3 * w)
        np.testing.assert_allclose(g.rail[i], turn @ u, atol=1e-15)
        np.testing.assert_allclose(g.normal[i], turn @ n, atol=1e-15)
        np.testing.assert_allclose(g.attach[i], np.array(legs[i].attach) + [4e-4, -5e-4, 6e-4])
        assert g.length[i] == pytest.approx(legs[i].length + 7e-4, abs=1e-16)
        assert g.zero.tolist() == [1e-3 if k == i else 0.0 for k in range(3)]
        for k in set(range(3)) - {i}:  # the other legs as they were
            np.testing.assert_array_equal(g.base[k], legs[k].base)
            np.testing.assert_array_equal(g.rail[k], legs[k].rail)
        head = model.mechanism(p.ravel())
        assert head.name == 'calibrated' and head.stroke == PM2.stroke
        assert (head.tilt_max, head.cone_max, head.mode) == (PM2.tilt_max, None, 'above')
        # the zero offset folded into the rail origin, along the turned rail
        np.testing.assert_allclose(head.legs[i].base, g.base[i] + 1e-3 * g.rail[i], atol=1e-16)
        assert head.legs[i].length == g.length[i]


@pytest.mark.parametrize('mode', ['above', 'below'])
def test_the_mechanism_keeps_the_nominal_limits(mode):
    nominal = pm1(stroke=(0.1, 0.2), tilt_max=(0.3, 0.4), cone_max=1.0, mode=mode)
    head = cal.Model(nominal).mechanism(np.zeros(cal.N_PARAMS))
    assert (head.stroke, head.tilt_max, head.cone_max, head.mode, head.name) == (
        (0.1, 0.2),
        (0.3, 0.4),
        1.0,
        mode,
        'calibrated',
    )


# ---------------------------------------------------------------- forward kinematics
def test_the_constraints_vanish_at_the_mechanisms_own_poses_and_measure_a_miss():
    poses, d = poses_of(PM2, 5, seed=3)
    q = reference_poses(PM2, d, poses)
    g = cal.Model(PM2).geometry(np.zeros(cal.N_PARAMS))
    assert np.abs(cal.constraints(q, g, d)).max() < 1e-12
    # a slider 1 mm further along its rail: its link is longer by what the test computes
    d2 = d.copy()
    d2[:, 1] += 1e-3
    c = cal.constraints(q, g, d2)
    for k in range(len(q)):
        r = scipy_rotation(q[k, 0], q[k, 1], q[k, 5])
        joint = q[k, [3, 4, 2]] + r @ np.array(PM2.legs[1].attach)
        arm = joint - np.array(PM2.legs[1].base) - d2[k, 1] * np.array(PM2.legs[1].rail)
        assert c[k, 4] == pytest.approx(np.linalg.norm(arm) - PM2.legs[1].length, abs=1e-15)
        plane = (joint - np.array(PM2.legs[1].base)) @ np.array(PM2.legs[1].normal)
        assert c[k, 1] == pytest.approx(plane, abs=1e-15)
        assert abs(c[k, 0]) < 1e-12 and abs(c[k, 3]) < 1e-12 and abs(c[k, 5]) < 1e-12


def test_the_constraint_jacobian_is_its_derivative():
    poses, d = poses_of(PM1, 3, seed=4)
    q = reference_poses(PM1, d, poses)
    g = cal.Model(PM1).geometry(np.zeros(cal.N_PARAMS))
    jac = cal._constraint_jacobian(q, g, d)
    for k in range(6):
        dq = np.zeros(6)
        dq[k] = 1e-5
        diff = (cal.constraints(q + dq, g, d) - cal.constraints(q - dq, g, d)) / 2e-5
        np.testing.assert_allclose(jac[:, :, k], diff, atol=1e-7)


def test_the_vectorised_solve_is_the_mechanisms_own_forward_kinematics():
    for mech in (PM1, PM2):
        poses, d = poses_of(mech, 6, seed=5)
        model = cal.Model(mech)
        seed = np.column_stack([poses, np.zeros((6, 3))])
        q = cal.solve_poses(model.geometry(np.zeros(cal.N_PARAMS)), d, seed)
        np.testing.assert_allclose(q, reference_poses(mech, d, poses), atol=1e-12)
        assert np.abs(cal.constraints(q, model.geometry(np.zeros(cal.N_PARAMS)), d)).max() <= 1e-13
        # a seed already on the solution is returned as it is
        again = cal.solve_poses(model.geometry(np.zeros(cal.N_PARAMS)), d, q)
        np.testing.assert_array_equal(again, q)
        assert again is not q


def test_sliders_no_pose_has_do_not_converge_and_say_which():
    poses, d = poses_of(PM1, 3, seed=6)
    d[1] = (1.0, 0.1, 0.1)  # links cannot reach
    g = cal.Model(PM1).geometry(np.zeros(cal.N_PARAMS))
    seed = np.column_stack([poses, np.zeros((3, 3))])
    with pytest.raises(ConvergenceError) as err:
        cal.solve_poses(g, d, seed, max_iterations=7)
    assert str(err.value).startswith(
        'forward kinematics did not converge for 1 sample(s) (first: index 1, residual '
    )
    assert (err.value.reason, err.value.iterations) == ('max_iterations', 7)
    assert err.value.residual > 1e-3
    # a tolerance met only loosely (within 10 times) is accepted at the end
    q = cal.solve_poses(g, d[[0, 2]], seed[[0, 2]], tol_m=2e-17, max_iterations=3)
    np.testing.assert_allclose(q, reference_poses(PM1, d[[0, 2]], poses[[0, 2]]), atol=1e-12)


def test_a_solve_that_leaves_the_finite_numbers_says_so_and_leaves_its_seed_alone():
    poses, d = poses_of(PM1, 3, seed=6)
    seed = reference_poses(PM1, d, poses) + 1e-3
    before = seed.copy()
    geometry = cal.Model(PM1).geometry(np.zeros(cal.N_PARAMS))
    cal.solve_poses(geometry, d, seed)
    np.testing.assert_array_equal(seed, before)  # the seed is copied, not solved in place
    seed[1, 2] = np.nan
    # that sample alone is named: the others went on to converge
    named = r'did not converge for 1 sample\(s\) \(first: index 1'
    with pytest.raises(ConvergenceError, match=named) as err:
        cal.solve_poses(geometry, d, seed)
    assert err.value.reason == 'diverged'
    # a sample run off to a huge but finite height: its Jacobian is singular (q + 1e-6 == q),
    # which failed the whole stack's solve naming no sample; now that sample alone stops
    seed = reference_poses(PM1, d, poses) + 1e-3
    seed[2, 2] = 1e200
    with warnings.catch_warnings():
        warnings.simplefilter('error')  # numpy's overflow on that path is handled, not warned of
        with pytest.raises(ConvergenceError, match=r'for 1 sample\(s\) \(first: index 2') as err:
            cal.solve_poses(geometry, d, seed)
    assert err.value.reason == 'diverged'


def test_the_angular_jacobian_is_the_platforms_angular_velocity():
    rng = np.random.default_rng(7)
    q = np.column_stack([rng.uniform(-0.5, 0.5, (4, 2)), rng.uniform(0.3, 0.4, 4),
                         rng.normal(0, 1e-3, (4, 2)), rng.uniform(-0.1, 0.1, 4)])  # fmt: skip
    jac = cal._angular_jacobian(q)
    h = 1e-6
    for n in range(len(q)):
        for k in range(6):
            dq = np.zeros(6)
            dq[k] = h
            hi, lo = (scipy_rotation(*(q[n] + s * dq)[[0, 1, 5]]) for s in (1, -1))
            dr = (hi - lo) / (2 * h)
            w = dr @ scipy_rotation(*q[n][[0, 1, 5]]).T  # the skew matrix of omega
            omega = np.array([w[2, 1], w[0, 2], w[1, 0]])
            np.testing.assert_allclose(jac[n, :, k], omega, atol=1e-8)


def test_the_pose_sensitivity_is_the_derivative_of_the_solved_poses():
    poses, d = poses_of(PM2, 3, seed=8)
    model = cal.Model(PM2)
    p = np.random.default_rng(9).normal(0, 1e-4, cal.N_PARAMS)
    q = cal.solve_poses(model.geometry(p), d, reference_poses(PM2, d, poses))
    sens = cal.pose_sensitivity(model, p, q, d)
    assert sens.shape == (3, 6, cal.N_PARAMS)
    for k in range(cal.N_PARAMS):
        h = 1e-6 / model.scale[k]
        dp = np.zeros(cal.N_PARAMS)
        dp[k] = h
        hi = cal.solve_poses(model.geometry(p + dp), d, q, tol_m=1e-15)
        lo = cal.solve_poses(model.geometry(p - dp), d, q, tol_m=1e-15)
        np.testing.assert_allclose(sens[:, :, k], (hi - lo) / 2e-6, atol=2e-6, err_msg=str(k))


# ---------------------------------------------------------------- residuals and weights
def test_predictions_are_the_pose_its_rotation_and_the_tool_tip():
    q = np.array([[0.1, -0.2, 0.33, 0.001, -0.002, 0.03], [-0.3, 0.1, 0.34, 0.0, 0.002, -0.01]])
    p, r, tip = cal.predictions(q, TOOL)
    np.testing.assert_array_equal(p, q[:, [3, 4, 2]])
    for k in range(2):
        np.testing.assert_allclose(r[k], scipy_rotation(*q[k, [0, 1, 5]]), atol=1e-15)
        np.testing.assert_allclose(tip[k], p[k] + r[k] @ TOOL, atol=1e-16)
    _, _, at_origin = cal.predictions(q, None)
    np.testing.assert_array_equal(at_origin, p)


def test_residuals_are_measured_minus_predicted_in_noise_units():
    q = np.array([[0.1, -0.2, 0.33, 0.001, -0.002, 0.03], [-0.3, 0.1, 0.34, 0.0, 0.002, -0.01]])
    p, r, tip = cal.predictions(q, TOOL)
    miss = Rotation.from_rotvec([2e-5, -1e-5, 3e-5]).as_matrix()
    samples = cal.Samples.make(
        [[0.15] * 3] * 2,
        [p[0] + [1e-5, -2e-5, 3e-5], [np.nan] * 3],
        [miss @ r[0], np.full((3, 3), np.nan)],
        [[np.nan] * 3, tip[1] + [4e-6, 0.0, -5e-6]],
    )
    noise = cal.Noise(2e-6, 1e-5)
    res = cal.residuals(samples, q, TOOL, noise)
    np.testing.assert_allclose(res[0], [5.0, -10.0, 15.0, 2.0, -1.0, 3.0], atol=1e-9)
    np.testing.assert_allclose(res[1], [2.0, 0.0, -2.5, 0.0, 0.0, 0.0], atol=1e-9)
    assert cal.Noise() == cal.Noise(5e-6, 2e-5)
    # each sample's RMS over the values it has, and the rows used
    rms = cal._sample_rms(samples, res)
    assert rms.tolist() == pytest.approx([math.sqrt(364 / 6), math.sqrt(10.25 / 3)])
    rows = cal._rows(samples, res)
    np.testing.assert_allclose(rows, np.concatenate([res[0], res[1, :3]]))


def test_the_residual_jacobian_is_the_derivative_of_the_residuals():
    poses, d = poses_of(PM1, 4, seed=10)
    model = cal.Model(PM1)
    p0 = np.zeros(cal.N_PARAMS)
    q0 = reference_poses(PM1, d, poses)
    pp, rr, tt = cal.predictions(q0, TOOL)
    samples = cal.Samples.make(
        d,
        np.vstack([pp[:2], np.full((2, 3), np.nan)]),
        np.concatenate([rr[:2], np.full((2, 3, 3), np.nan)]),
        np.vstack([np.full((2, 3), np.nan), tt[2:]]),
    )
    noise = cal.Noise()
    jac = cal.residual_jacobian(samples, q0, cal.pose_sensitivity(model, p0, q0, d), TOOL, noise)
    for k in (0, 3, 5, 9, 14, 21, 29):
        h = 1e-6 / model.scale[k]
        dp = np.zeros(cal.N_PARAMS)
        dp[k] = h
        hi = cal.residuals(
            samples, cal.solve_poses(model.geometry(dp), d, q0, tol_m=1e-15), TOOL, noise
        )
        lo = cal.residuals(
            samples, cal.solve_poses(model.geometry(-dp), d, q0, tol_m=1e-15), TOOL, noise
        )
        np.testing.assert_allclose(jac[:, :, k], (hi - lo) / 2e-6, atol=2e-3, err_msg=str(k))
    assert np.all(jac[2:, 3:] == 0.0)
    sens = cal.pose_sensitivity(model, p0, q0, d)
    assert refusal(cal.residual_jacobian, samples, q0, sens, None, noise) == (
        None,
        'tip samples need the tool offset (--tool-offset X Y Z)',
    )


@pytest.mark.parametrize('loss', ['linear', 'huber', 'cauchy'])
def test_robust_weights_are_their_formulas(loss):
    e = np.array([0.2, 0.9, 1.1, 3.0, 4.5, 40.0])
    weights, scale = cal.robust_weights(e, loss, 2.0)
    assert scale == max(1.0, 1.4826 * float(np.median(e)))  # 1.4826 * 2.05 = 3.04
    c = 2.0 * scale
    expected = {
        'linear': np.ones(6),
        'huber': np.array([1.0 if v <= c else c / v for v in e]),
        'cauchy': 1.0 / (1.0 + (e / c) ** 2),
    }[loss]
    np.testing.assert_allclose(weights, expected, rtol=1e-15)
    # a residual scale below the stated noise is taken as the noise
    assert cal.robust_weights(np.array([0.1, 0.2, 0.3]), loss, 2.0)[1] == 1.0


def test_huber_weighs_a_residual_at_its_threshold_fully_and_a_zero_one_too():
    e = np.array([0.0, 0.1, 0.2, 2.0, 2.0000001])
    weights, scale = cal.robust_weights(e, 'huber', 2.0)
    assert scale == 1.0 and weights[:4].tolist() == [1.0] * 4 and weights[4] < 1.0
    # beyond a threshold below the stated noise: c / e still (0.5 / 0.8)
    assert cal.robust_weights(np.array([0.1, 0.2, 0.8]), 'huber', 0.5)[0].tolist() == [
        1.0,
        1.0,
        0.5 / 0.8,
    ]
    assert refusal(cal.robust_weights, np.ones(3), 'l2', 3.0) == (
        None,
        "loss must be one of ('cauchy', 'huber', 'linear'), got 'l2'",
    )


# ---------------------------------------------------------------- seeds, errors, splits
def test_seed_poses_are_the_mechanisms_solves_from_each_guess_or_the_last_pose():
    poses, d = poses_of(PM1, 5, seed=11)
    ref = reference_poses(PM1, d, poses)
    np.testing.assert_allclose(cal.seed_poses(PM1, d, poses), ref, atol=1e-12)
    np.testing.assert_allclose(cal.seed_poses(PM1, d), ref, atol=1e-12)


def test_a_seed_that_does_not_converge_is_tried_again_from_home():
    class Once:
        """A head whose solve from the given guess fails once."""

        def __init__(self):
            self.calls = []

        def forward_solve(self, d, guess=None):
            self.calls.append(guess)
            if guess == (9.0, 9.0, 9.0):
                raise ConvergenceError('no', reason='diverged', iterations=1, residual=1.0)
            return PM1.forward_solve(d, guess)

    head = Once()
    poses, d = poses_of(PM1, 2, seed=12)
    out = cal.seed_poses(head, d, [(9.0, 9.0, 9.0), tuple(poses[1])])
    assert head.calls == [(9.0, 9.0, 9.0), None, tuple(poses[1])]
    np.testing.assert_allclose(out, reference_poses(PM1, d, poses), atol=1e-12)


def test_errors_are_the_rms_and_max_of_each_kind():
    q = np.array([[0.1, -0.2, 0.33, 0.001, -0.002, 0.03]] * 3)
    p, r, tip = cal.predictions(q, TOOL)
    turned = Rotation.from_rotvec([1.2e-5, 1.6e-5, 0]).as_matrix() @ r[0]  # by 2e-5 rad
    samples = cal.Samples.make(
        [[0.15] * 3] * 3,
        [p[0] + [3e-6, 0, 4e-6], p[1] + [0, 1e-6, 0], [np.nan] * 3],
        [turned, r[1], np.full((3, 3), np.nan)],
        [[np.nan] * 3, [np.nan] * 3, tip[2] + [0, 0, -7e-6]],
    )
    out = cal.errors(samples, q, TOOL)
    assert out['samples'] == 3 and out['pose_samples'] == 2
    assert out['position_rms_m'] == pytest.approx(math.sqrt((25e-12 + 1e-12) / 2), rel=1e-9)
    assert out['position_max_m'] == pytest.approx(5e-6, rel=1e-9)
    assert out['angle_rms_rad'] == pytest.approx(math.sqrt(4e-10 / 2), rel=1e-6)
    assert out['angle_max_rad'] == pytest.approx(2e-5, rel=1e-6)
    assert (out['tip_rms_m'], out['tip_max_m']) == pytest.approx((7e-6, 7e-6), rel=1e-9)
    only_tips = cal.errors(samples.subset([2]), q[:1], TOOL)
    assert set(only_tips) == {'samples', 'pose_samples', 'tip_rms_m', 'tip_max_m'}
    only_poses = cal.errors(samples.subset([0, 1]), q[:2], TOOL)
    assert 'tip_rms_m' not in only_poses and only_poses['pose_samples'] == 2
    # two tip samples: each its own error
    tips = cal.Samples.make(
        [[0.15] * 3] * 2,
        tip=[tip[0] + [0, 0, -7e-6], tip[1] + [3e-6, -4e-6, 0]],
    )
    two = cal.errors(tips, q[:2], TOOL)
    assert (two['tip_rms_m'], two['tip_max_m']) == pytest.approx(
        (math.sqrt((49e-12 + 25e-12) / 2), 7e-6), rel=1e-9
    )


def test_a_split_is_reproducible_disjoint_and_of_its_share():
    train, val = cal.split(20, 0.2, seed=3)
    assert len(val) == 4 and len(train) == 16
    assert sorted(np.concatenate([train, val]).tolist()) == list(range(20))
    assert list(train) == sorted(train) and list(val) == sorted(val)
    again = cal.split(20, 0.2, seed=3)
    assert again[0].tolist() == train.tolist() and again[1].tolist() == val.tolist()
    order = np.random.default_rng(3).permutation(20)
    assert val.tolist() == sorted(order[:4].tolist())
    assert len(cal.split(10, 0.25)[1]) == 2  # round(2.5) = 2
    assert [a.tolist() for a in cal.split(20, 0.2)] == [a.tolist() for a in cal.split(20, 0.2, 0)]
    assert len(cal.split(10, 0.0)[1]) == 0
    for bad in (-0.1, 1.0):
        assert refusal(cal.split, 10, bad) == (
            None,
            f'validation fraction must lie in [0, 1), got {bad}',
        )


# ---------------------------------------------------------------- the identification
def measured(truth, count=14, seed=13, tool=None, noise=None):
    """Measure ``truth`` at random poses of the nominal PM I: noise-free unless given."""
    _, d = poses_of(PM1, count, seed=seed, span=(0.2, 0.9))
    rng = None if noise is None else np.random.default_rng(seed)
    return cal.measure(truth, d, rng, noise=noise or cal.Noise(), tool=tool)


def as_built(seed=14, size=1.0):
    p, truth = cal.perturbed(PM1, np.random.default_rng(seed), max_m=2e-4 * size,
                             max_rad=math.radians(0.1) * size)  # fmt: skip
    return p, truth


def test_noise_free_samples_give_the_as_built_head_back():
    _, truth = as_built()
    samples = measured(truth)
    # every combination fitted (none has a standard deviation above 1 cm on 14 samples)
    result = cal.fit(PM1, samples, max_std_m=1e-2)
    assert result.loss == 'cauchy' and result.iterations >= 3 and result.identifiable == 30
    assert result.outliers == [] and result.warnings == [] and result.validation is None
    assert result.train['calibrated']['position_max_m'] < 1e-12
    assert result.train['calibrated']['angle_max_rad'] < 1e-11
    assert result.train['nominal']['position_max_m'] > 1e-5
    assert cal.prediction_errors(result.mechanism, truth, samples.d)[0] < 1e-12
    assert result.held == []
    # at the default 0.1 mm, the four combinations 14 samples leave loose are held at nominal
    result = cal.fit(PM1, samples)
    assert result.identifiable == 26 and len(result.held) == 4
    assert result.identifiable + len(result.held) == cal.N_PARAMS
    assert result.identifiable == int((result.singular_std_m <= 1e-4).sum())
    assert result.train_lines == list(range(2, 16)) and result.validation_lines == []
    assert result.tool is None and result.noise == cal.Noise()
    for held in result.held:
        assert held['std_m'] > 1e-4 and held['combination']
        assert all(abs(v) > 0.05 for v in held['combination'].values())
    # what the data cannot determine stays at nominal: no step along the held combinations
    scaled = result.params * result.model.scale
    held = result.basis[result.identifiable :]  # noqa: E203
    assert np.abs(held @ scaled).max() < 1e-12
    # the report holds them under its documented keys, and nothing else
    report = result.report()
    assert set(report) == {
        'parameters', 'identifiable_combinations', 'held_at_nominal', 'combination_std_m',
        'angle_scale_m_per_rad', 'iterations', 'loss', 'outlier_lines',
        'validation_outlier_lines', 'blunder_threshold', 'max_excluded_fraction', 'warnings',
        'headline', 'residual_scale', 'variance_factor', 'train', 'validation', 'fit_seconds',
        'noise',
    }
    assert report['held_at_nominal'] == result.held and len(report['held_at_nominal']) == 4
    assert report['combination_std_m'] == [float(v) for v in result.singular_std_m]
    assert report['warnings'] == [] and report['fit_seconds'] == result.seconds > 0.0


@pytest.mark.parametrize('loss', ['linear', 'huber'])
def test_each_loss_is_the_one_used(loss):
    _, truth = as_built(seed=15)
    result = cal.fit(PM1, measured(truth, seed=16), loss=loss, max_std_m=1e-2)
    assert result.loss == loss and result.train['calibrated']['position_max_m'] < 1e-12


def test_a_blunder_is_named_by_its_line_and_left_out_of_the_figures_without_it():
    _, truth = as_built(seed=17)
    samples = measured(truth, count=16, seed=18, noise=cal.Noise())
    samples.position[5] += (5e-4, 0.0, 0.0)  # line 7
    result = cal.fit(PM1, samples, threshold=3.0)
    assert result.outliers == [7] and result.train['excluded_lines'] == [7]
    assert result.train['excluded'] == 1 and result.train['samples'] == 16
    assert result.train['calibrated_inliers']['position_max_m'] < 3e-5
    assert result.train['calibrated']['position_max_m'] > 4e-4
    head = result.headline()
    assert head == {
        'split': 'fit',
        'samples': 15,
        'excluded': 1,
        'excluded_lines': [7],
        'calibrated': result.train['calibrated_inliers'],
        'calibrated_all': result.train['calibrated'],
    }
    assert result.residual_scale >= 1.0 and result.threshold == 3.0
    # 1 of 16 is over 5 %: a warning at a 5 % limit, none at 10 %
    assert result.warnings == []
    warned = cal.fit(PM1, samples, max_excluded_fraction=0.05)
    assert warned.warnings == [
        '1 of 16 fit samples (6 %) excluded as blunders, more than 5 %: the fit figures without '
        'them may hide a bad fit; find what spoiled them before trusting this calibration'
    ]


def test_the_validation_split_is_screened_by_the_fits_criterion():
    _, truth = as_built(seed=19)
    samples = measured(truth, count=20, seed=20, noise=cal.Noise())
    train, val = cal.split(20, 0.25, seed=4)
    spoiled = int(val[1])
    samples.position[spoiled] += (0.0, -6e-4, 0.0)
    result = cal.fit(PM1, samples, validation_fraction=0.25, seed=4)
    line = int(samples.lines[spoiled])
    assert result.validation_lines == [int(v) for v in samples.lines[val]]
    assert result.train_lines == [int(v) for v in samples.lines[train]]
    assert result.validation_outliers == [line] and result.outliers == []
    assert result.validation['excluded_lines'] == [line] and result.validation['samples'] == 5
    head = result.headline()
    assert (head['split'], head['samples'], head['excluded']) == ('validation', 4, 1)
    assert head['calibrated'] == result.validation['calibrated_inliers']
    assert head['calibrated']['position_max_m'] < 3e-5
    report = result.report()
    assert report['validation_outlier_lines'] == [line] and report['outlier_lines'] == []
    assert report['headline'] == head and report['loss'] == 'cauchy'
    assert [p['name'] for p in report['parameters']] == list(cal.PARAM_NAMES)
    assert [p['unit'] for p in report['parameters']][:4] == ['m', 'm', 'm', 'rad']
    assert report['parameters'][3]['estimate'] == float(result.params[3])
    assert report['parameters'][3]['std'] == float(result.std[3])
    assert report['angle_scale_m_per_rad'] == PM1.characteristic_length
    assert report['noise'] == {'position_m': 5e-6, 'angle_rad': 2e-5}
    assert report['identifiable_combinations'] == result.identifiable
    assert report['iterations'] == result.iterations
    assert report['blunder_threshold'] == 3.0 and report['max_excluded_fraction'] == 0.1
    assert report['train'] is result.train and report['validation'] is result.validation
    assert report['residual_scale'] == result.residual_scale
    assert report['variance_factor'] == result.variance_factor


def test_every_sample_beyond_the_threshold_is_a_model_error():
    warnings = cal._exclusion_warnings((('fit', 10, 10), ('validation', 0, 0)), 0.1)
    assert warnings == [
        'every fit sample (10) is beyond the blunder threshold: the fitted model does not '
        'describe these measurements'
    ]
    assert cal._exclusion_warnings((('fit', 10, 1), ('validation', 4, 0)), 0.1) == []
    assert cal._exclusion_warnings((('validation', 10, 2),), 0.2) == []
    assert cal._exclusion_warnings((('validation', 10, 3),), 0.2)[0].startswith(
        '3 of 10 validation samples (30 %) excluded as blunders, more than 20 %: the validation'
    )
    # each split on its own: one without samples or exclusions, then one beyond the share; one
    # sample, excluded, is every sample
    assert cal._exclusion_warnings((('fit', 0, 0), ('validation', 10, 3)), 0.2) == (
        cal._exclusion_warnings((('validation', 10, 3),), 0.2)
    )
    assert cal._exclusion_warnings((('fit', 12, 0), ('validation', 10, 3)), 0.2) == (
        cal._exclusion_warnings((('validation', 10, 3),), 0.2)
    )
    assert cal._exclusion_warnings((('validation', 10, 7),), 0.6)[0].startswith(
        '7 of 10 validation samples (70 %) excluded as blunders, more than 60 %: the validation'
    )
    assert cal._exclusion_warnings((('fit', 1, 1),), 0.2) == [
        'every fit sample (1) is beyond the blunder threshold: the fitted model does not '
        'describe these measurements'
    ]


def test_a_split_report_without_inliers_has_none_for_them():
    q = np.array([[0.1, -0.2, 0.33, 0.001, -0.002, 0.03]] * 2)
    p, r, _ = cal.predictions(q, None)
    part = cal.Samples.make([[0.15] * 3] * 2, p, r, lines=[4, 9])
    out = cal._split_report(part, q, q, np.array([False, False]), None)
    assert out['excluded'] == 2 and out['excluded_lines'] == [4, 9] and out['samples'] == 2
    assert out['nominal_inliers'] is None and out['calibrated_inliers'] is None
    out = cal._split_report(part, q + 1e-6, q, np.array([True, False]), None)
    assert out['excluded_lines'] == [9] and out['calibrated_inliers']['samples'] == 1
    assert out['nominal']['position_max_m'] > 0.0 and out['calibrated']['position_max_m'] == 0.0


def test_tip_samples_are_fitted_with_the_tool():
    _, truth = as_built(seed=21)
    samples = measured(truth, count=24, seed=22, tool=TOOL)
    assert refusal(cal.fit, PM1, samples) == (
        None,
        'tip samples need the tool offset (--tool-offset X Y Z)',
    )
    result = cal.fit(PM1, samples, tool=TOOL, max_std_m=1.0)
    assert result.tool.tolist() == TOOL.tolist()
    assert result.train['calibrated']['tip_max_m'] < 1e-12
    # the nominal head's figures are its tips with the tool, against the measured ones (the
    # true head's, noise-free): the two heads' tip difference at the samples' sliders
    nominal = cal.prediction_errors(PM1, truth, samples.d, tool=TOOL)
    assert nominal > 1e-5
    assert result.train['nominal']['tip_max_m'] == pytest.approx(nominal, rel=1e-6)
    # and so with a validation split and the inliers' figures
    more = measured(truth, count=32, seed=23, tool=TOOL)
    split = cal.fit(PM1, more, tool=TOOL, max_std_m=1.0, validation_fraction=0.25, seed=3)
    lines = more.lines.tolist()
    val = more.subset(np.array([lines.index(k) for k in split.validation_lines]))
    on_val = cal.prediction_errors(PM1, truth, val.d, tool=TOOL)
    assert split.validation['nominal']['tip_max_m'] == pytest.approx(on_val, rel=1e-6)
    assert split.validation['nominal_inliers']['tip_max_m'] == pytest.approx(on_val, rel=1e-6)
    assert split.validation['calibrated_inliers']['tip_max_m'] < 1e-9


def test_what_a_fit_refuses():
    _, truth = as_built(seed=23)
    samples = measured(truth, count=10, seed=24)
    assert refusal(cal.fit, PM1, samples, loss='l1') == (
        None,
        "loss must be one of ('cauchy', 'huber', 'linear'), got 'l1'",
    )
    for bad in (-0.01, 1.01):
        assert refusal(cal.fit, PM1, samples, max_excluded_fraction=bad) == (
            None,
            f'the largest excluded fraction must lie in [0, 1], got {bad}',
        )
    assert refusal(cal.fit, PM1, samples.subset(range(9))) == (
        None,
        '9 samples give 54 measured values: at least 60 needed for 30 parameters',
    )
    cal.fit(PM1, samples, max_iterations=2)  # 10 pose samples are 60 values: enough
    tips = measured(truth, count=19, seed=25, tool=TOOL)
    assert refusal(cal.fit, PM1, tips, tool=TOOL) == (
        None,
        '19 samples give 57 measured values: at least 60 needed for 30 parameters',
    )
    far = cal.Samples.make(
        np.vstack([samples.d, [[1.0, 0.1, 0.1]]]),
        np.vstack([samples.position, samples.position[:1]]),
        np.concatenate([samples.rotation, samples.rotation[:1]]),
    )
    line, message = refusal(cal.fit, PM1, far)
    assert message.startswith('the nominal head has no pose at a sample: ')


def test_a_solve_that_fails_inside_the_fit_is_a_calibration_error(monkeypatch):
    def failing(*args, **kw):
        raise ConvergenceError('stuck', reason='max_iterations', iterations=3, residual=1.0)

    monkeypatch.setattr(cal, 'solve_poses', failing)
    _, truth = as_built(seed=26)
    assert refusal(cal.fit, PM1, measured(truth, count=10, seed=27)) == (
        None,
        'the identification did not converge: stuck',
    )

    def singular(*args, **kw):
        raise np.linalg.LinAlgError('singular')

    monkeypatch.setattr(cal, 'solve_poses', singular)
    assert refusal(cal.fit, PM1, measured(truth, count=10, seed=27))[1] == (
        'the identification did not converge: singular'
    )


# ---------------------------------------------------------------- synthetic heads
def test_a_perturbed_head_is_its_parameters_within_their_bounds():
    rng = np.random.default_rng(28)
    p, head = cal.perturbed(PM2, rng, max_m=1e-3, max_rad=0.01)
    per_leg = p.reshape(3, -1)
    angles = cal._ANGLE.reshape(3, -1)
    assert np.abs(per_leg[angles]).max() <= 0.01 and np.abs(per_leg[~angles]).max() <= 2e-3
    assert np.abs(per_leg[:, 1:][~angles[:, 1:]]).max() <= 1e-3  # only the zero offset gets more
    assert head == cal.Model(PM2).mechanism(p, name='as-built') and head.name == 'as-built'
    # the same draws, made here
    rng = np.random.default_rng(28)
    expected = rng.uniform(-1.0, 1.0, cal.N_PARAMS) * np.where(cal._ANGLE, 0.01, 1e-3)
    expected.reshape(3, -1)[:, 0] += rng.uniform(-1e-3, 1e-3, 3)
    np.testing.assert_array_equal(p, expected)
    # its defaults: 0.5 mm and 0.3 degrees
    default, _ = cal.perturbed(PM2, np.random.default_rng(29))
    explicit, _ = cal.perturbed(
        PM2, np.random.default_rng(29), max_m=5e-4, max_rad=math.radians(0.3)
    )
    np.testing.assert_array_equal(default, explicit)


def test_measuring_a_head_is_its_forward_kinematics_plus_the_noise_drawn():
    poses, d = poses_of(PM1, 4, seed=29)
    q = reference_poses(PM1, d, poses)
    p, r, tip = cal.predictions(q, TOOL)
    clean = cal.measure(PM1, d)
    np.testing.assert_allclose(clean.position, p, atol=1e-12)
    np.testing.assert_allclose(clean.rotation, r, atol=1e-12)
    assert clean.is_pose.all()
    tips = cal.measure(PM1, d, tool=TOOL)
    np.testing.assert_allclose(tips.tip, tip, atol=1e-12)
    assert not tips.is_pose.any()
    noise = cal.Noise(1e-5, 3e-5)
    noisy = cal.measure(PM1, d, np.random.default_rng(30), noise=noise)
    rng = np.random.default_rng(30)
    dp = rng.normal(0.0, 1e-5, p.shape)
    turns = [cal._rodrigues(rng.normal(0.0, 3e-5, 3)) for _ in range(4)]
    np.testing.assert_allclose(noisy.position, clean.position + dp, atol=1e-12)
    for k in range(4):
        np.testing.assert_allclose(noisy.rotation[k], turns[k] @ clean.rotation[k], atol=1e-12)
    noisy_tips = cal.measure(PM1, d, np.random.default_rng(30), noise=noise, tool=TOOL)
    np.testing.assert_allclose(noisy_tips.tip, noisy.position + noisy.rotation @ TOOL, atol=1e-12)


def test_the_workspace_draws_reachable_poses_in_their_span():
    rng = np.random.default_rng(31)
    poses = cal.workspace(PM1, 40, rng, tilt_fraction=(0.5, 0.8), z_fraction=0.4)
    assert poses.shape == (40, 3)
    frac = np.abs(poses[:, :2]) / np.array(PM1.tilt_max)
    assert (frac.max(axis=1) >= 0.5).all() and (frac <= 0.8).all()
    lo, hi = cal._height_range(PM1)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo) * 0.4
    assert (np.abs(poses[:, 2] - mid) <= half).all()
    for pose in poses:
        PM1.inverse(*pose)  # reachable

    class Nowhere:
        """A head that reaches no pose."""

        tilt_max, home_z = (0.5, 0.5), 0.3

        def inverse(self, psi, theta, z):
            raise cal.LimitError('unreachable', limit='reach')

    assert refusal(cal.workspace, Nowhere(), 3, rng)[1] == 'found only 0 of 3 reachable poses'
    # each tilt within its own limit's span
    uneven = pm1(stroke=(0.105, 0.195), tilt_max=(math.radians(15.0), math.radians(30.0)))
    poses = cal.workspace(uneven, 60, rng, tilt_fraction=(0.0, 0.8))
    frac = np.abs(poses[:, :2]) / np.array(uneven.tilt_max)
    assert (frac <= 0.8).all() and frac[:, 0].max() > 0.6 and frac[:, 1].max() > 0.6


def test_the_height_range_is_where_the_sliders_fit_at_zero_tilt():
    lo, hi = cal._height_range(PM1)
    for z in (lo, hi):
        PM1.inverse(0.0, 0.0, z)
    for z in (lo - 1e-9, hi + 1e-9):
        with pytest.raises(ValueError):
            PM1.inverse(0.0, 0.0, z)
    # the sliders rise with the height: the ends are the stroke's, at home's offset
    offset = PM1.home_z - PM1.inverse_tuple(*PM1.home)[0]
    assert (lo, hi) == pytest.approx((0.105 + offset, 0.195 + offset), abs=1e-12)


# ---------------------------------------------------------------- planning
def test_a_plan_picks_its_poses_for_information_and_reports_both_sets(tmp_path):
    result = cal.plan(PM1, 12, candidates=60, seed=1, random_draws=3)
    assert result.poses.shape == (12, 3) and len(np.unique(result.poses, axis=0)) == 12
    np.testing.assert_allclose(result.d, [PM1.inverse(*p) for p in result.poses], atol=1e-15)
    assert set(result.planned) == {
        'identifiable_combinations',
        'condition_number',
        'worst_combination_std_m',
        'log_det',
        'predicted_position_std_rms',
    }
    assert result.planned['log_det'] > result.random['log_det']
    assert result.report() == {
        'count': 12,
        'planned': result.planned,
        'random': result.random,
        'plan_seconds': result.seconds,
    }
    path = tmp_path / 'plan.csv'
    cal.write_plan(path, result)
    assert path.read_text().splitlines()[0] == 'psi,theta,z,d1,d2,d3'
    np.testing.assert_array_equal(cal.read_plan(path), result.d)
    (tmp_path / 'bad.csv').write_text('d1,d2\n1,2\n')
    assert refusal(cal.read_plan, tmp_path / 'bad.csv')[1].startswith(
        f'{tmp_path / "bad.csv"}: needs numeric columns d1,d2,d3 ('
    )


@pytest.mark.parametrize('kind, tool', [('pose', None), ('tip', TOOL)])
def test_a_plans_poses_are_the_greedy_d_optimal_picks_of_its_pool(kind, tool):
    """The plan against the test's own greedy D-optimal choice, from the same random draws."""
    count, candidates, seed, draws = 7, 40, 5, 3
    result = cal.plan(
        PM1, count, kind=kind, tool=tool, candidates=candidates, seed=seed, random_draws=draws,
        tilt_fraction=0.7, max_std_m=1e-3,
    )
    rng = np.random.default_rng(seed)
    model = cal.Model(PM1)
    noise = cal.Noise()
    pool = cal.workspace(PM1, candidates, rng, tilt_fraction=(0.0, 0.7))
    blocks = cal._information(model, pool, kind, tool, noise)
    assert blocks.shape == (candidates, 3 if kind == 'tip' else 6, cal.N_PARAMS)
    test_poses = cal.workspace(PM1, 200, rng, tilt_fraction=(0.0, 0.7))
    test = cal._information(model, test_poses, kind, tool, noise)
    # each step the pose whose block most raises log det of the regularised information
    info = 1e-6 * np.sum(blocks**2) / candidates / cal.N_PARAMS * np.eye(cal.N_PARAMS)
    chosen = []
    for _ in range(count):
        base = np.linalg.slogdet(info)[1]
        gains = [
            -np.inf if k in chosen else np.linalg.slogdet(info + b.T @ b)[1] - base
            for k, b in enumerate(blocks)
        ]
        chosen.append(int(np.argmax(gains)))
        info = info + blocks[chosen[-1]].T @ blocks[chosen[-1]]
    np.testing.assert_array_equal(result.poses, pool[chosen])
    assert result.planned == cal._quality(blocks[chosen], 1e-3, test)
    picks = [rng.choice(candidates, count, replace=False) for _ in range(draws)]
    figures = [cal._quality(blocks[k], 1e-3, test) for k in picks]
    for key, value in result.random.items():
        assert value == pytest.approx(np.mean([f[key] for f in figures]), rel=1e-12)
    assert 0.0 < result.seconds < 60.0


def test_a_plan_of_one_pose_and_the_plans_defaults():
    one = cal.plan(PM1, 1, candidates=20, random_draws=1)
    assert one.poses.shape == (1, 3)
    default = cal.plan(PM1, 2)
    explicit = cal.plan(
        PM1, 2, kind='pose', candidates=2000, tilt_fraction=0.9, max_std_m=1e-4, seed=0,
        random_draws=5,
    )
    np.testing.assert_array_equal(default.poses, explicit.poses)
    assert (default.planned, default.random) == (explicit.planned, explicit.random)


def test_what_a_plan_refuses():
    assert refusal(cal.plan, PM1, 5, kind='both') == (
        None,
        "kind must be 'pose' or 'tip', got 'both'",
    )
    assert refusal(cal.plan, PM1, 5, kind='tip') == (
        None,
        'tip measurements need the tool offset (--tool-offset X Y Z)',
    )
    assert refusal(cal.plan, PM1, 0) == (None, 'count must be at least 1, got 0')


def test_the_quality_figures_are_those_of_the_jacobians_singular_values():
    rng = np.random.default_rng(32)
    blocks = rng.normal(0, 1.0, (8, 6, cal.N_PARAMS)) * 1e4
    test = rng.normal(0, 1.0, (5, 6, cal.N_PARAMS))
    out = cal._quality(blocks, 1e-4, test)
    s = np.linalg.svd(blocks.reshape(-1, cal.N_PARAMS), compute_uv=False)
    keep = s > 1e4
    assert out['identifiable_combinations'] == int(keep.sum())
    assert out['condition_number'] == pytest.approx(s[keep][0] / s[keep][-1], rel=1e-12)
    assert out['worst_combination_std_m'] == pytest.approx(1.0 / s[keep][-1], rel=1e-12)
    assert out['log_det'] == pytest.approx(float(np.sum(np.log(s[keep] ** 2))), rel=1e-12)
    jac = blocks.reshape(-1, cal.N_PARAMS)
    cov = np.linalg.pinv(jac.T @ jac)  # every combination identifiable here
    assert keep.all()
    var = np.array([np.diag(t @ cov @ t.T)[:3].sum() for t in test])
    assert out['predicted_position_std_rms'] == pytest.approx(math.sqrt(var.mean()), rel=1e-9)
    # a bound inside the singular values: the combinations below 1 / max_std_m are left out
    bound = float(np.sqrt(s[10] * s[11]))
    part = cal._quality(blocks, 1.0 / bound, test)
    assert part['identifiable_combinations'] == 11
    assert part['worst_combination_std_m'] == pytest.approx(1.0 / s[10], rel=1e-12)


def test_the_information_of_a_pose_is_its_residual_jacobian_on_the_nominal_head():
    model = cal.Model(PM1)
    poses, d = poses_of(PM1, 3, seed=33)
    blocks = cal._information(model, poses, 'pose', None, cal.Noise())
    q = reference_poses(PM1, d, poses)
    sens = cal.pose_sensitivity(model, np.zeros(cal.N_PARAMS), q, d)
    pose_samples = cal.Samples.make(d, np.zeros((3, 3)), np.tile(np.eye(3), (3, 1, 1)))
    expected = cal.residual_jacobian(pose_samples, q, sens, None, cal.Noise())
    np.testing.assert_allclose(blocks, expected, atol=1e-6 * np.abs(expected).max())
    tips = cal._information(model, poses, 'tip', TOOL, cal.Noise())
    tip_samples = cal.Samples.make(d, tip=np.zeros((3, 3)))
    expected = cal.residual_jacobian(tip_samples, q, sens, TOOL, cal.Noise())[:, :3]
    assert tips.shape == (3, 3, cal.N_PARAMS)
    np.testing.assert_allclose(tips, expected, atol=1e-6 * np.abs(expected).max())


def test_prediction_errors_measure_two_heads_against_each_other():
    _, d = poses_of(PM1, 6, seed=34)
    assert cal.prediction_errors(PM1, PM1, d) == (0.0, 0.0)
    # every leg 0.1 mm higher: the platform rises by 0.1 mm, its orientation unchanged
    p = np.zeros((3, 10))
    p[:, 0] = 1e-4
    higher = cal.Model(PM1).mechanism(p.ravel())
    position, angle = cal.prediction_errors(PM1, higher, d)
    assert position == pytest.approx(1e-4, abs=1e-12) and angle < 1e-12
    assert cal.prediction_errors(PM1, higher, d, tool=TOOL) == pytest.approx(1e-4, abs=1e-12)
    # one leg's rail displaced sideways: the platform turns, by a different angle at each sample;
    # the largest of them, and of the position differences, against each head's own solve
    p = np.zeros((3, 10))
    p[0, 1] = 2e-4
    turned = cal.Model(PM1).mechanism(p.ravel())
    position, angle = cal.prediction_errors(PM1, turned, d)
    ref_a, ref_b = cal.seed_poses(PM1, d), cal.seed_poses(turned, d)
    pa, ra, _ = cal.predictions(ref_a, None)
    pb, rb, _ = cal.predictions(ref_b, None)
    angles = [Rotation.from_matrix(x @ y.T).magnitude() for x, y in zip(ra, rb)]
    assert np.ptp(angles) > 0.1 * max(angles) > 0.0
    assert angle == pytest.approx(max(angles), rel=1e-6)
    assert position == pytest.approx(np.linalg.norm(pa - pb, axis=1).max(), rel=1e-9)
