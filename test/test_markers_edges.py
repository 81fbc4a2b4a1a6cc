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
Each part of the head's drawn geometry where the test puts it by the definitions.

``test_markers.py`` holds the geometry to the head's constraints (lengths, planes, rigidity);
here every point is placed by hand from the legs, the pose (scipy's rotation) and the tool, so a
sign or an end of a rail taken wrongly shows, and any three numbers are accepted as sliders and
as the tool.
"""

from conftest import skewed_mechanism
import numpy as np
from prs3_ros.kinematics import pm1
from prs3_ros.markers import head_geometry
import pytest
from scipy.spatial.transform import Rotation


@pytest.mark.parametrize('mech', [pm1(), skewed_mechanism()], ids=['pm1', 'skewed'])
def test_every_point_is_where_the_definitions_put_it(mech):
    d = mech.inverse(0.12, -0.07, mech.home_z + 0.002)
    res = mech.forward_solve(d, (0.12, -0.07, mech.home_z + 0.002))
    pose = (res.psi, res.theta, res.z, res.x, res.y, res.phi)
    tool = (0.004, -0.003, -0.11)
    g = head_geometry(mech, d, pose, tool)
    rot = Rotation.from_euler('YXZ', [res.theta, res.psi, res.phi]).as_matrix()
    centre = np.array([res.x, res.y, res.z])
    lo, hi = mech.stroke
    np.testing.assert_allclose(g.rotation, rot, atol=1e-15)
    np.testing.assert_array_equal(g.centre, centre)
    for i, leg in enumerate(mech.legs):
        b, u = np.array(leg.base), np.array(leg.rail)
        np.testing.assert_array_equal(g.rail_origins[i], b)
        np.testing.assert_allclose(g.rails[i], [b + lo * u, b + hi * u], atol=1e-16)
        np.testing.assert_allclose(g.sliders[i], b + d[i] * u, atol=1e-16)
        np.testing.assert_allclose(g.joints[i], centre + rot @ np.array(leg.attach), atol=1e-15)
        np.testing.assert_allclose(g.links[i], [g.sliders[i], g.joints[i]], atol=0)
    np.testing.assert_allclose(g.tool_tip, centre + rot @ np.array(tool), atol=1e-15)
    np.testing.assert_array_equal(g.offset, [[0.0, 0.0, res.z], centre])
    # the default tool: 120 mm down the tool axis
    tip = head_geometry(mech, d, pose).tool_tip
    np.testing.assert_allclose(tip, centre + rot @ np.array([0.0, 0.0, -0.12]), atol=1e-15)


def test_any_three_numbers_are_sliders_and_a_tool():
    mech = pm1()
    d = mech.inverse(0.1, 0.05, mech.home_z)
    res = mech.forward_solve(d, (0.1, 0.05, mech.home_z))
    pose = [res.psi, res.theta, res.z, res.x, res.y, res.phi]
    flat = head_geometry(mech, tuple(d), pose, (0.0, 0.01, -0.1))
    for sliders, tool in (
        (np.array([d]), np.array([[0.0, 0.01, -0.1]])),  # a row
        (np.array(d).reshape(3, 1), np.array([0.0, 0.01, -0.1]).reshape(3, 1)),  # a column
        (list(d), [0, 0.01, -0.1]),
    ):
        g = head_geometry(mech, sliders, pose, tool)
        np.testing.assert_array_equal(g.sliders, flat.sliders)
        np.testing.assert_array_equal(g.tool_tip, flat.tool_tip)
        assert g.sliders.dtype == float and g.tool_tip.shape == (3,)
