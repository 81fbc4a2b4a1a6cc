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
Five-axis tool-centre-point kinematics: the 3-PRS head on the X/Y axes of a machine (no ROS).

Frames: the machine frame {M}; the head's base frame {O_B} is carried by the X/Y axes, its origin
at ``(X, Y, 0) + base_offset`` in {M}, its axes parallel to {M}'s. The tool tip sits at
``tool_offset`` in the platform frame (default ``(0, 0, -tool_length)``: on the spindle axis, below
the platform). So

    tip = (X, Y, 0) + base_offset + p(psi, theta, z) + T(psi, theta, phi) @ tool_offset

with ``p = (x, y, z)`` and phi the head's parasitic motion. The tool axis is ``T e_z``, which
depends on the tilt alone. Controllers call keeping the tip on the programmed point despite tilts
TCP / RTCP; here it also absorbs the parasitic x, y (the X/Y axes move them away) and phi (which
turns an off-axis tool). Joints are ordered ``(X, Y, d1, d2, d3)`` (metres).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import NamedTuple, Sequence

import numpy as np

from .kinematics import ConvergenceError, Mechanism, rotate, rotation, Status, WorkspaceError

__all__ = ['Machine', 'TipPose']


class TipPose(NamedTuple):
    """The tool in {M}: tip position (m), tilt (rad), and the head's state behind it."""

    tip: tuple[float, float, float]
    psi: float
    theta: float
    z: float
    x: float
    y: float
    phi: float
    iterations: int
    jacobian: tuple | None = None  # the head's, as in ForwardResult


def _pair(name: str, value: Sequence[float]) -> tuple[float, float]:
    lo, hi = (float(v) for v in value)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f'{name} must be (min, max) with min < max, got {value!r}')
    return (lo, hi)


