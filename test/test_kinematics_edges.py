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
from prs3_ros.kinematics import ConvergenceError, pm1, WorkspaceError
import pytest
from references import platform_rotation


def joint_positions(mech, psi, theta, z):
    """The spherical joints in {O_B}, from the parasitic motion and scipy's rotation."""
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
