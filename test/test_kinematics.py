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

"""Kinematics layer: closed forms, general solver, round trips, Jacobian, limits."""

import dataclasses
import json
import math
from pathlib import Path
import subprocess
import sys

from conftest import SHARED_TABLES, skewed_mechanism, VENDORED_TABLES
import numpy as np
from prs3_ros import kinematics as kin
from prs3_ros.kinematics import ConvergenceError, pm1, pm2, rotation, Status, WorkspaceError
import pytest

MECHANISMS = {'pm1': pm1(), 'pm2': pm2(), 'skewed': skewed_mechanism()}


def constraint_residuals(mech, psi, theta, z):
    """Return leg-plane and link-length residuals from the full pose, with plain numpy matrices."""
    pos, rot = mech.pose(psi, theta, z)
    d = mech.inverse(psi, theta, z)
    plane, length = [], []
    for i, leg in enumerate(mech.legs):
        sphere = pos + rot @ np.asarray(leg.attach)
        slider = np.asarray(leg.base) + d[i] * np.asarray(leg.rail)
        plane.append(np.asarray(leg.normal) @ (sphere - np.asarray(leg.base)))
        length.append(np.linalg.norm(sphere - slider) - leg.length)
    return np.array(plane), np.array(length), pos, rot, d


def test_import_does_not_pull_rclpy():
    code = (
        'import sys, prs3_ros.kinematics, prs3_ros.config, prs3_ros.analysis, '
        'prs3_ros.trajectory, prs3_ros.controller, prs3_ros.machine, prs3_ros.five_axis; '
        "assert 'rclpy' not in sys.modules, 'rclpy imported'; print('clean')"
    )
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == 'clean'


def test_rotation_order_is_ry_rx_rz():
    psi, theta, phi = 0.3, -0.4, 0.2
    c, s = math.cos, math.sin
    ry = np.array([[c(theta), 0, s(theta)], [0, 1, 0], [-s(theta), 0, c(theta)]])
    rx = np.array([[1, 0, 0], [0, c(psi), -s(psi)], [0, s(psi), c(psi)]])
    rz = np.array([[c(phi), -s(phi), 0], [s(phi), c(phi), 0], [0, 0, 1]])
    np.testing.assert_allclose(rotation(psi, theta, phi), ry @ rx @ rz, atol=1e-15)


def test_pm1_frames_follow_the_paper():
    m = pm1()
    b = [np.asarray(leg.base) for leg in m.legs]
    # Y from O_B to B3, X parallel to B1B2, equilateral with circumradius R
    assert b[2][0] == pytest.approx(0) and b[2][1] > 0
    assert (b[1] - b[0])[1] == pytest.approx(0) and (b[1] - b[0])[0] > 0
    assert all(np.linalg.norm(v) == pytest.approx(0.125) for v in b)
    for leg in m.legs:  # each leg plane contains the Z axis and its B_i
        assert np.asarray(leg.normal) @ np.asarray(leg.base) == pytest.approx(0, abs=1e-15)
        assert leg.normal[2] == 0


def test_pm2_closed_form_and_frames():
    m = pm2()
    assert m.legs[1].base[0] > 0 and m.legs[2].base[1] > 0  # X to B2, Y to B3
    for psi, theta in [(0.3, 0.2), (-0.5, 0.4), (0.1, -0.7)]:
        x, y, phi = m.parasitic(psi, theta)
        assert x == pytest.approx(-0.06 * math.sin(psi) * math.sin(theta), abs=1e-16)
        assert y == 0 and phi == 0


@pytest.mark.parametrize('name', ['pm1', 'pm2', 'skewed'])
def test_pose_satisfies_every_constraint(name):
    m = MECHANISMS[name]
    rng = np.random.default_rng(1)
    z0 = m.home_z
    checked = 0
    for _ in range(200):
        psi, theta = rng.uniform(-0.4, 0.4, 2)
        z = z0 + rng.uniform(-0.02, 0.02)
        try:
            plane, length, _, rot, _ = constraint_residuals(m, psi, theta, z)
        except WorkspaceError:
            continue
        checked += 1
        assert np.abs(plane).max() < 1e-13
        assert np.abs(length).max() < 1e-13
        # the tool axis (third column) depends on psi and theta only
        np.testing.assert_allclose(
            rot[:, 2],
            [math.sin(theta) * math.cos(psi), -math.sin(psi), math.cos(theta) * math.cos(psi)],
            atol=1e-15,
        )
    assert checked > 100