@dataclass(frozen=True)
class Machine:
    """
    A 3-PRS head carried by a machine's X/Y axes.

    :param head: the head's kinematics and limits.
    :param tool_offset: tool tip in the platform frame (m), default 0.1 m down the spindle axis.
    :param base_offset: origin of {O_B} in {M} when X = Y = 0 (m).
    :param x_travel: ``(min, max)`` of the X axis (m).
    :param y_travel: ``(min, max)`` of the Y axis (m).
    """

    head: Mechanism
    tool_offset: tuple[float, float, float] = (0.0, 0.0, -0.1)
    base_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    x_travel: tuple[float, float] = (-0.3, 0.3)
    y_travel: tuple[float, float] = (-0.3, 0.3)

    def __post_init__(self) -> None:
        for name in ('tool_offset', 'base_offset'):
            vec = tuple(float(v) for v in getattr(self, name))
            if len(vec) != 3 or not all(math.isfinite(v) for v in vec):
                raise ValueError(f'{name} must be three finite numbers, got {vec!r}')
            object.__setattr__(self, name, vec)
        object.__setattr__(self, 'x_travel', _pair('x_travel', self.x_travel))
        object.__setattr__(self, 'y_travel', _pair('y_travel', self.y_travel))

    @property
    def bounds(self) -> list[tuple[float, float]]:
        """Position bounds of the five joints ``(X, Y, d1, d2, d3)``."""
        return [self.x_travel, self.y_travel] + [self.head.stroke] * 3

    # ------------------------------------------------------------------ the tip from the joints
    def tip_of(
        self,
        X: float,
        Y: float,
        psi: float,
        theta: float,
        z: float,
        x: float,
        y: float,
        phi: float,
    ) -> tuple[float, float, float]:
        """Tip position in {M} (m) for axis positions and a head pose with its parasitic motion."""
        rx, ry, rz = rotate(psi, theta, phi, self.tool_offset)
        ox, oy, oz = self.base_offset
        return (X + ox + x + rx, Y + oy + y + ry, oz + z + rz)

    def forward(self, joints: Sequence[float], guess: Sequence[float] | None = None) -> TipPose:
        """
        Return the tip pose at the five joints ``(X, Y, d1, d2, d3)``.

        ``guess`` seeds the head's forward kinematics (``(psi, theta, z)``). Raises
        ``ConvergenceError`` / ``WorkspaceError`` as it does.
        """
        X, Y, d1, d2, d3 = (float(v) for v in joints)
        res = self.head.forward_solve((d1, d2, d3), guess)
        tip = self.tip_of(X, Y, res.psi, res.theta, res.z, res.x, res.y, res.phi)
        return TipPose(
            tip, res.psi, res.theta, res.z, res.x, res.y, res.phi, res.iterations, res.jacobian
        )

    # ------------------------------------------------------------------ the joints from a tip goal
    def head_pose_for_tip(
        self, tip: Sequence[float], psi: float, theta: float
    ) -> tuple[float, float, float, float, float, float]:
        """
        Return ``(X, Y, z, x, y, phi)`` that put the tip on ``tip`` (m) at tilt ``(psi, theta)``.

        Axis positions, head height and the parasitic ``x, y, phi`` there. No limits are checked.
        """
        px, py, pz = (float(v) for v in tip)
        ox, oy, oz = self.base_offset
        psi, theta = float(psi), float(theta)
        if not all(math.isfinite(v) for v in (px, py, pz, psi, theta)):
            raise WorkspaceError(
                f'non-finite tip goal {(px, py, pz)} at tilt {(psi, theta)}', limit='non_finite'
            )
        z = pz - oz - self.tool_offset[2]
        # z sets the parasitic motion only when a leg plane is not vertical: a fixed point, exact
        # in one pass for the paper's mechanisms
        independent_of_z = (
            self.head.closed_form != 'none'
        )  # vertical leg planes: one pass is exact
        for _ in range(50):
            x, y, phi = self.head.parasitic_scalar(psi, theta, z)
            rx, ry, rz = rotate(psi, theta, phi, self.tool_offset)
            z_new = pz - oz - rz
            change = abs(z_new - z)
            if independent_of_z or change <= 1e-15:
                break
            z = z_new
        else:
            raise ConvergenceError(
                'tip goal: head height did not settle',
                reason='max_iterations',
                iterations=50,
                residual=change,
            )
        return (px - ox - x - rx, py - oy - y - ry, z_new, x, y, phi)

    def inverse(
        self, tip: Sequence[float], psi: float, theta: float, *, check: bool = True
    ) -> tuple[float, float, float, float, float]:
        """
        Return the joints ``(X, Y, d1, d2, d3)`` (m) that put the tool tip on ``tip`` in {M}.

        The tool axis is at tilt ``(psi, theta)``; the parasitic motion and the tool lever are
        compensated.

        Raises :class:`WorkspaceError`: the head's limits (naming the leg), or
        ``limit="xy_travel"`` naming the axis. ``check=False`` skips the limits (for derivatives
        taken at a limit's edge).
        """
        if not check:
            return self.inverse_with_pose(tip, psi, theta)[0]
        X, Y, z, _, _, _ = self.head_pose_for_tip(tip, psi, theta)
        for name, value, (lo, hi) in (('X', X, self.x_travel), ('Y', Y, self.y_travel)):
            if value < lo:
                raise WorkspaceError(
                    f'axis {name} {value:.6g} m below travel min {lo:.6g} m',
                    limit='xy_travel',
                    value=value,
                    bound=lo,
                )
            if value > hi:
                raise WorkspaceError(
                    f'axis {name} {value:.6g} m above travel max {hi:.6g} m',
                    limit='xy_travel',
                    value=value,
                    bound=hi,
                )
        d1, d2, d3 = self.head.inverse_tuple(psi, theta, z)
        return (X, Y, d1, d2, d3)

    def inverse_with_pose(self, tip: Sequence[float], psi: float, theta: float):
        """
        Return ``(joints, (X, Y, z, x, y, phi))``: :meth:`inverse` without limit checks.

        The head pose it solved on the way comes too (the tool-interpolation cycle needs both).
        """
        pose = self.head_pose_for_tip(tip, psi, theta)
        d, _ = self.head._kinematics(
            float(psi), float(theta), pose[2], jacobian=False, check=False
        )
        return (pose[0], pose[1]) + d, pose

    def inverse_array(self, tip, psi, theta) -> tuple[np.ndarray, np.ndarray]:
        """
        Return :meth:`inverse` for many tip goals at once, and which of them are inside the limits.

        ``tip`` ``(N, 3)``, ``psi`` and ``theta`` ``(N,)``: the joints ``(N, 5)`` (NaN where a leg
        cannot reach) and a boolean ``(N,)``, True where :meth:`inverse` would not raise (the
        head's limits and the X/Y travel). The same values as :meth:`inverse` to rounding, for a
        fraction of its cost per goal (a tool-space plan's limit check takes some 250 at once).
        Raises ``ConvergenceError`` where the head height does not settle (as :meth:`inverse`).
        """
        tip = np.asarray(tip, float).reshape(-1, 3)
        psi = np.asarray(psi, float).reshape(-1)
        theta = np.asarray(theta, float).reshape(-1)
        ox, oy, oz = self.base_offset
        offset = np.asarray(self.tool_offset)
        pz = tip[:, 2]
        z = pz - oz - offset[2]
        closed = self.head.closed_form != 'none'  # vertical leg planes: one pass is exact
        with np.errstate(invalid='ignore'):
            for _ in range(50):
                x, y, phi = (
                    np.broadcast_to(v, psi.shape) for v in self.head.parasitic(psi, theta, z)
                )
                lever = rotation(psi, theta, phi) @ offset
                z_new = pz - oz - lever[:, 2]
                change = np.abs(z_new - z)
                if closed or not np.any(change > 1e-15):
                    break
                z = z_new
            else:
                worst = float(np.nanmax(change))
                raise ConvergenceError(
                    'tip goal: head height did not settle',
                    reason='max_iterations',
                    iterations=50,
                    residual=worst,
                )
        X = tip[:, 0] - ox - x - lever[:, 0]
        Y = tip[:, 1] - oy - y - lever[:, 1]
        batch = self.head.inverse_batch(psi, theta, z_new)
        joints = np.column_stack([X, Y, batch.d])
        (xlo, xhi), (ylo, yhi) = self.x_travel, self.y_travel
        inside = (batch.status == Status.OK) & (X >= xlo) & (X <= xhi) & (Y >= ylo) & (Y <= yhi)
        return joints, inside & np.all(np.isfinite(joints), axis=1)

    def uncompensated(
        self, tip: Sequence[float], psi: float, theta: float
    ) -> tuple[float, float, float, float, float]:
        """
        Return the joints a controller without TCP would command.

        The tip is treated as if the tool stayed at its zero-tilt place under the head and the
        head had no parasitic motion.
        """
        px, py, pz = (float(v) for v in tip)
        ox, oy, oz = self.base_offset
        tx, ty, tz = self.tool_offset
        z = pz - oz - tz
        d1, d2, d3 = self.head.inverse_tuple(psi, theta, z)
        return (px - ox - tx, py - oy - ty, d1, d2, d3)
