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
The kinematics at its edges: each refusal's exact words and numbers, the working modes.

Written for what mutation testing found unchecked in prs3_ros/kinematics.py. The expected
values come from the geometry computed here (scipy rotations, distances to the rails), not from
the module.
"""

import math

import numpy as np
from prs3_ros.kinematics import ConvergenceError, pm1, pm2, Status, tilt_from_axis, WorkspaceError
import pytest
from references import platform_rotation


def joint_positions(mech, psi, theta, z):
    """Return the spherical joints in {O_B}, from the parasitic motion and scipy's rotation."""
    x, y, phi = mech.parasitic_scalar(psi, theta, z)
    rot = platform_rotation(psi, theta, phi)
    return [np.array([x, y, z]) + rot @ np.asarray(leg.attach) for leg in mech.legs]


def test_working_mode_below_puts_the_spherical_joints_below_the_sliders():
    """The README's claim for ``mode: below``; ``above`` is the default."""
    for mode in ('above', 'below'):
        mech = pm1(mode=mode)
        rng = np.random.default_rng(3)
        for _ in range(30):
            psi, theta = rng.uniform(-0.3, 0.3, 2)
            z = mech.home_z + rng.uniform(-0.01, 0.01)
            d = mech.inverse(psi, theta, z)
            back = mech.forward_solve(d, (psi, theta, z))
            np.testing.assert_allclose((back.psi, back.theta, back.z), (psi, theta, z), atol=1e-9)
            rot = platform_rotation(back.psi, back.theta, back.phi)
            p = np.array([back.x, back.y, back.z])
            for leg, di in zip(mech.legs, d):
                slider = np.asarray(leg.base) + di * np.asarray(leg.rail)
                joint = p + rot @ np.asarray(leg.attach)
                assert np.linalg.norm(joint - slider) == pytest.approx(leg.length, abs=1e-12)
                along = float(np.dot(joint - slider, leg.rail))
                assert along > 0.0 if mode == 'above' else along < 0.0


def test_a_link_too_short_says_how_far_the_joint_is_from_the_rail():
    mech = pm1(leg_length=0.03)  # the joints sit 45 mm from the rails at zero tilt
    z = 0.3
    with pytest.raises(WorkspaceError) as err:
        mech.inverse(0.0, 0.0, z)
    e = err.value
    distance = 0.125 - 0.080  # R - r, horizontal: the rails are vertical
    assert (e.limit, e.leg, e.bound) == ('reach', 1, 0.03)
    assert e.value == pytest.approx(distance, abs=1e-15)
    assert str(e) == (
        f'leg 1 link cannot reach: spherical joint {distance - 0.03:.6g} m beyond link length '
        '0.03 m from the rail'
    )
    # tilted, leg 2 is the first that cannot reach: its distance from its rail, computed here
    mech = pm1(leg_length=0.0445)
    psi, theta = 0.0, 0.2
    joints = joint_positions(mech, psi, theta, z)
    gaps = []
    for leg, j in zip(mech.legs, joints):
        w = j - np.asarray(leg.base)
        gaps.append(np.linalg.norm(w - np.dot(w, leg.rail) * np.asarray(leg.rail)))
    first = next(i for i, g in enumerate(gaps) if g > 0.0445)
    with pytest.raises(WorkspaceError) as err:
        mech.inverse(psi, theta, z)
    assert err.value.leg == first + 1 and err.value.value == pytest.approx(gaps[first], abs=1e-12)
    assert str(err.value).startswith(f'leg {first + 1} link cannot reach: spherical joint ')


def test_an_unreachable_pose_without_checks_is_a_convergence_error():
    """What the forward solver meets when an iterate leaves the links' reach."""
    mech = pm1(leg_length=0.03)
    with pytest.raises(ConvergenceError) as err:
        mech.jacobian(0.0, 0.0, 0.3)
    e = err.value
    assert str(e) == 'leg 1 link cannot reach'
    assert (e.reason, e.iterations, e.residual) == ('diverged', 0, math.inf)


