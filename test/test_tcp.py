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

"""Five-axis tool-centre-point kinematics: tip goal -> joints -> forward gives the tip back."""

import math

from conftest import skewed_mechanism
import numpy as np
from prs3_ros.kinematics import pm1, pm2, rotation, tilt_from_axis, WorkspaceError
from prs3_ros.machine import Machine
import pytest
from references import platform_rotation

MACHINES = {
    'pm1': Machine(
        pm1(tilt_max=(0.6, 0.6)), tool_offset=(0.0, 0.0, -0.12), base_offset=(0.01, -0.02, 0.05)
    ),
    'pm2': Machine(pm2(tilt_max=(0.6, 0.6)), tool_offset=(0.0, 0.0, -0.15)),
    'pm1_offaxis': Machine(pm1(tilt_max=(0.6, 0.6)), tool_offset=(0.01, -0.005, -0.1)),
    'skewed': Machine(skewed_mechanism(), tool_offset=(0.0, 0.0, -0.1)),
}


@pytest.mark.parametrize('name', list(MACHINES))
def test_tip_goal_round_trip(name):
    mach = MACHINES[name]
    rng = np.random.default_rng(11)
    head = mach.head
    done = 0
    while done < 200:
        psi, theta = rng.uniform(-0.45, 0.45, 2)
        z = head.home_z + rng.uniform(-0.02, 0.02)
        X, Y = rng.uniform(-0.2, 0.2, 2)
        try:
            head.inverse(psi, theta, z)
        except WorkspaceError:
            continue
        x, y, phi = head.parasitic(psi, theta, z)
        tip = mach.tip_of(X, Y, psi, theta, z, x, y, phi)
        joints = mach.inverse(tip, psi, theta)
        np.testing.assert_allclose(joints[:2], (X, Y), atol=1e-12)
        back = mach.forward(joints)
        assert max(abs(a - b) for a, b in zip(back.tip, tip)) < 1e-9
        assert abs(back.psi - psi) < 1e-9 and abs(back.theta - theta) < 1e-9
        # the tool axis is the third column, whatever phi does
        np.testing.assert_allclose(
            tilt_from_axis(rotation(back.psi, back.theta, back.phi)[:, 2]),
            (psi, theta),
            atol=1e-12,
        )
        done += 1


@pytest.mark.parametrize('name', list(MACHINES))
def test_the_joints_of_a_tip_goal_put_the_tip_there_by_an_independent_reference(name):
    """The tip rebuilt from scratch: the head's pose by its solver, the rotation by scipy."""
    mach = MACHINES[name]
    head = mach.head
    rng = np.random.default_rng(5)
    tool = np.asarray(mach.tool_offset)
    done = 0
    while done < 100:
        psi, theta = rng.uniform(-0.45, 0.45, 2)
        tip = np.array(
            [*rng.uniform(-0.1, 0.1, 2), mach.base_offset[2] + head.home_z + tool[2]]
        ) + (0.0, 0.0, rng.uniform(-0.02, 0.02))
        try:
            joints = mach.inverse(tip, psi, theta)
        except WorkspaceError:
            continue
        pose = head.forward_solve(joints[2:])
        assert abs(pose.psi - psi) < 1e-9 and abs(pose.theta - theta) < 1e-9
        platform = np.array([pose.x, pose.y, pose.z])
        rebuilt = (
            np.array([joints[0], joints[1], 0.0])
            + np.asarray(mach.base_offset)
            + platform
            + platform_rotation(pose.psi, pose.theta, pose.phi) @ tool
        )
        np.testing.assert_allclose(rebuilt, tip, atol=1e-9)
        np.testing.assert_allclose(mach.forward(joints).tip, rebuilt, atol=1e-9)
        done += 1


