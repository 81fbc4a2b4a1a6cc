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
The head's geometry at a state, for RViz markers and for pictures: ROS-free, numpy only.

:func:`head_geometry` places every part from the slider positions ``d`` and the platform pose the
forward kinematics gives for them, in the base frame {O_B} (metres): rail origins and rail
segments over the stroke, sliders on their rails (``b + d u``), spherical joints on the platform
(``p + T s'``), the links between them, the platform triangle, the tool from the platform centre to
its tip (``p + T t``), and the parasitic offset ``(x, y)`` of the platform centre from the Z axis.
The node turns it into a ``visualization_msgs/MarkerArray``; ``prs3-analyze head`` draws it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .kinematics import Mechanism, rotation

__all__ = ['HeadGeometry', 'head_geometry']


@dataclass(frozen=True)
class HeadGeometry:
    """
    Where each part of the head is (metres, base frame).

    :param rail_origins: ``(3, 3)`` rail origins ``b_i``.
    :param rails: ``(3, 2, 3)`` each rail from the stroke's min to its max.
    :param sliders: ``(3, 3)`` slider positions ``b_i + d_i u_i``.
    :param joints: ``(3, 3)`` spherical-joint centres ``p + T s'_i``.
    :param centre: ``(3,)`` platform centre O_m, ``p = (x, y, z)``.
    :param rotation: ``(3, 3)`` platform orientation ``T = Ry(theta) Rx(psi) Rz(phi)``.
    :param tool_tip: ``(3,)`` ``p + T t`` for the tool vector ``t`` in the platform frame.
    :param offset: ``(2, 3)`` the parasitic offset: from ``(0, 0, z)`` to the centre.
    """

    rail_origins: np.ndarray
    rails: np.ndarray
    sliders: np.ndarray
    joints: np.ndarray
    centre: np.ndarray
    rotation: np.ndarray
    tool_tip: np.ndarray
    offset: np.ndarray

    @property
    def links(self) -> np.ndarray:
        """Return ``(3, 2, 3)``: each link from its slider to its spherical joint."""
        return np.stack([self.sliders, self.joints], axis=1)


def head_geometry(
    mech: Mechanism,
    d: Sequence[float],
    pose: Sequence[float],
    tool: Sequence[float] = (0.0, 0.0, -0.12),
) -> HeadGeometry:
    """
    Return the geometry at slider positions ``d`` and the pose ``(psi, theta, z, x, y, phi)``.

    ``pose`` is what the forward kinematics returns for ``d`` (the node has both each cycle);
    ``tool`` is the tool tip in the platform frame (metres; default 120 mm down the tool axis).
    Nothing is solved here: the parts are placed, so the links' lengths show whether ``d`` and
    ``pose`` belong together.
    """
    psi, theta, z, x, y, phi = (float(v) for v in pose)
    d = np.asarray(d, dtype=float).reshape(3)
    rot = rotation(psi, theta, phi)
    centre = np.array([x, y, z])
    base = np.array([leg.base for leg in mech.legs])
    rail = np.array([leg.rail for leg in mech.legs])
    attach = np.array([leg.attach for leg in mech.legs])
    lo, hi = mech.stroke
    rails = np.stack([base + lo * rail, base + hi * rail], axis=1)
    sliders = base + d[:, None] * rail
    joints = centre + attach @ rot.T
    tip = centre + rot @ np.asarray(tool, dtype=float).reshape(3)
    offset = np.array([[0.0, 0.0, z], centre])
    return HeadGeometry(base, rails, sliders, joints, centre, rot, tip, offset)