@pytest.mark.parametrize('side', ['above', 'below'])
def test_a_slider_outside_the_stroke_is_named_with_its_position(side):
    mech = pm1()
    lo, hi = mech.stroke
    rise = math.sqrt(mech.legs[0].length ** 2 - (0.125 - 0.080) ** 2)  # joint above the slider
    z = (hi + 0.01 + rise) if side == 'above' else (lo - 0.01 + rise)
    with pytest.raises(WorkspaceError) as err:
        mech.inverse(0.0, 0.0, z)
    e = err.value
    slider = z - rise
    bound = hi if side == 'above' else lo
    assert (e.limit, e.leg, e.bound) == ('stroke', 1, bound)
    assert e.value == pytest.approx(slider, abs=1e-12)
    word = 'above stroke max' if side == 'above' else 'below stroke min'
    assert str(e) == f'leg 1 slider {e.value:.6g} m {word} {bound:.6g} m'
    # leg 2 alone over the top: the message names leg 2
    psi = 0.2
    d = pm1(stroke=(0.0, 1.0)).inverse(psi, 0.0, mech.home_z + 0.025)
    over = int(np.argmax(d))
    tight = pm1(stroke=(0.0, float(d[over]) - 1e-6))
    with pytest.raises(WorkspaceError) as err:
        tight.inverse(psi, 0.0, mech.home_z + 0.025)
    assert err.value.leg == over + 1 and str(err.value).startswith(f'leg {over + 1} slider ')


@pytest.mark.parametrize('head', ['pm1', 'skewed'])
def test_a_spherical_joint_beyond_its_cone_is_named_with_its_angle(head):
    """The angle between the link and the platform normal, computed here (tilted rails too)."""
    from conftest import skewed_mechanism
    from prs3_ros.kinematics import Mechanism

    psi, theta = 0.25, -0.1
    free = pm1() if head == 'pm1' else skewed_mechanism()

    def with_cone(cone):
        return Mechanism(legs=free.legs, stroke=free.stroke, tilt_max=free.tilt_max, cone_max=cone)

    z = free.home_z
    d = free.inverse(psi, theta, z)
    x, y, phi = free.parasitic_scalar(psi, theta, z)
    rot = platform_rotation(psi, theta, phi)
    normal = rot @ np.array([0.0, 0.0, 1.0])
    angles = []
    for leg, di, j in zip(free.legs, d, joint_positions(free, psi, theta, z)):
        link = j - (np.asarray(leg.base) + di * np.asarray(leg.rail))
        angles.append(math.acos(np.dot(link, normal) / np.linalg.norm(link)))
    worst = int(np.argmax(angles))
    first = next(i for i, a in enumerate(angles) if a > angles[worst] - 1e-3)
    cone = angles[worst] - 1e-3
    mech = with_cone(cone)
    with pytest.raises(WorkspaceError) as err:
        mech.inverse(psi, theta, z)
    e = err.value
    assert (e.limit, e.leg, e.bound) == ('cone', first + 1, cone)
    assert e.value == pytest.approx(angles[first], abs=1e-12)
    assert str(e) == (
        f'leg {first + 1} spherical joint at {e.value:.6g} rad beyond cone {cone:.6g} rad'
    )
    with_cone(angles[worst] + 1e-9).inverse(psi, theta, z)  # just inside: accepted


# ---------------------------------------------------------------- tool axis
def test_the_tilt_of_a_tool_axis_of_any_length():
    rng = np.random.default_rng(11)
    for _ in range(50):
        psi, theta = rng.uniform(-1.2, 1.2, 2)
        axis = platform_rotation(psi, theta, rng.uniform(-1, 1)) @ np.array([0.0, 0.0, 1.0])
        for length in (1.0, 3.0, 1e-6):
            got = tilt_from_axis(length * axis)
            assert got == pytest.approx((psi, theta), abs=1e-12)