@pytest.mark.parametrize('name', ['pm1', 'pm2', 'pm1_offaxis'])
def test_without_compensation_the_tip_misses_by_parasitic_plus_lever(name):
    mach = MACHINES[name]
    head = mach.head
    tip = (0.05, -0.03, mach.base_offset[2] + head.home_z + mach.tool_offset[2])
    for psi, theta in [(0.1, 0.0), (0.0, 0.2), (0.2, -0.15), (-0.25, 0.25)]:
        naive = mach.uncompensated(tip, psi, theta)
        got = mach.forward(naive).tip
        x, y, phi = head.parasitic(psi, theta, head.home_z)
        lever = rotation(psi, theta, phi) @ np.asarray(mach.tool_offset) - np.asarray(
            mach.tool_offset
        )
        np.testing.assert_allclose(
            np.subtract(got, tip), np.array([x, y, 0.0]) + lever, atol=1e-12
        )
        assert math.hypot(got[0] - tip[0], got[1] - tip[1]) > 1e-4  # a real miss, > 0.1 mm
        exact = mach.forward(mach.inverse(tip, psi, theta)).tip
        assert max(abs(a - b) for a, b in zip(exact, tip)) < 1e-9


def test_bad_tip_goals_are_refused_with_the_reason():
    mach = MACHINES['pm1']
    z_tip = mach.base_offset[2] + mach.head.home_z + mach.tool_offset[2]
    with pytest.raises(WorkspaceError, match=r'axis X .* above travel max 0\.3 m') as err:
        mach.inverse((0.4, 0.0, z_tip), 0.0, 0.0)
    assert err.value.limit == 'xy_travel'
    with pytest.raises(WorkspaceError, match=r'axis Y .* below travel min'):
        mach.inverse((0.0, -0.35, z_tip), 0.0, 0.0)
    with pytest.raises(WorkspaceError) as err:
        mach.inverse((0.0, 0.0, z_tip + 0.1), 0.0, 0.0)
    assert err.value.limit == 'stroke'
    with pytest.raises(WorkspaceError) as err:
        mach.inverse((math.nan, 0.0, z_tip), 0.0, 0.0)
    assert err.value.limit == 'non_finite'
    with pytest.raises(WorkspaceError) as err:
        mach.inverse((0.0, 0.0, z_tip), 0.7, 0.0)
    assert err.value.limit == 'tilt'
    with pytest.raises(ValueError, match='x_travel'):
        Machine(pm1(), x_travel=(0.3, -0.3))


def test_the_travel_limits_to_the_last_bit_and_what_a_refusal_carries():
    mach = Machine(
        pm1(), tool_offset=(0.0, 0.0, -0.1), x_travel=(-0.2, 0.25), y_travel=(-0.1, 0.1)
    )
    z_tip = mach.head.home_z - 0.1
    for axis, (lo, hi) in ((0, mach.x_travel), (1, mach.y_travel)):
        for value, bound, word in ((hi, hi, 'max'), (lo, lo, 'min')):
            tip = [0.0, 0.0, z_tip]
            tip[axis] = value
            joints = mach.inverse(tip, 0.0, 0.0)  # exactly on the limit: inside
            assert joints[axis] == pytest.approx(value, abs=1e-15)
            tip[axis] = value + (1e-12 if word == 'max' else -1e-12)  # just outside
            with pytest.raises(WorkspaceError, match=f'travel {word} {bound:.6g} m') as err:
                mach.inverse(tip, 0.0, 0.0)
            e = err.value
            assert e.limit == 'xy_travel' and e.bound == bound
            assert e.value == pytest.approx(tip[axis], abs=1e-12)
            # without checks (derivatives taken at a limit's edge) it is solved all the same
            q, pose = mach.inverse_with_pose(tip, 0.0, 0.0)
            assert q[axis] == pytest.approx(tip[axis], abs=1e-12) and pose[axis] == q[axis]
    # a tip beyond the stroke: refused with checks, solved without
    far = (0.0, 0.0, z_tip + 0.1)
    with pytest.raises(WorkspaceError):
        mach.inverse(far, 0.0, 0.0)
    q = mach.inverse(far, 0.0, 0.0, check=False)
    assert q[2] > mach.head.stroke[1]
    with pytest.raises(WorkspaceError, match='non-finite tip goal'):
        mach.inverse((0.0, math.inf, z_tip), 0.0, 0.0)


