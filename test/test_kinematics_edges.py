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
from prs3_ros.kinematics import ConvergenceError, pm1, Status, tilt_from_axis, WorkspaceError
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


def test_a_spherical_joint_beyond_its_cone_is_named_with_its_angle():
    """The angle between the link and the platform normal, computed here."""
    psi, theta = 0.25, -0.1
    free = pm1()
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
    mech = pm1(cone_max=cone)
    with pytest.raises(WorkspaceError) as err:
        mech.inverse(psi, theta, z)
    e = err.value
    assert (e.limit, e.leg, e.bound) == ('cone', first + 1, cone)
    assert e.value == pytest.approx(angles[first], abs=1e-12)
    assert str(e) == (
        f'leg {first + 1} spherical joint at {e.value:.6g} rad beyond cone {cone:.6g} rad'
    )
    pm1(cone_max=angles[worst] + 1e-9).inverse(psi, theta, z)  # just inside: accepted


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
    # a seed far outside the tilt range: the first iterate has left the workspace
    with pytest.raises(ConvergenceError) as err:
        mech.forward_solve(d, (1.6, 0.0, mech.home_z))
    e = err.value
    assert (e.reason, e.iterations, e.residual) == ('diverged', 0, math.inf)
    assert str(e) == (
        f'forward kinematics diverged after 0 iterations for d={tuple(float(v) for v in d)} '
        '(iterate left the workspace)'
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
        res = mech.forward_solve(d, None)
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