def test_an_unusable_tool_axis_is_refused_with_the_reason():
    for axis in ((0.0, 0.0, 0.0), (math.nan, 0.0, 1.0), (math.inf, 0.0, 1.0)):
        with pytest.raises(WorkspaceError) as err:
            tilt_from_axis(axis)
        assert err.value.limit == 'non_finite'
        assert str(err.value) == f'tool axis {tuple(axis)} is not a usable direction'
    for axis, shown in (((2.0, 0.0, 0.0), '(1, 0, 0)'), ((0.0, 0.6, -0.8), '(0, 0.6, -0.8)')):
        with pytest.raises(WorkspaceError) as err:
            tilt_from_axis(axis)
        assert err.value.limit == 'tilt'
        assert str(err.value) == f'tool axis {shown} points at or below the base plane'


# ---------------------------------------------------------------- inverse refusals
def test_tilt_refusals_at_their_exact_bounds():
    mech = pm1(tilt_max=(0.25, 0.5))
    z = mech.home_z
    mech.inverse(0.25, 0.0, z)  # exactly at a bound is inside
    mech.inverse(0.0, -0.5, z)
    for (psi, theta), name, value, bound in (
        ((0.2500001, 0.0), 'psi', 0.2500001, 0.25),
        ((0.0, -0.5000001), 'theta', -0.5000001, 0.5),
    ):
        with pytest.raises(WorkspaceError) as err:
            mech.inverse(psi, theta, z)
        e = err.value
        assert (e.limit, e.value, e.bound) == ('tilt', value, bound)
        assert str(e) == f'tilt {name} {value:.6g} rad beyond limit {bound:.6g} rad'
    with pytest.raises(WorkspaceError) as err:
        mech.inverse(0.0, math.nan, z)
    assert str(err.value) == f'non-finite pose psi=0.0 theta=nan z={z}'


def test_the_batch_marks_each_pose_as_the_scalar_inverse_decides():
    """Every status against the scalar path, at the exact bounds as well."""
    for mech in (pm1(tilt_max=(0.25, 0.5)), pm1(mode='below', tilt_max=(0.25, 0.5))):
        z = mech.home_z
        psi = np.array([0.0, 0.25, 0.2500001, 0.1, 0.0, math.nan, 0.1])
        theta = np.array([0.0, 0.0, 0.0, -0.5, -0.5000001, 0.0, 0.3])
        zz = np.array([z, z, z, z, z, z, z + 0.3])
        batch = mech.inverse_batch(psi, theta, zz)
        assert batch.status.dtype == np.int8
        for k in range(len(psi)):
            try:
                d = mech.inverse(psi[k], theta[k], zz[k])
            except WorkspaceError as exc:
                assert batch.status[k] == getattr(Status, exc.limit.upper()), k
            else:
                assert batch.status[k] == Status.OK
                np.testing.assert_allclose(batch.d[k], d, rtol=0, atol=1e-15)
    # a stroke whose ends are exactly the batch's own sliders: inside, at both ends
    mech = pm1()
    d = mech.inverse_batch(np.array([0.2]), np.array([0.1]), np.array([mech.home_z])).d[0]
    exact = pm1(stroke=(float(d.min()), float(d.max())))
    status = exact.inverse_batch(np.array([0.2]), np.array([0.1]), np.array([mech.home_z])).status
    assert status[0] == Status.OK
    d = mech.inverse(0.2, 0.1, mech.home_z)  # and the scalar path with its own sliders
    pm1(stroke=(float(d.min()), float(d.max()))).inverse(0.2, 0.1, mech.home_z)