@pytest.mark.parametrize('name', ['pm1', 'pm2'])
def test_closed_form_matches_general_solver(name):
    m = MECHANISMS[name]
    general = dataclasses.replace(m, closed_form='none')
    rng = np.random.default_rng(2)
    psi = rng.uniform(-1.0, 1.0, 500)
    theta = rng.uniform(-1.0, 1.0, 500)
    np.testing.assert_allclose(
        np.array(general.parasitic(psi, theta)), np.array(m.parasitic(psi, theta)), atol=1e-13
    )
    for p, t in zip(psi[:50], theta[:50]):
        np.testing.assert_allclose(
            general.parasitic(float(p), float(t)), m.parasitic(float(p), float(t)), atol=1e-13
        )


def test_closed_form_is_refused_for_other_legs():
    m = skewed_mechanism()
    with pytest.raises(ValueError, match='closed_form'):
        dataclasses.replace(m, closed_form='pm1', closed_form_size=0.075)


@pytest.mark.parametrize('name', ['pm1', 'pm2', 'skewed'])
def test_scalar_and_array_paths_agree(name):
    m = MECHANISMS[name]
    g = np.linspace(-0.5, 0.5, 9)
    x, y, phi = m.parasitic(g[:, None], g[None, :])
    assert x.shape == (9, 9)
    for i in (0, 3, 8):
        for j in (1, 4, 7):
            got = m.parasitic(g[i], g[j])
            assert all(isinstance(v, float) for v in got)
            np.testing.assert_allclose(got, (x[i, j], y[i, j], phi[i, j]), atol=1e-14)
    batch = m.inverse_batch(g[:, None], g[None, :], m.home_z)
    for i in range(9):
        for j in range(9):
            try:
                d = m.inverse(g[i], g[j], m.home_z)
            except WorkspaceError:
                assert batch.status[i, j] != Status.OK
            else:
                assert batch.status[i, j] == Status.OK
                np.testing.assert_allclose(batch.d[i, j], d, atol=1e-14)


def test_pm1_home_and_symmetry():
    m = pm1()
    np.testing.assert_allclose(m.inverse(*m.home), [0.15, 0.15, 0.15], atol=1e-14)
    assert m.parasitic(0.0, 0.0) == (0.0, 0.0, 0.0)
    # x is odd in theta, y even in psi (the symmetric distributions of Figures 5 and 6)
    for psi, theta in [(0.3, 0.4), (-0.2, 0.7)]:
        x, y, phi = m.parasitic(psi, theta)
        x2, y2, phi2 = m.parasitic(psi, -theta)
        assert x2 == pytest.approx(-x) and phi2 == pytest.approx(-phi)
        assert m.parasitic(-psi, theta)[1] == pytest.approx(y)


def test_paper_tables_reproduced(paper_tables):
    from prs3_ros.analysis import paper_table

    def agree(ours, printed):
        # the paper prints 4 decimals, sometimes fewer (16.75, 62.5): compare at its precision
        decimals = len(repr(float(printed)).split('.')[1])
        return abs(ours - printed) <= 0.5 * 10**-decimals + 1e-12

    t3 = paper_tables['pm1_table3']
    ours = {size: paper_table('pm1', size, 5.0)['rows'] for size in (250, 100)}
    for row in t3['rows']:
        range_deg, x250, x100, y250, y100 = row
        for size, xs, ys in ((250, x250, y250), (100, x100, y100)):
            ours_row = next(r for r in ours[size] if r['range_deg'] == range_deg)
            assert agree(ours_row['grid']['x_max_mm'], xs), (range_deg, size, ours_row)
            assert agree(ours_row['grid']['y_max_mm'], ys), (range_deg, size, ours_row)
    t5 = paper_tables['pm2_table5']
    ours = {size: paper_table('pm2', size, 5.0)['rows'] for size in (250, 100)}
    for range_deg, x250, x100 in t5['rows']:
        for size, xs in ((250, x250), (100, x100)):
            ours_row = next(r for r in ours[size] if r['range_deg'] == range_deg)
            assert agree(ours_row['grid']['x_max_mm'], xs), (range_deg, size, ours_row)
            assert ours_row['grid']['y_max_mm'] == 0 and ours_row['grid']['phi_max_deg'] == 0