@pytest.mark.parametrize(
    'kwargs, word',
    [
        ({'tool_offset': (0.0, -0.1)}, 'tool_offset must be three finite numbers'),
        ({'tool_offset': (0.0, 0.0, math.nan)}, 'tool_offset must be three finite numbers'),
        ({'base_offset': (0.0, 0.0, 0.0, 0.0)}, 'base_offset must be three finite numbers'),
        ({'base_offset': (math.inf, 0.0, 0.0)}, 'base_offset must be three finite numbers'),
        ({'x_travel': (0.1, 0.1)}, r'x_travel must be \(min, max\) with min < max, got \(0\.1'),
        ({'y_travel': (0.1, 0.1)}, r'y_travel must be \(min, max\) with min < max'),
        ({'y_travel': (-math.inf, 0.1)}, r'y_travel must be \(min, max\)'),
    ],
)
def test_a_machine_with_unusable_offsets_or_travels_is_refused(kwargs, word):
    with pytest.raises(ValueError, match='^' + word):
        Machine(pm1(), **kwargs)


def test_a_machine_keeps_its_values_as_float_tuples():
    mach = Machine(
        pm1(), tool_offset=[0, 0, -1], base_offset=np.array([1, 2, 3]), x_travel=[-1, 2],
        y_travel=np.array([-3, 4]),
    )  # fmt: skip
    for value in (mach.tool_offset, mach.base_offset, mach.x_travel, mach.y_travel):
        assert isinstance(value, tuple) and all(type(v) is float for v in value)
    assert mach.bounds == [(-1.0, 2.0), (-3.0, 4.0)] + [mach.head.stroke] * 3


def test_tcp_error_table_of_the_analysis_cli():
    from prs3_ros.analysis import main, tcp_error_table

    rows = tcp_error_table(MACHINES['pm1'])
    assert len(rows) >= 5
    for r in rows:
        assert r['error_compensated_mm'] < 1e-6
        # an on-axis tool: compensating the lever alone leaves exactly the parasitic x, y
        assert r['error_lever_only_mm'] == pytest.approx(
            math.hypot(r['parasitic_x_mm'], r['parasitic_y_mm']), abs=1e-9
        )
        assert r['error_uncompensated_mm'] > r['error_lever_only_mm']
    assert main(['tcp']) == 0


def test_forward_uses_its_seed_and_returns_the_head_jacobian():
    mach = MACHINES['pm1']
    joints = (0.1, -0.2) + mach.head.inverse_tuple(0.2, -0.15, mach.head.home_z)
    exact = mach.forward(joints)
    seeded = mach.forward(joints, (exact.psi, exact.theta, exact.z))
    assert seeded.iterations <= 1 < exact.iterations
    head = mach.head.forward_solve(joints[2:], None)
    assert exact.jacobian is not None
    np.testing.assert_array_equal(np.asarray(exact.jacobian), np.asarray(head.jacobian))


def test_a_head_height_that_does_not_settle_is_a_convergence_error(monkeypatch):
    """A head whose parasitic twist swings with z (no real head) never settles in 50 passes."""
    from prs3_ros.kinematics import ConvergenceError, Mechanism

    mach = MACHINES['skewed']
    mach = Machine(mach.head, tool_offset=(0.05, 0.0, -0.1))
    monkeypatch.setattr(
        Mechanism, 'parasitic_scalar', lambda self, psi, theta, z: (0.0, 0.0, 1e4 * z)
    )
    with pytest.raises(ConvergenceError) as err:
        mach.head_pose_for_tip((0.0, 0.0, -0.3), 0.3, 0.2)
    e = err.value
    assert str(e).startswith('tip goal: head height did not settle')
    assert e.reason == 'max_iterations' and e.iterations == 50 and 0.0 < e.residual < 1.0