# ---------------------------------------------------------------- parasitic motion
def test_parasitic_motion_of_arrays_and_defaults():
    from conftest import skewed_mechanism

    for mech in (pm1(), skewed_mechanism()):
        psi, theta = np.array([0.1, -0.2, 0.15]), np.array([0.05, 0.1, -0.2])
        for p, t, z in ((psi, 0.1, 0.0), (0.1, theta, 0.0), (0.1, 0.1, np.array([0.0, 0.01]))):
            p_b, t_b, z_b = np.broadcast_arrays(p, t, z)
            x, y, phi = (np.broadcast_to(v, p_b.shape) for v in mech.parasitic(p, t, z))
            for k in np.ndindex(p_b.shape):
                expected = mech.parasitic_scalar(float(p_b[k]), float(t_b[k]), float(z_b[k]))
                assert (x[k], y[k], phi[k]) == pytest.approx(expected, abs=1e-13)
        # z defaults to 0 in both forms
        assert mech.parasitic(0.1, 0.2) == pytest.approx(mech.parasitic(0.1, 0.2, 0.0), abs=0)
        assert mech.parasitic_scalar(0.1, 0.2) == mech.parasitic_scalar(0.1, 0.2, 0.0)


# ---------------------------------------------------------------- forward kinematics
def test_forward_refusals_and_failures_say_what_happened():
    mech = pm1()
    with pytest.raises(WorkspaceError) as err:
        mech.forward_solve((0.15, math.nan, 0.15))
    assert err.value.limit == 'non_finite'
    assert str(err.value) == 'non-finite slider positions (0.15, nan, 0.15)'
    d = mech.inverse(0.3, -0.3, mech.home_z)
    for cap in (1, 3):
        with pytest.raises(ConvergenceError) as err:
            mech.forward_solve(d, None, max_iterations=cap)
        e = err.value
        assert (e.reason, e.iterations) == ('max_iterations', cap) and 1e-12 < e.residual < 1.0
        assert str(e) == (
            f'forward kinematics did not converge in {cap} iterations '
            f'(residual {e.residual:.3g} m)'
        )
    # the first iterate outside the tilt range, or where a link cannot reach: diverged at once
    short = pm1(leg_length=0.0451)
    d_short = short.inverse(0.0, 0.0, short.home_z)
    for head, sliders, seed, why in (
        (mech, d, (1.6, 0.0, mech.home_z), 'iterate left the workspace'),
        # psi 0.8 swings leg 3's joint away from its rail
        (short, d_short, (0.8, 0.0, short.home_z), 'leg 3 link cannot reach'),
    ):
        with pytest.raises(ConvergenceError) as err:
            head.forward_solve(sliders, seed)
        e = err.value
        assert (e.reason, e.iterations, e.residual) == ('diverged', 0, math.inf)
        assert str(e) == (
            'forward kinematics diverged after 0 iterations for '
            f'd={tuple(float(v) for v in sliders)} ({why})'
        )
    for seed in ((0.0, 1.6, mech.home_z), (0.0, 0.0, math.nan)):
        with pytest.raises(ConvergenceError, match='iterate left the workspace'):
            mech.forward_solve(d, seed)


def test_forward_reports_its_residual_and_the_jacobian_it_stepped_with():
    mech = pm1()
    rng = np.random.default_rng(5)
    for _ in range(20):
        psi, theta = rng.uniform(-0.3, 0.3, 2)
        d = mech.inverse(psi, theta, mech.home_z)
        res = mech.forward_solve(d, None)  # from the home pose
        assert (res.psi, res.theta, res.z) == pytest.approx((psi, theta, mech.home_z), abs=1e-10)
        back = mech.inverse(res.psi, res.theta, res.z)
        assert res.residual_m == pytest.approx(np.abs(back - d).max(), abs=1e-16)
        assert res.residual_m <= 1e-12
        np.testing.assert_allclose(
            res.jacobian, mech.jacobian(res.psi, res.theta, res.z), atol=1e-6
        )
    # the first evaluation comes with the Jacobian: at the exact pose it is that pose's
    exact = mech.forward_solve(d, (res.psi, res.theta, res.z))
    assert exact.iterations == 0
    np.testing.assert_array_equal(
        np.asarray(exact.jacobian), mech.jacobian(res.psi, res.theta, res.z)
    )