def test_exact_maximum_beats_the_paper_grid_at_60_deg():
    from prs3_ros.analysis import paper_table

    row = paper_table('pm1', 250, 5.0)['rows'][0]
    assert row['range_deg'] == 60
    assert row['grid']['x_max_mm'] == pytest.approx(80.6789, abs=5e-5)
    assert row['exact']['x_max_mm'] > row['grid']['x_max_mm'] + 0.04
    # the true maximum lies between grid points, on the theta = +-60 deg edge
    psi, theta = row['exact']['x_argmax_deg']
    assert abs(abs(theta) - 60) < 1e-6 and 45 < abs(psi) < 50
    # and it is a maximum: the closed form there matches, and a fine grid never exceeds it
    m = pm1(r=0.25)
    g = np.radians(np.linspace(-60, 60, 2401))
    fine = np.abs(m.parasitic(g[:, None], g[None, :])[0]).max() * 1e3
    assert fine <= row['exact']['x_max_mm'] + 1e-9
    assert fine > row['exact']['x_max_mm'] - 1e-3


def test_vendored_tables_match_shared():
    if not SHARED_TABLES.exists():
        pytest.skip('shared/ reference not beside the repository')
    assert json.loads(SHARED_TABLES.read_text()) == json.loads(VENDORED_TABLES.read_text())


@pytest.mark.parametrize('name', ['pm1', 'pm2', 'skewed'])
def test_forward_inverse_round_trip(name):
    m = MECHANISMS[name]
    rng = np.random.default_rng(3)
    done = 0
    worst = 0.0
    while done < 300:
        q = (
            rng.uniform(-0.45, 0.45),
            rng.uniform(-0.45, 0.45),
            m.home_z + rng.uniform(-0.03, 0.03),
        )
        try:
            d = m.inverse(*q)
        except WorkspaceError:
            continue
        res = m.forward_solve(d)  # from home: a cold start
        err = max(abs(a - b) for a, b in zip((res.psi, res.theta, res.z), q))
        worst = max(worst, err)
        np.testing.assert_allclose(m.parasitic(*q[:2], q[2]), (res.x, res.y, res.phi), atol=1e-9)
        done += 1
    assert worst < 1e-9


@pytest.mark.parametrize('name', ['pm1', 'pm2', 'skewed'])
def test_seeded_forward_converges_in_few_iterations(name):
    """Check a 1 kHz control loop: each cycle seeded from the previous one converges in <= 3."""
    m = MECHANISMS[name]
    t = np.arange(0.0, 1.0, 1e-3)
    psi = 0.3 * np.sin(2 * math.pi * t)
    theta = 0.3 * np.cos(2 * math.pi * t)
    z = m.home_z + 0.01 * np.sin(4 * math.pi * t)
    guess = (float(psi[0]), float(theta[0]), float(z[0]))
    most = 0
    for q in zip(psi, theta, z):
        d = m.inverse_tuple(*q)
        res = m.forward_solve(d, guess)
        most = max(most, res.iterations)
        assert max(abs(res.psi - q[0]), abs(res.theta - q[1]), abs(res.z - q[2])) < 1e-9
        guess = (res.psi, res.theta, res.z)
    assert 1 <= most <= 3