@pytest.mark.parametrize('name', list(MACHINES))
def test_the_array_inverse_is_the_scalar_one_and_says_which_goals_it_would_refuse(name):
    mach = MACHINES[name]
    head = mach.head
    rng = np.random.default_rng(5)
    home = mach.tip_of(0.0, 0.0, 0.0, 0.0, head.home_z, 0.0, 0.0, 0.0)
    n = 300
    # some beyond the tilt range, the X travel, the stroke (a tip far up or down)
    tip = np.array(home) + rng.uniform(-1.0, 1.0, (n, 3)) * (0.4, 0.1, 0.12)
    psi, theta = rng.uniform(-0.7, 0.7, n), rng.uniform(-0.7, 0.7, n)
    joints, inside = mach.inverse_array(tip, psi, theta)
    assert joints.shape == (n, 5) and inside.dtype == bool
    assert 0 < inside.sum() < n  # both kinds drawn
    for k in range(n):
        try:
            expected = mach.inverse(tip[k], psi[k], theta[k])
        except WorkspaceError:
            assert not inside[k], k
            continue
        assert inside[k], k
        np.testing.assert_allclose(joints[k], expected, rtol=0.0, atol=1e-14)


def test_the_array_inverse_marks_a_goal_beyond_the_stroke_and_raises_where_z_does_not_settle(
    monkeypatch,
):
    from prs3_ros.kinematics import ConvergenceError, Mechanism

    mach = MACHINES['pm1']
    home = mach.tip_of(0.0, 0.0, 0.0, 0.0, mach.head.home_z, 0.0, 0.0, 0.0)
    far = (home[0], home[1], home[2] - 5.0)  # the sliders 4.85 m below their stroke
    joints, inside = mach.inverse_array([home, far], [0.0, 0.0], [0.0, 0.0])
    assert inside.tolist() == [True, False]
    np.testing.assert_allclose(joints[1], mach.inverse(far, 0.0, 0.0, check=False), atol=1e-14)
    skewed = Machine(MACHINES['skewed'].head, tool_offset=(0.05, 0.0, -0.1))
    monkeypatch.setattr(Mechanism, 'parasitic', lambda self, psi, theta, z: (0.0, 0.0, 1e4 * z))
    with pytest.raises(ConvergenceError) as err:
        skewed.inverse_array([(0.0, 0.0, -0.3)], [0.3], [0.2])
    e = err.value
    assert str(e).startswith('tip goal: head height did not settle')
    assert e.reason == 'max_iterations' and e.iterations == 50
    assert math.isfinite(e.residual) and e.residual > 0.0  # the last change of the height


def test_the_array_inverse_keeps_the_travel_ends_inside_as_the_scalar_one_does():
    mach = MACHINES['pm1']
    home = mach.tip_of(0.0, 0.0, 0.0, 0.0, mach.head.home_z, 0.0, 0.0, 0.0)
    ox, oy, _ = mach.base_offset
    # untilted, X and Y are the tip less the base offset exactly: each goal on a travel end
    ends = [(x + ox, home[1], home[2]) for x in mach.x_travel]
    ends += [(home[0], y + oy, home[2]) for y in mach.y_travel]
    joints, inside = mach.inverse_array(ends, [0.0] * 4, [0.0] * 4)
    assert [joints[0, 0], joints[1, 0], joints[2, 1], joints[3, 1]] == [
        *mach.x_travel,
        *mach.y_travel,
    ]
    assert inside.tolist() == [True] * 4
    for tip in ends:
        mach.inverse(tip, 0.0, 0.0)  # the scalar inverse takes them too


def test_a_leg_that_cannot_reach_marks_only_its_own_goal_and_warns_nothing():
    import warnings

    mach = MACHINES['pm1']
    home = mach.tip_of(0.0, 0.0, 0.0, 0.0, mach.head.home_z, 0.0, 0.0, 0.0)
    lost = (0.0674, -0.0817, 0.4563)  # upside down: a link cannot reach its rail
    with warnings.catch_warnings():
        warnings.simplefilter('error')  # numpy's invalid-value warnings are errors here
        joints, inside = mach.inverse_array(
            [home, lost, home], [0.0, 0.1733, 0.0], [0.0, -2.5594, 0.0]
        )
    assert inside.tolist() == [True, False, True]
    assert np.isfinite(joints[[0, 2]]).all() and not np.isfinite(joints[1]).all()
    with pytest.raises(WorkspaceError) as err:
        mach.inverse(lost, 0.1733, -2.5594)
    assert err.value.limit in ('reach', 'tilt')