def test_a_singular_jacobian_stops_the_forward_solver_with_that_reason(monkeypatch):
    """Both singular systems: the leg planes' (parasitic rates) and the sliders' (Newton step)."""
    from prs3_ros import kinematics

    mech = pm1()
    d = mech.inverse(0.1, 0.1, mech.home_z)
    real = kinematics._solve3
    monkeypatch.setattr(kinematics, '_solve3', lambda a, b: None)
    with pytest.raises(ConvergenceError) as err:
        mech.jacobian(0.1, 0.1, mech.home_z)
    e = err.value
    assert (e.reason, e.iterations, e.residual) == ('singular', 0, 0.0)
    assert str(e) == 'constraint singularity: leg-plane Jacobian is singular'
    with pytest.raises(ConvergenceError) as err:
        mech.forward_solve(d, None)
    assert err.value.reason == 'singular' and err.value.iterations == 0
    assert str(err.value) == (
        f'forward kinematics diverged after 0 iterations for d={tuple(float(v) for v in d)} '
        '(constraint singularity: leg-plane Jacobian is singular)'
    )
    # the Newton step's own system (called with a tuple right-hand side) singular
    monkeypatch.setattr(
        kinematics, '_solve3', lambda a, b: None if isinstance(b, tuple) else real(a, b)
    )
    with pytest.raises(ConvergenceError) as err:
        mech.forward_solve(d, None)
    e = err.value
    assert (e.reason, e.iterations) == ('singular', 0) and e.residual > 0.0
    assert str(e) == 'forward kinematics: singular Jacobian at iteration 0'


# ---------------------------------------------------------------- the condition number
def test_the_condition_number_below_100_needs_no_svd(monkeypatch):
    """The /diagnostics budget: plain floats below a condition number of 100, checked by SVD."""
    from prs3_ros import kinematics

    mech = pm1()
    k = 1.0 / mech.characteristic_length
    rng = np.random.default_rng(21)
    cases = []
    for scale in (1.0, 1e-3):  # the second: J^T J entries far below 1
        for _ in range(100):
            u, _, vt = np.linalg.svd(rng.normal(size=(3, 3)))
            jac = scale * (u @ np.diag([1.0, rng.uniform(0.1, 1.0), rng.uniform(0.02, 1.0)]) @ vt)
            ref = jac.copy()
            ref[:, :2] *= k
            sv = np.linalg.svd(ref, compute_uv=False)
            if sv[0] / sv[-1] < 90.0:
                cases.append((jac, sv[0] / sv[-1]))
    assert len(cases) > 100
    isotropic = np.diag([mech.characteristic_length, mech.characteristic_length, 1.0]) * 0.5
    monkeypatch.setattr(kinematics.np.linalg, 'svd', None)  # any use of it fails
    for jac, expected in cases:
        assert expected < 100.0
        assert mech.condition_of(jac) == pytest.approx(expected, rel=1e-9)
    assert mech.condition_of(isotropic) == 1.0


def test_the_svd_decides_for_singular_and_ill_conditioned_jacobians():
    mech = pm1()
    L = mech.characteristic_length
    # exact singular values 200, 1, 1 once the angle columns are scaled by 1/L
    assert mech.condition_of(np.diag([200.0 * L, L, 1.0])) == pytest.approx(200.0, rel=1e-12)
    assert mech.condition_of([[1, 0, 0], [0, 1, 0], [0, 0, 0]]) == math.inf  # integers too