@pytest.mark.parametrize('name', ['pm1', 'pm2', 'skewed'])
def test_jacobian_matches_finite_differences(name):
    m = MECHANISMS[name]
    rng = np.random.default_rng(4)
    h = 1e-6
    for _ in range(40):
        q = np.array(
            [rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4), m.home_z + rng.uniform(-0.02, 0.02)]
        )
        jac = m.jacobian(*q)
        fd = np.empty((3, 3))
        for k in range(3):
            e = np.zeros(3)
            e[k] = h
            fd[:, k] = (
                np.array(m._kinematics(*(q + e), jacobian=False, check=False)[0])
                - np.array(m._kinematics(*(q - e), jacobian=False, check=False)[0])
            ) / (2 * h)
        np.testing.assert_allclose(jac, fd, atol=1e-8)


def test_condition_number_and_threshold():
    m = pm1()
    home = m.condition_number(*m.home)
    assert 1.0 <= home < kin.SINGULARITY_CONDITION_THRESHOLD
    # as a link approaches perpendicular to its rail (rho . u -> 0) the Jacobian blows up
    psi, theta = 0.25, 0.1
    pos, rot = m.pose(psi, theta, m.home_z)
    offsets = [
        math.hypot(*(pos + rot @ np.asarray(leg.attach) - np.asarray(leg.base))[:2])
        for leg in m.legs
    ]
    values = []
    for lean in (1e-2, 1e-3, 1e-4):
        nearly_flat = pm1(leg_length=math.hypot(max(offsets), lean))
        values.append(nearly_flat.condition_number(psi, theta, m.home_z))
    assert values[0] < values[1] < values[2]
    assert values[2] > kin.SINGULARITY_CONDITION_THRESHOLD


# ---------------------------------------------------------------------- every WorkspaceError
# branch
def test_error_non_finite():
    m = pm1()
    for bad in [(math.nan, 0, m.home_z), (0, math.inf, m.home_z), (0, 0, -math.inf)]:
        with pytest.raises(WorkspaceError) as err:
            m.inverse(*bad)
        assert err.value.limit == 'non_finite'
    with pytest.raises(WorkspaceError):
        m.forward([0.15, math.nan, 0.15])


def test_error_tilt():
    m = pm1(tilt_max=(0.5, 0.4))
    with pytest.raises(WorkspaceError, match='psi') as err:
        m.inverse(0.51, 0.0, m.home_z)
    assert err.value.limit == 'tilt' and err.value.bound == 0.5
    with pytest.raises(WorkspaceError, match='theta'):
        m.inverse(0.0, -0.41, m.home_z)


def test_error_reach():
    m = pm1(leg_length=0.03)  # shorter than the 45 mm between rail and spherical joint
    with pytest.raises(WorkspaceError, match='leg 1 link cannot reach') as err:
        m.inverse(0.0, 0.0, 0.3)
    assert err.value.limit == 'reach' and err.value.leg == 1


def test_error_stroke_names_leg_and_limit():
    m = pm1()
    with pytest.raises(WorkspaceError, match=r'above stroke max 0\.195 m') as err:
        m.inverse(0.0, 0.0, m.home_z + 0.05)
    assert err.value.limit == 'stroke' and err.value.value > 0.195
    with pytest.raises(WorkspaceError, match=r'leg 3 slider .* below stroke min 0\.105 m') as err:
        m.inverse(-0.8, 0.0, m.home_z)
    assert err.value.leg == 3


def test_error_cone():
    m = pm1(cone_max=math.radians(15))
    m.inverse(*m.home)  # the link leans 13 degrees at home
    with pytest.raises(WorkspaceError, match='cone') as err:
        m.inverse(0.2, 0.0, m.home_z)
    assert err.value.limit == 'cone'


def test_batch_marks_each_status():
    m = pm1(tilt_max=(0.5, 0.5), cone_max=math.radians(15))
    z = m.home_z
    batch = m.inverse_batch([math.nan, 0.6, 0.0, 0.2, 0.0], 0.0, [z, z, z + 0.05, z, z])
    assert list(batch.status) == [
        Status.NON_FINITE,
        Status.TILT,
        Status.STROKE,
        Status.CONE,
        Status.OK,
    ]
    assert np.isfinite(batch.d[4]).all()
    short = pm1(leg_length=0.03)
    batch = short.inverse_batch(0.0, 0.0, [0.2, 0.3])
    assert list(batch.status) == [Status.REACH, Status.REACH] and np.isnan(batch.d).all()


