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
The analysis CLI's numbers that the paper's tables do not print: phi, and the workspace report.

Each is judged against a reference of the test's own: the mechanism's scalar inverse pose by
pose, and the closed-form twist of PM I at the corner of the tilt square.
"""

import math
from pathlib import Path

from analysis_support import reachable
import numpy as np
from prs3_ros.analysis import paper_table, workspace_report
from prs3_ros.config import load_parameters, mechanism_from_params
import pytest

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'pm1.yaml'


def test_the_tables_phi_is_in_degrees_and_peaks_at_the_corners():
    """
    PM I's twist at psi = theta = a: tan(phi) = sin(a)^2 / (2 cos(a)), largest at the corners.

    From T = Ry(theta) Rx(psi) Rz(phi) and the leg planes through the base's centre: its
    magnitude, the table's, has no sign to lose. At 60 deg: atan(0.75) = 36.87 deg.
    """
    for row in paper_table('pm1', 250, 5.0)['rows']:
        a = math.radians(row['range_deg'])
        corner = math.degrees(math.atan(math.sin(a) ** 2 / (2.0 * math.cos(a))))
        assert row['grid']['phi_max_deg'] == pytest.approx(corner, abs=1e-9), row
        assert row['exact']['phi_max_deg'] == pytest.approx(corner, abs=1e-9), row


def mechanism(tilt_max=None):
    params = load_parameters(CONFIG)
    if tilt_max is not None:
        params['limits.tilt_max_rad'] = list(tilt_max)
    return mechanism_from_params(params)


@pytest.mark.parametrize('tilt_max', [(0.1, 0.25), (0.2, 0.3), (0.5, 0.3)])
def test_the_workspace_grid_holds_zero_the_step_and_both_limits(tilt_max):
    """
    Any limits: zero in the middle, the step between, the limits at the ends.

    Spread evenly from limit to limit, 0.1 rad at 0.5 deg steps gave 24 points: no zero tilt,
    and the square's search ran off the grid's end (IndexError).
    """
    mech = mechanism(tilt_max)
    report = workspace_report(mech, mech.home_z, 0.5)
    for grid, limit in ((report['_psi_deg'], tilt_max[0]), (report['_theta_deg'], tilt_max[1])):
        middle = grid.size // 2
        assert grid.size % 2 == 1 and grid[middle] == 0.0
        assert grid[0] == -math.degrees(limit) and grid[-1] == math.degrees(limit)
        np.testing.assert_allclose(np.diff(grid[middle:-1]), 0.5, atol=1e-12)
        assert 0.0 < grid[-1] - grid[-2] <= 0.5 + 1e-12
    # every tilt of these boxes is reachable at home: the square is the smaller limit, the
    # axes' extents the limits themselves
    assert report['reachable_fraction'] == 1.0
    assert report['square_tilt_deg'] == round(math.degrees(min(tilt_max)), 9)
    assert report['psi_extent_deg_at_theta0'] == [round(math.degrees(s * tilt_max[0]), 9)
                                                  for s in (-1, 1)]
    assert report['theta_extent_deg_at_psi0'] == [round(math.degrees(s * tilt_max[1]), 9)
                                                  for s in (-1, 1)]


def test_the_workspace_report_agrees_with_the_scalar_inverse_pose_by_pose():
    """At a height where the stroke cuts the corners: each grid pose, the square and the axes."""
    mech = mechanism()
    z = mech.home_z + 0.02
    report = workspace_report(mech, z, 1.0)
    psi, theta = np.radians(report['_psi_deg']), np.radians(report['_theta_deg'])
    ok = np.array([[reachable(mech, p, t, z) for t in theta] for p in psi])
    assert 0.0 < ok.mean() < 1.0  # the stroke does cut it
    assert report['reachable_fraction'] == ok.mean()
    assert report['status_counts']['ok'] == ok.sum()
    cp, ct = psi.size // 2, theta.size // 2
    # the largest square around zero tilt that is reachable throughout
    square = max(
        (s for s in report['_psi_deg'][cp:]
         if ok[np.ix_(np.abs(report['_psi_deg']) <= s, np.abs(report['_theta_deg']) <= s)].all()),
        default=0.0,
    )
    assert report['square_tilt_deg'] == round(float(square), 9)
    assert 0.0 < square < math.degrees(mech.tilt_max[0])

    def extent(line, deg):
        lo = hi = line.size // 2
        while lo > 0 and line[lo - 1]:
            lo -= 1
        while hi < line.size - 1 and line[hi + 1]:
            hi += 1
        return [round(float(deg[lo]), 9), round(float(deg[hi]), 9)]

    assert report['psi_extent_deg_at_theta0'] == extent(ok[:, ct], report['_psi_deg'])
    assert report['theta_extent_deg_at_psi0'] == extent(ok[cp, :], report['_theta_deg'])