# ---------------------------------------------------------------- small solvers
def test_the_cramer_solvers_against_numpy():
    from prs3_ros.kinematics import _solve3, _solve3_array

    rng = np.random.default_rng(4)
    mats = rng.normal(size=(20, 3, 3))
    rhs = rng.normal(size=(20, 3))
    for a, b in zip(mats, rhs):
        assert _solve3(a.tolist(), b.tolist()) == pytest.approx(np.linalg.solve(a, b), rel=1e-9)
    got = _solve3_array(mats[:, :, 0].T, mats[:, :, 1].T, mats[:, :, 2].T, rhs.T)
    np.testing.assert_allclose(np.array(got).T, np.linalg.solve(mats, rhs[..., None])[..., 0])
    assert _solve3([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]], [1.0, 2.0, 3.0]) is None
    assert _solve3([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]], [1.0, 2.0, 3.0]) == (1.0, 2.0, 3.0)
    assert _solve3([[math.inf, 0, 0], [0, 1.0, 0], [0, 0, 1.0]], [1.0, 2.0, 3.0]) is None


# ---------------------------------------------------------------- construction
def test_legs_are_checked_and_kept_as_float_tuples():
    from prs3_ros.kinematics import Leg

    good = {'base': (0, 0, 0), 'rail': (0, 0, 1), 'normal': (1, 0, 0), 'attach': (0, 0, 0)}
    good['length'] = 1
    tilted = {'base': [[0.1, 0.2, 0.3]], 'rail': (0.6000003, 0.8000004, 0.0), 'normal': (0, 0, 1)}
    leg = Leg(**{**good, **tilted})
    assert leg.base == (0.1, 0.2, 0.3) and type(leg.length) is float and leg.length == 1.0
    assert leg.rail == pytest.approx((0.6, 0.8, 0.0), abs=1e-15)
    leg = Leg(**{**good, 'normal': (1.0000005, 0.0, 0.0), 'rail': (0.0, 0.0, 1.0000005)})
    assert leg.normal == (1.0, 0.0, 0.0) and leg.rail == (0.0, 0.0, 1.0)
    with pytest.raises(ValueError):  # not numbers at all: still a ValueError
        Leg(**{**good, 'base': ('a', 'b', 'c')})
    for field in ('base', 'attach'):
        with pytest.raises(ValueError) as err:
            Leg(**{**good, field: (0.0, 0.0)})
        assert str(err.value) == f'{field} must be three finite numbers, got (0.0, 0.0)'
    for field in ('rail', 'normal'):
        with pytest.raises(ValueError) as err:
            Leg(**{**good, field: (0.0, math.nan, 1.0)})
        assert str(err.value).startswith(f'{field} must be three finite numbers')
        with pytest.raises(ValueError) as err:
            Leg(**{**good, field: (0.0, 0.0, 2.0)})
        assert str(err.value).startswith(f'{field} must be a unit vector')
    for length in (0.0, -1.0, math.inf):
        with pytest.raises(ValueError, match='^length must be'):
            Leg(**{**good, 'length': length})
    with pytest.raises(ValueError) as err:
        Leg(**{**good, 'normal': (0.0, 0.6, 0.8)})
    assert str(err.value) == (
        'normal must be perpendicular to rail: the rail lies in the leg plane'
    )


def test_mechanisms_are_checked_and_kept_as_float_tuples():
    from prs3_ros.kinematics import Mechanism

    legs = list(pm1().legs)
    mech = Mechanism(legs=legs, stroke=[0, 1], tilt_max=[0.5, 0.25], cone_max=1)
    assert mech.legs == tuple(legs) and mech.stroke == (0.0, 1.0)
    assert mech.tilt_max == (0.5, 0.25) and mech.cone_max == 1.0 and type(mech.cone_max) is float
    assert Mechanism(legs=legs, stroke=(0.1, 0.2), cone_max=math.pi).cone_max == math.pi
    bad = [
        ({'legs': legs[:2]}, 'a 3-PRS mechanism needs exactly three Leg objects'),
        ({'legs': legs[:2] + [None]}, 'a 3-PRS mechanism needs exactly three Leg objects'),
        ({'stroke': (0.1, 0.1)}, 'stroke must be (min_m, max_m) with min < max, got (0.1, 0.1)'),
        ({'tilt_max': (0.0, 0.5)}, 'tilt_max must lie in (0, pi/2) rad, got (0.0, 0.5)'),
        ({'tilt_max': (0.5, 0.0)}, 'tilt_max must lie in (0, pi/2) rad'),
        ({'tilt_max': (math.pi / 2, 0.5)}, 'tilt_max must lie in (0, pi/2) rad'),
        ({'tilt_max': (0.5, math.pi / 2)}, 'tilt_max must lie in (0, pi/2) rad'),
        ({'tilt_max': (2.0, 0.5)}, 'tilt_max must lie in (0, pi/2) rad'),
        ({'tilt_max': (0.5, 2.0)}, 'tilt_max must lie in (0, pi/2) rad'),
        ({'cone_max': 0.0}, 'cone_max must lie in (0, pi] rad, got 0.0'),
        ({'cone_max': 3.2}, 'cone_max must lie in (0, pi] rad'),
        ({'mode': 'up'}, "mode must be 'above' or 'below', got 'up'"),
        ({'closed_form': 'pm3'}, 'closed_form must be one of'),
    ]
    for change, message in bad:
        kwargs = {'legs': legs, 'stroke': (0.1, 0.2), **change}
        with pytest.raises(ValueError) as err:
            Mechanism(**kwargs)
        assert str(err.value).startswith(message), (change, str(err.value))