def test_convergence_errors_are_typed():
    m = pm1()
    d = m.inverse(0.3, -0.3, m.home_z)
    with pytest.raises(ConvergenceError) as err:
        m.forward(d, max_iterations=1)
    assert err.value.reason == 'max_iterations' and err.value.iterations == 1
    with pytest.raises(ConvergenceError) as err:
        m.forward([0.0, 0.4, -0.5])  # no pose gives these sliders
    assert err.value.reason in ('diverged', 'max_iterations', 'singular')


def test_leg_validation():
    with pytest.raises(ValueError, match='perpendicular'):
        kin.Leg(base=(0, 0, 0), rail=(0, 0, 1), normal=(0, 0.6, 0.8), attach=(0, 0, 0), length=0.2)
    with pytest.raises(ValueError, match='unit'):
        kin.Leg(base=(0, 0, 0), rail=(0, 0, 2), normal=(1, 0, 0), attach=(0, 0, 0), length=0.2)
    with pytest.raises(ValueError, match='length'):
        kin.Leg(base=(0, 0, 0), rail=(0, 0, 1), normal=(1, 0, 0), attach=(0, 0, 0), length=-1)
    with pytest.raises(ValueError, match='stroke'):
        pm1(stroke=(0.2, 0.1))


def test_analysis_cli_json_contract(capsys, tmp_path):
    from prs3_ros.analysis import main

    assert (
        main(['table', '--mechanism', 'pm1', '--size-mm', '250', '--step-deg', '5', '--json']) == 0
    )
    table = json.loads(capsys.readouterr().out)
    assert (table['mechanism'], table['size_mm'], table['step_deg']) == ('pm1', 250, 5)
    assert [r['range_deg'] for r in table['rows']] == [60, 45, 30, 15, 10, 5]
    for row in table['rows']:
        assert set(row['grid']) == {'x_max_mm', 'y_max_mm', 'phi_max_deg'}
        assert {'x_max_mm', 'y_max_mm', 'phi_max_deg', 'x_argmax_deg'} <= set(row['exact'])
        assert row['exact']['x_max_mm'] >= row['grid']['x_max_mm'] - 1e-9
    assert (
        main(['table', '--mechanism', 'pm1', '--size-mm', '250', '--step-deg', '7']) == 2
    )  # 7 does not divide
    assert 'does not divide' in capsys.readouterr().err
    png = tmp_path / 'ws.png'
    assert (
        main(
            [
                'workspace',
                '--config',
                str(Path(__file__).parents[1] / 'config' / 'pm1.yaml'),
                '--json',
                '--png',
                str(png),
            ]
        )
        == 0
    )
    report = json.loads(capsys.readouterr().out)
    assert png.stat().st_size > 10_000 and 0.5 < report['reachable_fraction'] <= 1.0
    assert report['square_tilt_deg'] == pytest.approx(23.0)


@pytest.mark.parametrize('scale', [1.0, 1e-3, 1e-7])
def test_condition_of_matches_numpy_svd_down_to_near_singular(scale):
    """The closed form for /diagnostics against numpy's SVD, on random and near-rank-2 matrices."""
    mech = pm1()
    k = 1.0 / mech.characteristic_length
    rng = np.random.default_rng(7)
    for _ in range(300):
        jac = rng.normal(size=(3, 3))
        u, _, vt = np.linalg.svd(jac)
        jac = u @ np.diag([1.0, rng.uniform(0.1, 1.0), scale * rng.uniform(0.5, 1.0)]) @ vt
        ref = jac.copy()
        ref[:, :2] *= k
        sv = np.linalg.svd(ref, compute_uv=False)
        assert mech.condition_of(jac) == pytest.approx(sv[0] / sv[-1], rel=1e-9)
    assert mech.condition_of(np.zeros((3, 3))) == math.inf
