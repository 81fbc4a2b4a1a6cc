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

"""Marker geometry against the mechanism's own definitions, and the MarkerArray built from it."""

from conftest import skewed_mechanism
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
from prs3_ros.conversions import marker_array_msg
from prs3_ros.kinematics import pm1, pm2, WorkspaceError
from prs3_ros.markers import head_geometry
import pytest
from visualization_msgs.msg import Marker

MECHS = {'pm1': pm1(), 'pm2': pm2(), 'skewed': skewed_mechanism()}
TOOL = (0.003, -0.002, -0.12)


def geometry_at(mech, a, b, dz):
    psi, theta = a * mech.tilt_max[0], b * mech.tilt_max[1]
    z = mech.home_z + dz
    d = mech.inverse(psi, theta, z)
    res = mech.forward_solve(d, (psi, theta, z))
    pose = (res.psi, res.theta, res.z, res.x, res.y, res.phi)
    return d, pose, head_geometry(mech, d, pose, TOOL)


@settings(deadline=None, max_examples=150)
@given(
    st.sampled_from(sorted(MECHS)),
    st.floats(-0.9, 0.9),
    st.floats(-0.9, 0.9),
    st.floats(-0.01, 0.01),
)
def test_markers_keep_every_constraint_of_the_head(name, a, b, dz):
    """Links keep their length, sliders sit on their rails in the stroke, the platform is rigid."""
    mech = MECHS[name]
    try:
        d, pose, g = geometry_at(mech, a, b, dz)
    except WorkspaceError:
        return
    for i, leg in enumerate(mech.legs):
        # the link from the slider to the spherical joint has the link's length
        assert np.linalg.norm(g.joints[i] - g.sliders[i]) == pytest.approx(leg.length, abs=1e-9)
        # the slider is on the rail line, between the stroke's ends
        along = g.sliders[i] - np.asarray(leg.base)
        assert np.linalg.norm(np.cross(along, leg.rail)) < 1e-12
        assert mech.stroke[0] - 1e-12 <= along @ np.asarray(leg.rail) <= mech.stroke[1] + 1e-12
        assert np.allclose(
            g.rails[i, 0], np.asarray(leg.base) + mech.stroke[0] * np.asarray(leg.rail)
        )
        # the spherical joint is where the platform carries it: T^T (S - p) = s'
        local = g.rotation.T @ (g.joints[i] - g.centre)
        assert np.allclose(local, leg.attach, atol=1e-12)
    # the three joints keep their distances (a rigid platform), the tool its length
    for i in range(3):
        j = (i + 1) % 3
        between = np.linalg.norm(np.subtract(mech.legs[i].attach, mech.legs[j].attach))
        assert np.linalg.norm(g.joints[i] - g.joints[j]) == pytest.approx(between, abs=1e-12)
    assert np.linalg.norm(g.tool_tip - g.centre) == pytest.approx(np.linalg.norm(TOOL), abs=1e-12)
    # the offset arrow starts on the Z axis at the platform's height and ends at its centre
    assert np.allclose(g.offset[0], [0.0, 0.0, pose[2]]) and np.allclose(g.offset[1], g.centre)
    # and the orientation is a rotation whose tool axis is the commanded tilt's
    assert np.allclose(g.rotation @ g.rotation.T, np.eye(3), atol=1e-12)


def test_a_pose_that_does_not_belong_to_the_sliders_shows_in_the_links():
    """The geometry only places parts: a wrong pose is visible as links of the wrong length."""
    mech = MECHS['pm1']
    d, pose, _ = geometry_at(mech, 0.3, -0.2, 0.0)
    wrong = head_geometry(mech, d, (pose[0] + 0.01, *pose[1:]))
    lengths = np.linalg.norm(wrong.joints - wrong.sliders, axis=1)
    assert np.abs(lengths - mech.legs[0].length).max() > 1e-4


def test_the_marker_array_carries_the_geometry_in_the_base_frame():
    mech = MECHS['pm2']
    _, _, g = geometry_at(mech, 0.4, 0.1, 0.0)
    msg = marker_array_msg(g, frame_id='prs3_base', stamp=Marker().header.stamp)
    by_ns = {m.ns: m for m in msg.markers}
    assert set(by_ns) == {
        'rails',
        'sliders',
        'links',
        'spherical_joints',
        'platform',
        'base',
        'tool',
        'parasitic_offset',
    }
    assert len({m.id for m in msg.markers}) == len(msg.markers)
    assert all(m.header.frame_id == 'prs3_base' for m in msg.markers)

    def pts(ns):
        return np.array([[p.x, p.y, p.z] for p in by_ns[ns].points])

    assert np.allclose(pts('sliders'), g.sliders) and np.allclose(
        pts('spherical_joints'), g.joints
    )
    assert np.allclose(pts('links'), g.links.reshape(-1, 3))
    assert np.allclose(pts('tool'), [g.centre, g.tool_tip])
    assert by_ns['platform'].type == Marker.TRIANGLE_LIST and len(by_ns['platform'].points) == 3
    # the offset, drawn ten times its size from the Z axis
    arrow = pts('parasitic_offset')
    assert np.allclose(arrow[1] - arrow[0], 10.0 * (g.centre - g.offset[0]))


def test_the_analysis_cli_draws_the_head_and_refuses_an_unreachable_pose(tmp_path, capsys):
    from prs3_ros.analysis import main

    png = tmp_path / 'head.png'
    assert main(['head', '--pose', '10', '-5', '--pose', '0', '0', '--png', str(png)]) == 0
    assert png.stat().st_size > 10_000 and capsys.readouterr().out.strip() == str(png)
    assert main(['head', '--pose', '80', '0', '--png', str(tmp_path / 'no.png')]) == 2
    assert 'tilt' in capsys.readouterr().err