def test_the_paper_presets_and_what_they_pass_on():
    head = pm1()
    assert (head.name, head.closed_form, head.closed_form_size) == ('pm1', 'pm1', 0.080)
    head = pm2(stroke=(0.0, 0.5), tilt_max=(0.4, 0.3), cone_max=1.0, mode='below')
    assert (head.name, head.closed_form, head.closed_form_size) == ('pm2', 'pm2', 0.060)
    assert (head.stroke, head.tilt_max, head.cone_max, head.mode) == (
        (0.0, 0.5), (0.4, 0.3), 1.0, 'below'
    )  # fmt: skip
    # Table 4: B1, B2 = (-a, 0, 0), (a, 0, 0), B3 = (0, b, 0); S1, S2 = (-c, 0, 0), (c, 0, 0),
    # S3 = (0, e, 0)
    a, b, c, e = 0.125, 0.150, 0.080, 0.060
    assert [leg.base for leg in pm2().legs] == [(-a, 0.0, 0.0), (a, 0.0, 0.0), (0.0, b, 0.0)]
    assert [leg.attach for leg in pm2().legs] == [(-c, 0.0, 0.0), (c, 0.0, 0.0), (0.0, e, 0.0)]


@pytest.mark.parametrize('mode', ['above', 'below'])
def test_the_home_height_centres_the_sliders_in_the_stroke(mode):
    from conftest import skewed_mechanism
    from prs3_ros.kinematics import Leg, Mechanism

    skewed = skewed_mechanism()

    def leaning(lean):  # rails leaning 45 degrees: the first guess is out of the links' reach
        legs = []
        for deg in (210.0, 330.0, 90.0):
            c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
            legs.append(
                Leg(
                    base=(0.125 * c, 0.125 * s, 0.0),
                    rail=tuple(np.array([lean * c, lean * s, 1.0]) / math.sqrt(2.0)),
                    normal=(-s, c, 0.0),
                    attach=(0.08 * c, 0.08 * s, 0.0),
                    length=0.2,
                )
            )
        return Mechanism(legs=tuple(legs), stroke=(0.105, 0.195), mode=mode)

    # inwards the home is below the first guess in both modes; outwards (below) above it
    heads = (
        [leaning(-1.0)]
        + ([leaning(1.0)] if mode == 'below' else [])
        + [
            pm1(mode=mode),
            pm1(mode=mode, stroke=(0.149, 0.151)),  # the first guess of the search is outside it
            pm2(mode=mode),
            Mechanism(legs=skewed.legs, stroke=skewed.stroke, tilt_max=skewed.tilt_max, mode=mode),
        ]
    )
    for head in heads:
        lo, hi = head.stroke
        d = head.inverse(*head.home)
        assert 0.5 * (d.max() + d.min()) == pytest.approx(0.5 * (lo + hi), abs=1e-14)
        joints = joint_positions(head, *head.home)
        along = [
            float(np.dot(j - (np.asarray(leg.base) + di * np.asarray(leg.rail)), leg.rail))
            for leg, di, j in zip(head.legs, d, joints)
        ]
        assert all((a > 0.0) == (mode == 'above') for a in along)


# ---------------------------------------------------------------- the general parasitic solvers
def leg_plane_residuals(mech, psi, theta, z, x, y, phi):
    """Each attach point's distance from its leg plane, from scipy's rotation."""
    rot = platform_rotation(psi, theta, phi)
    p = np.array([x, y, z])
    return [
        float(np.dot(p + rot @ np.asarray(leg.attach) - np.asarray(leg.base), leg.normal))
        for leg in mech.legs
    ]


def test_the_general_parasitic_solve_puts_every_attach_point_in_its_leg_plane():
    from conftest import skewed_mechanism

    mech = skewed_mechanism()
    rng = np.random.default_rng(9)
    psi, theta = rng.uniform(-0.4, 0.4, (2, 40))
    z = mech.home_z + rng.uniform(-0.02, 0.02, 40)
    xs, ys, phis = mech.parasitic(psi, theta, z)  # the array solver
    for k in range(40):
        one = mech.parasitic_scalar(psi[k], theta[k], z[k])  # the scalar one
        for x, y, phi in (one, (xs[k], ys[k], phis[k])):
            res = leg_plane_residuals(mech, psi[k], theta[k], z[k], x, y, phi)
            assert max(map(abs, res)) < 1e-13


def test_the_general_parasitic_solve_says_why_it_fails(monkeypatch):
    from conftest import skewed_mechanism
    from prs3_ros import kinematics

    mech = skewed_mechanism()
    with pytest.raises(ConvergenceError) as err:
        mech._parasitic_newton(0.3, -0.2, mech.home_z, max_iterations=1)
    e = err.value
    assert (e.reason, e.iterations) == ('max_iterations', 1) and 1e-14 < e.residual < 1.0
    assert str(e) == (
        'parasitic solve did not converge at psi=0.3 rad, theta=-0.2 rad '
        f'(residual {e.residual:.3g} m)'
    )
    with pytest.raises(ConvergenceError) as err:
        mech._parasitic_newton(0.3, -0.2, math.nan)
    assert err.value.reason == 'diverged' and math.isnan(err.value.residual)
    assert err.value.iterations == 50
    monkeypatch.setattr(kinematics, '_solve3', lambda a, b: None)
    with pytest.raises(ConvergenceError) as err:
        mech._parasitic_newton(0.3, -0.2, mech.home_z)
    e = err.value
    assert (e.reason, e.iterations) == ('singular', 0) and e.residual > 0.0
    assert str(e) == 'parasitic solve: singular leg-plane Jacobian'


def test_the_array_solver_marks_the_poses_it_cannot_solve():
    from conftest import skewed_mechanism

    mech = skewed_mechanism()
    z = mech.home_z
    x, y, phi = mech._parasitic_newton_array(
        np.array([0.1, 0.2]), np.array([0.0, 0.1]), np.array([z, math.nan])
    )
    assert np.isfinite([x[0], y[0], phi[0]]).all() and np.isnan([x[1], y[1], phi[1]]).all()
    empty = mech.parasitic(np.zeros(0), np.zeros(0), np.zeros(0))  # a batch of no poses
    assert [v.shape for v in empty] == [(0,), (0,), (0,)]
    x, y, phi = mech._parasitic_newton_array(0.2, 0.1, z, max_iterations=1)
    assert np.isnan([x, y, phi]).all()  # one step does not reach 1e-10
    x, y, phi = mech._parasitic_newton_array(0.2, 0.1, z, max_iterations=3)
    assert max(map(abs, leg_plane_residuals(mech, 0.2, 0.1, z, x, y, phi))) < 1e-10
