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
Kinematics of 3-PRS parallel mechanisms (numpy and ``math`` only, no ROS).

Conventions
-----------
* Frames: the base frame {O_B} is fixed; the platform frame {O_m} moves with the platform. The
  platform pose is ``p = (x, y, z)`` (position of O_m in {O_B}, metres) and ``T = Ry(theta) @
  Rx(psi) @ Rz(phi)`` (radians), so a platform point ``s'`` lies at ``p + T s'``.
* A 3-PRS head has three degrees of freedom. The independent coordinates are the two tilts ``(psi,
  theta)`` and the height ``z``; ``(x, y, phi)`` are the *parasitic motions*, fixed by the three
  leg-plane constraints ``n_i . (p + T s'_i - b_i) = 0`` (each revolute joint keeps its leg in a
  plane).
* Leg ``i``: the slider sits at ``b_i + d_i u_i`` on a rail of unit direction ``u_i``; the rigid
  link of length ``L_i`` joins it to the spherical joint ``p + T s'_i``. The slider displacement
  ``d_i`` (metres along the rail) is the actuated joint.
* Working mode: of the two roots of ``|p + T s'_i - b_i - d_i u_i| = L_i`` the default mode
  ``"above"`` takes the one that puts the spherical joint further along the rail than the slider
  (``d_i = u.w - sqrt((u.w)^2 - |w|^2 + L^2)`` with ``w = p + T s'_i - b_i``); ``"below"`` takes
  the other.

Two speeds
----------
Array arguments go through vectorised numpy (analysis, workspace maps). Python floats go through
plain ``math`` code with an analytic Jacobian (the control cycle: one inverse and one seeded
forward per cycle), because numpy's per-call overhead would dominate scalar work.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import enum
import math
from typing import NamedTuple, Sequence

import numpy as np
import numpy.typing as npt

__all__ = [
    'ConvergenceError',
    'ForwardResult',
    'InverseBatch',
    'Leg',
    'LimitError',
    'Mechanism',
    'SINGULARITY_CONDITION_THRESHOLD',
    'Status',
    'WorkspaceError',
    'pm1',
    'pm2',
    'rotate',
    'rotation',
    'tilt_from_axis',
]

#: Condition number of the dimensionless slider Jacobian (see :meth:`Mechanism.condition_number`)
#: above which a pose counts as near-singular. At home PM I gives 1.41 and PM II 2.82 with the
#: default link length; 20 means a slider velocity error is amplified twenty-fold more in one
#: direction of (psi, theta, z) than in another, which the node reports as a WARN and a controller
#: should avoid.
SINGULARITY_CONDITION_THRESHOLD = 20.0

#: Default link length of the paper's mechanisms (metres). The paper gives none. With 0.2 m, the
#: paper's stroke [105, 195] mm and the home height, PM I reaches about +-30 degrees in each tilt
#: at the home height (see ``prs3-analyze workspace``); the link leans 13 degrees (PM I) / 27
#: degrees (PM II) at home, a comfortable spherical-joint angle.
DEFAULT_LEG_LENGTH_M = 0.2
#: The paper's slider stroke, Tables 2 and 4: [105, 195] mm.
PAPER_STROKE_M = (0.105, 0.195)
#: The paper's tilt range, Tables 2 and 4: [-60, 60] degrees.
PAPER_TILT_MAX_RAD = (math.radians(60.0), math.radians(60.0))


class LimitError(ValueError):
    """
    Base of the package's typed refusals: something would break a limit.

    :ivar limit: which limit (each subclass documents its names).
    :ivar leg: 1-based leg (or joint) number, or ``None`` when the limit is not a leg's.
    :ivar value: the offending value (SI units), ``None`` where it has none.
    :ivar bound: the bound it violated (SI units), ``None`` where it has none.
    """

    def __init__(
        self,
        message: str,
        *,
        limit: str,
        leg: int | None = None,
        value: float | None = None,
        bound: float | None = None,
    ) -> None:
        super().__init__(message)
        self.limit = limit
        self.leg = leg
        self.value = value
        self.bound = bound


class WorkspaceError(LimitError):
    """
    A pose the mechanism cannot take.

    ``limit`` is ``"non_finite"``, ``"tilt"``, ``"reach"``, ``"stroke"`` or ``"cone"``
    (``"xy_travel"`` for the five-axis machine).
    """


class ConvergenceError(RuntimeError):
    """
    An iterative solve that did not converge.

    :ivar reason: ``"max_iterations"`` (the cap was reached), ``"diverged"`` (an iterate left the
        region where the equations are defined, or became non-finite) or ``"singular"`` (zero
        Jacobian).
    :ivar iterations: Newton steps taken.
    :ivar residual: the last residual norm (metres, for sliders and for leg-plane constraints).
    """

    def __init__(self, message: str, *, reason: str, iterations: int, residual: float) -> None:
        super().__init__(message)
        self.reason = reason
        self.iterations = iterations
        self.residual = residual


class Status(enum.IntEnum):
    """Per-pose verdict of :meth:`Mechanism.inverse_batch`."""

    OK = 0
    NON_FINITE = 1
    TILT = 2
    REACH = 3
    STROKE = 4
    CONE = 5


class InverseBatch(NamedTuple):
    """
    Result of :meth:`Mechanism.inverse_batch`.

    ``d`` has shape ``(..., 3)`` (metres; NaN where the link cannot reach), ``status`` the
    broadcast shape of the inputs with a :class:`Status` code per pose (the first violated limit,
    in the order of the enum).
    """

    d: npt.NDArray[np.float64]
    status: npt.NDArray[np.int8]


class ForwardResult(NamedTuple):
    """
    Result of :meth:`Mechanism.forward_solve`.

    The pose (radians, metres), its parasitic motion, and the solver's bookkeeping (Newton steps
    taken, final max slider residual in metres). ``jacobian``: the slider Jacobian (rows, as
    :meth:`Mechanism.jacobian`) of the solver's last evaluation that computed one, at most one
    Newton step from the solution: what a singularity measure of the cycle needs, for free.
    """

    psi: float
    theta: float
    z: float
    x: float
    y: float
    phi: float
    iterations: int
    residual_m: float
    jacobian: tuple | None = None


def _vec3(name: str, value: Sequence[float]) -> tuple[float, float, float]:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f'{name} must be three finite numbers, got {value!r}')
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def _unit(name: str, value: Sequence[float]) -> tuple[float, float, float]:
    v = _vec3(name, value)
    norm = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if abs(norm - 1.0) > 1e-6:
        raise ValueError(f'{name} must be a unit vector, its norm is {norm:.9g}')
    return (v[0] / norm, v[1] / norm, v[2] / norm)


@dataclass(frozen=True)
class Leg:
    """
    One PRS leg.

    :param base: rail origin ``b`` in {O_B} (metres); the slider is at ``base + d * rail``.
    :param rail: unit rail direction ``u`` in {O_B}.
    :param normal: unit normal ``n`` of the leg plane in {O_B}, which is the revolute joint's axis;
        it must be perpendicular to the rail (the rail lies in the leg plane).
    :param attach: spherical-joint centre ``s'`` in the platform frame {O_m} (metres).
    :param length: link length ``L`` from the revolute joint on the slider to the spherical joint
        (metres).
    """

    base: tuple[float, float, float]
    rail: tuple[float, float, float]
    normal: tuple[float, float, float]
    attach: tuple[float, float, float]
    length: float

    def __post_init__(self) -> None:
        object.__setattr__(self, 'base', _vec3('base', self.base))
        object.__setattr__(self, 'rail', _unit('rail', self.rail))
        object.__setattr__(self, 'normal', _unit('normal', self.normal))
        object.__setattr__(self, 'attach', _vec3('attach', self.attach))
        length = float(self.length)
        if not (math.isfinite(length) and length > 0.0):
            raise ValueError(
                f'length must be a positive finite number of metres, got {self.length!r}'
            )
        object.__setattr__(self, 'length', length)
        u, n = self.rail, self.normal
        if abs(u[0] * n[0] + u[1] * n[1] + u[2] * n[2]) > 1e-9:
            raise ValueError(
                'normal must be perpendicular to rail: the rail lies in the leg plane'
            )


# Index of the closed form a Mechanism may use for its parasitic motion.
_CLOSED_FORMS = ('none', 'pm1', 'pm2')


@dataclass(frozen=True)
class Mechanism:
    """
    A general 3-PRS mechanism and its limits.

    :param legs: the three legs.
    :param stroke: slider stroke ``(min_m, max_m)`` along each rail.
    :param tilt_max: ``(psi_max, theta_max)`` in radians: a pose needs ``|psi| <= psi_max`` and
        ``|theta| <= theta_max``.
    :param cone_max: optional spherical-joint cone half-angle (radians): the largest angle between
        a link and the platform normal ``T e_z``. ``None`` disables the check.
    :param mode: working mode, ``"above"`` (default) or ``"below"``; see the module docstring.
    :param closed_form: ``"pm1"`` or ``"pm2"`` when the legs are the paper's arrangement (the
        factories set it); the closed form is then checked against the general solver at
        construction.
    :param closed_form_size: ``r`` (PM I) or ``e`` (PM II) in metres, used by the closed form.
    :param name: a label for reports.
    """

    legs: tuple[Leg, Leg, Leg]
    stroke: tuple[float, float] = PAPER_STROKE_M
    tilt_max: tuple[float, float] = PAPER_TILT_MAX_RAD
    cone_max: float | None = None
    mode: str = 'above'
    closed_form: str = 'none'
    closed_form_size: float = 0.0
    name: str = 'custom'
    # Flattened geometry for the scalar path, derived in __post_init__.
    _flat: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        legs = tuple(self.legs)
        if len(legs) != 3 or not all(isinstance(leg, Leg) for leg in legs):
            raise ValueError('a 3-PRS mechanism needs exactly three Leg objects')
        object.__setattr__(self, 'legs', legs)
        lo, hi = (float(v) for v in self.stroke)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f'stroke must be (min_m, max_m) with min < max, got {self.stroke!r}')
        object.__setattr__(self, 'stroke', (lo, hi))
        tp, tt = (float(v) for v in self.tilt_max)
        if not (0.0 < tp < math.pi / 2 and 0.0 < tt < math.pi / 2):
            raise ValueError(f'tilt_max must lie in (0, pi/2) rad, got {self.tilt_max!r}')
        object.__setattr__(self, 'tilt_max', (tp, tt))
        if self.cone_max is not None:
            cone = float(self.cone_max)
            if not (0.0 < cone <= math.pi):
                raise ValueError(f'cone_max must lie in (0, pi] rad, got {self.cone_max!r}')
            object.__setattr__(self, 'cone_max', cone)
        if self.mode not in ('above', 'below'):
            raise ValueError(f"mode must be 'above' or 'below', got {self.mode!r}")
        if self.closed_form not in _CLOSED_FORMS:
            raise ValueError(
                f'closed_form must be one of {_CLOSED_FORMS}, got {self.closed_form!r}'
            )
        object.__setattr__(
            self,
            '_flat',
            tuple(leg.base + leg.rail + leg.normal + leg.attach + (leg.length,) for leg in legs),
        )
        if self.closed_form != 'none':
            # The closed form is only valid for the paper's arrangement: prove it on a test pose.
            for psi, theta in ((0.31, -0.27), (-0.5, 0.4)):
                got = self._parasitic_closed(psi, theta)
                ref = self._parasitic_newton(psi, theta, 0.0)
                if max(abs(a - b) for a, b in zip(got, ref)) > 1e-9:
                    raise ValueError(
                        f'closed_form={self.closed_form!r} does not match these legs '
                        f'(closed form {got}, constraint solve {ref})'
                    )

    # ------------------------------------------------------------------ parasitic motion
    def parasitic(self, psi, theta, z=0.0):
        """
        Parasitic motion ``(x, y, phi)`` (metres, metres, radians) at tilt ``(psi, theta)``.

        ``z`` matters only when a leg plane is not vertical. Floats in, floats out; arrays
        broadcast (numpy) and give arrays of the broadcast shape. Raises :class:`ConvergenceError`
        (scalar path) when the general solver fails; the array path puts NaN there instead.
        """
        if np.ndim(psi) == 0 and np.ndim(theta) == 0 and np.ndim(z) == 0:
            return self.parasitic_scalar(float(psi), float(theta), float(z))
        if self.closed_form == 'pm1':
            return _pm1_parasitic_array(
                np.asarray(psi, float), np.asarray(theta, float), self.closed_form_size
            )
        if self.closed_form == 'pm2':
            psi_a, theta_a = np.asarray(psi, float), np.asarray(theta, float)
            x = np.sin(psi_a) * np.sin(theta_a)
            x *= -self.closed_form_size
            return x, np.zeros_like(x), np.zeros_like(x)
        return self._parasitic_newton_array(psi, theta, z)

    def parasitic_scalar(
        self, psi: float, theta: float, z: float = 0.0
    ) -> tuple[float, float, float]:
        """Compute :meth:`parasitic` for floats without the array dispatch (control-cycle path)."""
        if self.closed_form != 'none':
            return self._parasitic_closed(psi, theta)
        return self._parasitic_newton(psi, theta, z)

    def _parasitic_closed(self, psi: float, theta: float) -> tuple[float, float, float]:
        sp, cp, st, ct = math.sin(psi), math.cos(psi), math.sin(theta), math.cos(theta)
        if self.closed_form == 'pm2':
            return (-self.closed_form_size * sp * st, 0.0, 0.0)
        r = self.closed_form_size
        num = sp * st
        den = cp + ct
        h = math.hypot(num, den)
        return (
            -r * num * cp / h,
            0.5 * r * (cp * cp - ct * ct - num * num) / h,
            math.atan2(num, den),
        )

    def _parasitic_newton(
        self, psi: float, theta: float, z: float, *, tol: float = 1e-14, max_iterations: int = 50
    ) -> tuple[float, float, float]:
        """Solve the three leg-plane constraints for (x, y, phi) by Newton's method (math only)."""
        rows = self._plane_terms(math.sin(psi), math.cos(psi), math.sin(theta), math.cos(theta), z)
        x = y = phi = 0.0
        for it in range(max_iterations + 1):
            c, s = math.cos(phi), math.sin(phi)
            res = [nx * x + ny * y + a * c + b * s + k for nx, ny, a, b, k in rows]
            err = max(abs(v) for v in res)
            if err <= tol:
                return (x, y, phi)
            if it == max_iterations or not math.isfinite(err):
                break
            jac = [(nx, ny, b * c - a * s) for nx, ny, a, b, _ in rows]
            step = _solve3(jac, res)
            if step is None:
                raise ConvergenceError(
                    'parasitic solve: singular leg-plane Jacobian',
                    reason='singular',
                    iterations=it,
                    residual=err,
                )
            x -= step[0]
            y -= step[1]
            phi -= step[2]
        raise ConvergenceError(
            f'parasitic solve did not converge at psi={psi:.6g} rad, theta={theta:.6g} rad '
            f'(residual {err:.3g} m)',
            reason='max_iterations' if math.isfinite(err) else 'diverged',
            iterations=max_iterations,
            residual=err,
        )

    def _plane_terms(self, sp, cp, st, ct, z) -> list[tuple]:
        """
        Return per leg ``(n_x, n_y, alpha, beta, k)`` of the leg-plane residual.

        The residual is ``n_x x + n_y y + alpha cos(phi) + beta sin(phi) + k``, built from the
        sines and cosines of psi and theta; floats give floats, arrays give arrays (the scalar and
        the batch solver share it).
        """
        rows = []
        for bx, by, bz, _, _, _, nx, ny, nz, sx, sy, sz, _ in self._flat:
            # m = (Ry(theta) Rx(psi))^T n
            mx = ct * nx - st * nz
            my = st * sp * nx + cp * ny + ct * sp * nz
            mz = st * cp * nx - sp * ny + ct * cp * nz
            rows.append(
                (
                    nx,
                    ny,
                    mx * sx + my * sy,
                    my * sx - mx * sy,
                    mz * sz + nz * z - (nx * bx + ny * by + nz * bz),
                )
            )
        return rows

    def _parasitic_newton_array(
        self, psi, theta, z, *, tol: float = 1e-14, max_iterations: int = 50
    ):
        psi, theta, z = np.broadcast_arrays(
            np.asarray(psi, float), np.asarray(theta, float), np.asarray(z, float)
        )
        rows = self._plane_terms(np.sin(psi), np.cos(psi), np.sin(theta), np.cos(theta), z)
        nxs, nys, alphas, betas, ks = (list(col) for col in zip(*rows))
        x = np.zeros(psi.shape)
        y = np.zeros(psi.shape)
        phi = np.zeros(psi.shape)
        for _ in range(max_iterations):
            c, s = np.cos(phi), np.sin(phi)
            res = [
                nxs[i] * x + nys[i] * y + alphas[i] * c + betas[i] * s + ks[i] for i in range(3)
            ]
            if max(float(np.max(np.abs(r), initial=0.0)) for r in res) <= tol:
                break
            col = [betas[i] * c - alphas[i] * s for i in range(3)]
            dx, dy, dphi = _solve3_array(nxs, nys, col, res)
            x, y, phi = x - dx, y - dy, phi - dphi
        else:
            c, s = np.cos(phi), np.sin(phi)
            bad = np.zeros(psi.shape, bool)
            for i in range(3):
                bad |= ~(
                    np.abs(nxs[i] * x + nys[i] * y + alphas[i] * c + betas[i] * s + ks[i]) <= 1e-10
                )
            x, y, phi = (
                np.where(bad, np.nan, x),
                np.where(bad, np.nan, y),
                np.where(bad, np.nan, phi),
            )
        return x, y, phi

    # ------------------------------------------------------------------ pose
    def pose(self, psi: float, theta: float, z: float) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the full platform pose at tilt ``(psi, theta)`` and height ``z``.

        Position ``(3,)`` of O_m in {O_B} (metres) and rotation ``(3, 3)``
        ``T = Ry(theta) Rx(psi) Rz(phi)`` mapping platform to base coordinates.
        """
        x, y, phi = self.parasitic(float(psi), float(theta), float(z))
        return np.array([x, y, float(z)]), rotation(float(psi), float(theta), phi)

    # ------------------------------------------------------------------ inverse kinematics
    def inverse(self, psi: float, theta: float, z: float) -> np.ndarray:
        """
        Slider displacements ``d`` (3,) in metres along the rails for the pose ``(psi, theta, z)``.

        Raises :class:`WorkspaceError` naming the leg and the limit: non-finite input, tilt beyond
        ``tilt_max``, a link that cannot reach, a slider outside ``stroke``, a spherical joint
        beyond ``cone_max``.
        """
        return np.array(self.inverse_tuple(psi, theta, z))

    def inverse_tuple(self, psi: float, theta: float, z: float) -> tuple[float, float, float]:
        """:meth:`inverse` returning a plain tuple (the cheapest form for a control loop)."""
        psi, theta, z = float(psi), float(theta), float(z)
        if not (math.isfinite(psi) and math.isfinite(theta) and math.isfinite(z)):
            raise WorkspaceError(
                f'non-finite pose psi={psi} theta={theta} z={z}', limit='non_finite'
            )
        pmax, tmax = self.tilt_max
        if abs(psi) > pmax:
            raise WorkspaceError(
                f'tilt psi {psi:.6g} rad beyond limit {pmax:.6g} rad',
                limit='tilt',
                value=psi,
                bound=pmax,
            )
        if abs(theta) > tmax:
            raise WorkspaceError(
                f'tilt theta {theta:.6g} rad beyond limit {tmax:.6g} rad',
                limit='tilt',
                value=theta,
                bound=tmax,
            )
        d, _ = self._kinematics(psi, theta, z, jacobian=False, check=True)
        return d

    def _kinematics(self, psi: float, theta: float, z: float, *, jacobian: bool, check: bool):
        """Scalar core: sliders (and optionally the Jacobian rows) at a pose, in plain math."""
        sp, cp, st, ct = math.sin(psi), math.cos(psi), math.sin(theta), math.cos(theta)
        x, y, phi = self.parasitic_scalar(psi, theta, z)
        sf, cf = math.sin(phi), math.cos(phi)
        t11 = ct * cf + st * sp * sf
        t12 = -ct * sf + st * sp * cf
        t13 = st * cp
        t21 = cp * sf
        t22 = cp * cf
        t23 = -sp
        t31 = -st * cf + ct * sp * sf
        t32 = st * sf + ct * sp * cf
        t33 = ct * cp
        lo, hi = self.stroke
        above = self.mode == 'above'
        d = []
        legs = []
        for i, (bx, by, bz, ux, uy, uz, nx, ny, nz, sx, sy, sz, length) in enumerate(self._flat):
            rx = t11 * sx + t12 * sy + t13 * sz
            ry = t21 * sx + t22 * sy + t23 * sz
            rz = t31 * sx + t32 * sy + t33 * sz
            wx, wy, wz = x + rx - bx, y + ry - by, z + rz - bz
            uw = ux * wx + uy * wy + uz * wz
            disc = uw * uw - (wx * wx + wy * wy + wz * wz) + length * length
            if not disc >= 0.0:
                if check:
                    gap = math.sqrt(wx * wx + wy * wy + wz * wz - uw * uw) - length
                    raise WorkspaceError(
                        f'leg {i + 1} link cannot reach: spherical joint {gap:.6g} m beyond '
                        f'link length {length:.6g} m from the rail',
                        limit='reach',
                        leg=i + 1,
                        value=gap + length,
                        bound=length,
                    )
                raise ConvergenceError(
                    f'leg {i + 1} link cannot reach',
                    reason='diverged',
                    iterations=0,
                    residual=math.inf,
                )
            root = math.sqrt(disc)
            di = uw - root if above else uw + root
            if check:
                if di < lo:
                    raise WorkspaceError(
                        f'leg {i + 1} slider {di:.6g} m below stroke min {lo:.6g} m',
                        limit='stroke',
                        leg=i + 1,
                        value=di,
                        bound=lo,
                    )
                if di > hi:
                    raise WorkspaceError(
                        f'leg {i + 1} slider {di:.6g} m above stroke max {hi:.6g} m',
                        limit='stroke',
                        leg=i + 1,
                        value=di,
                        bound=hi,
                    )
                if self.cone_max is not None:
                    ang = math.acos(
                        max(
                            -1.0,
                            min(
                                1.0,
                                (
                                    (wx - di * ux) * t13
                                    + (wy - di * uy) * t23
                                    + (wz - di * uz) * t33
                                )
                                / length,
                            ),
                        )
                    )
                    if ang > self.cone_max:
                        raise WorkspaceError(
                            f'leg {i + 1} spherical joint at {ang:.6g} rad beyond cone '
                            f'{self.cone_max:.6g} rad',
                            limit='cone',
                            leg=i + 1,
                            value=ang,
                            bound=self.cone_max,
                        )
            d.append(di)
            legs.append(
                (rx, ry, rz, wx - di * ux, wy - di * uy, wz - di * uz, ux, uy, uz, nx, ny, nz)
            )
        if not jacobian:
            return (d[0], d[1], d[2]), (x, y, phi)
        # Angular velocity directions of psi, theta, phi in {O_B}: d(T s')/dq = w_q x (T s').
        # w_psi = (cos theta, 0, -sin theta): its y component is zero, so only x and z appear
        wpx, wpz = ct, -st
        w_phi = (t13, t23, t33)
        a_rows, b_rows, g_rows = [], [], []
        for rx, ry, rz, qx, qy, qz, ux, uy, uz, nx, ny, nz in legs:
            # r x n  and  r x rho give the plane and slider sensitivities to each rotation.
            cnx, cny, cnz = ry * nz - rz * ny, rz * nx - rx * nz, rx * ny - ry * nx
            cqx, cqy, cqz = ry * qz - rz * qy, rz * qx - rx * qz, rx * qy - ry * qx
            inv_qu = 1.0 / (qx * ux + qy * uy + qz * uz)
            a_rows.append((nx, ny, cnx * w_phi[0] + cny * w_phi[1] + cnz * w_phi[2]))
            b_rows.append((cnx * wpx + cnz * wpz, cny, nz))
            g_rows.append(
                (
                    qx * inv_qu,
                    qy * inv_qu,
                    qz * inv_qu,
                    (cqx * wpx + cqz * wpz) * inv_qu,
                    cqy * inv_qu,
                    (cqx * w_phi[0] + cqy * w_phi[1] + cqz * w_phi[2]) * inv_qu,
                )
            )
        # Parasitic rates: A [x', y', phi'] = -B [psi', theta', z'].
        cols = []
        for k in range(3):
            sol = _solve3(a_rows, [-row[k] for row in b_rows])
            if sol is None:
                raise ConvergenceError(
                    'constraint singularity: leg-plane Jacobian is singular',
                    reason='singular',
                    iterations=0,
                    residual=0.0,
                )
            cols.append(sol)
        jac = []
        for gx, gy, gz, gpsi, gtheta, gphi in g_rows:
            row = []
            for k in range(3):
                dx, dy, dphi = cols[k]
                val = gx * dx + gy * dy + gphi * dphi
                if k == 0:
                    val += gpsi
                elif k == 1:
                    val += gtheta
                else:
                    val += gz
                row.append(val)
            jac.append(tuple(row))
        return (d[0], d[1], d[2]), (x, y, phi), jac

    def inverse_batch(self, psi, theta, z) -> InverseBatch:
        """
        Vectorised inverse kinematics that marks, instead of raising, the poses it cannot reach.

        Arguments broadcast; returns :class:`InverseBatch` with ``d`` of shape ``(..., 3)`` and a
        :class:`Status` code per pose.
        """
        psi, theta, z = np.broadcast_arrays(
            np.asarray(psi, float), np.asarray(theta, float), np.asarray(z, float)
        )
        shape = psi.shape
        status = np.zeros(shape, np.int8)
        finite = np.isfinite(psi) & np.isfinite(theta) & np.isfinite(z)
        status[~finite] = Status.NON_FINITE
        tilt = finite & ((np.abs(psi) > self.tilt_max[0]) | (np.abs(theta) > self.tilt_max[1]))
        status[tilt] = Status.TILT
        x, y, phi = self.parasitic(psi, theta, z)
        x, y, phi = (
            np.broadcast_to(x, shape),
            np.broadcast_to(y, shape),
            np.broadcast_to(phi, shape),
        )
        t = rotation(psi, theta, phi)
        d = np.empty(shape + (3,))
        lo, hi = self.stroke
        sign = -1.0 if self.mode == 'above' else 1.0
        position = np.stack([x, y, z], axis=-1)
        ws = []  # each leg's vector from rail origin to spherical joint, for the cone check below
        for i, leg in enumerate(self.legs):
            w = position + t @ np.asarray(leg.attach) - np.asarray(leg.base)
            ws.append(w)
            u = np.asarray(leg.rail)
            uw = w @ u
            disc = uw * uw - np.einsum('...k,...k->...', w, w) + leg.length**2
            with np.errstate(invalid='ignore'):
                di = uw + sign * np.sqrt(disc)
            d[..., i] = di
            free = status == Status.OK
            status[free & ~(disc >= 0.0)] = Status.REACH
        free = status == Status.OK
        with np.errstate(invalid='ignore'):
            out = np.any((d < lo) | (d > hi), axis=-1)
        status[free & out] = Status.STROKE
        if self.cone_max is not None:
            normal = t[..., :, 2]
            for i, leg in enumerate(self.legs):
                rho = ws[i] - d[..., i, None] * np.asarray(leg.rail)
                with np.errstate(invalid='ignore'):
                    ang = np.arccos(
                        np.clip(np.einsum('...k,...k->...', rho, normal) / leg.length, -1, 1)
                    )
                free = status == Status.OK
                status[free & (ang > self.cone_max)] = Status.CONE
        return InverseBatch(d, status)

    # ------------------------------------------------------------------ Jacobian and singularity
    def jacobian(self, psi: float, theta: float, z: float) -> np.ndarray:
        """
        Return the analytic Jacobian ``J`` (3, 3): ``d' = J @ (psi', theta', z')``.

        Units m/rad and m/m; it includes the parasitic motion's dependence on the tilt. Limits are
        not checked.
        """
        _, _, jac = self._kinematics(
            float(psi), float(theta), float(z), jacobian=True, check=False
        )
        return np.array(jac)

    @property
    def characteristic_length(self) -> float:
        """
        Mean distance of the spherical joints from O_m (metres).

        The lever that makes the angular columns of the Jacobian dimensionless in
        :meth:`condition_number`.
        """
        cached = self.__dict__.get('_characteristic_length')
        if cached is None:
            cached = float(np.mean([np.linalg.norm(leg.attach) for leg in self.legs]))
            object.__setattr__(self, '_characteristic_length', cached)
        return cached

    def condition_number(self, psi: float, theta: float, z: float) -> float:
        """
        Return the singularity measure at a pose.

        The 2-norm condition number of ``J`` with its angular columns divided by
        :attr:`characteristic_length`. 1 is isotropic; it grows without bound at a singularity
        (``inf`` there). Compare with :data:`SINGULARITY_CONDITION_THRESHOLD`.
        """
        try:
            jac = self.jacobian(psi, theta, z)
        except ConvergenceError:
            return math.inf
        return self.condition_of(jac)

    def condition_of(self, jacobian) -> float:
        """
        Return :meth:`condition_number` for a Jacobian already at hand (rows or an array).

        In plain floats (a /diagnostics budget): the eigenvalues of the symmetric ``J^T J`` in
        closed form (the trigonometric solution of its characteristic cubic), their square roots
        being the singular values. It loses about ``eps * cond^2`` relative, so above a condition
        number of 100 (1e-12 lost there) the SVD decides.
        """
        k = 1.0 / self.characteristic_length
        (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = (
            (float(r[0]) * k, float(r[1]) * k, float(r[2])) for r in jacobian
        )
        # m = J^T J, symmetric
        m00 = a0 * a0 + b0 * b0 + c0 * c0
        m11 = a1 * a1 + b1 * b1 + c1 * c1
        m22 = a2 * a2 + b2 * b2 + c2 * c2
        m01 = a0 * a1 + b0 * b1 + c0 * c1
        m02 = a0 * a2 + b0 * b2 + c0 * c2
        m12 = a1 * a2 + b1 * b2 + c1 * c2
        q = (m00 + m11 + m22) / 3.0
        d0, d1, d2 = m00 - q, m11 - q, m22 - q
        p2 = d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * (m01 * m01 + m02 * m02 + m12 * m12)
        if p2 <= 0.0:  # a multiple of the identity: isotropic
            return 1.0 if q > 0.0 else math.inf
        p = math.sqrt(p2 / 6.0)
        # det((m - q I) / p) / 2, clamped into the arccos domain against rounding
        det = (
            d0 * (d1 * d2 - m12 * m12)
            - m01 * (m01 * d2 - m12 * m02)
            + m02 * (m01 * m12 - d1 * m02)
        )
        r = max(-1.0, min(1.0, det / (2.0 * p * p * p)))
        phi = math.acos(r) / 3.0
        largest = q + 2.0 * p * math.cos(phi)
        smallest = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
        if smallest > 0.0 and largest < 1e4 * smallest:
            return math.sqrt(largest / smallest)
        jac = np.array(jacobian, dtype=float)
        jac[:, :2] *= k
        sv = np.linalg.svd(jac, compute_uv=False)
        return math.inf if sv[-1] == 0.0 else float(sv[0] / sv[-1])

    # ------------------------------------------------------------------ forward kinematics
    def forward(
        self,
        d: Sequence[float],
        guess: Sequence[float] | None = None,
        *,
        tol_m: float = 1e-12,
        max_iterations: int = 20,
    ) -> tuple[float, float, float]:
        """
        Forward kinematics: the pose ``(psi, theta, z)`` at slider displacements ``d`` (metres).

        Newton iteration on the three slider equations with the analytic Jacobian, seeded from
        ``guess`` ``(psi, theta, z)`` (the previous solution in a control loop; default
        :attr:`home`). Converged when every slider residual is ``<= tol_m``. Raises
        :class:`ConvergenceError` when it does not converge within ``max_iterations`` steps or
        diverges, :class:`WorkspaceError` for non-finite ``d``.
        """
        res = self.forward_solve(d, guess, tol_m=tol_m, max_iterations=max_iterations)
        return (res.psi, res.theta, res.z)

    def forward_solve(
        self,
        d: Sequence[float],
        guess: Sequence[float] | None = None,
        *,
        tol_m: float = 1e-12,
        max_iterations: int = 20,
    ) -> ForwardResult:
        """:meth:`forward` with the parasitic motion and the solver's bookkeeping."""
        d0, d1, d2 = (float(v) for v in d)
        if not (math.isfinite(d0) and math.isfinite(d1) and math.isfinite(d2)):
            raise WorkspaceError(f'non-finite slider positions {(d0, d1, d2)}', limit='non_finite')
        if guess is None:
            psi, theta, z = 0.0, 0.0, self.home_z
        else:
            psi, theta, z = (float(v) for v in guess)
        err = math.inf
        jac = None
        # The first evaluation comes with the Jacobian (a seeded control-cycle solve almost always
        # takes one step); later ones without it, as Newton's quadratic convergence makes them
        # the converged one. One step then costs one evaluation with the Jacobian, one without.
        with_jacobian = True
        for it in range(max_iterations + 1):
            if not (
                math.isfinite(psi)
                and math.isfinite(theta)
                and math.isfinite(z)
                and abs(psi) < 1.5
                and abs(theta) < 1.5
            ):
                raise ConvergenceError(
                    f'forward kinematics diverged after {it} iterations for d={(d0, d1, d2)} '
                    '(iterate left the workspace)',
                    reason='diverged',
                    iterations=it,
                    residual=err,
                )
            try:
                kin = self._kinematics(psi, theta, z, jacobian=with_jacobian, check=False)
                (e0, e1, e2), par = kin[0], kin[1]
                if with_jacobian:
                    jac = kin[2]
                f0, f1, f2 = e0 - d0, e1 - d1, e2 - d2
                err = max(abs(f0), abs(f1), abs(f2))
                if err <= tol_m:
                    return ForwardResult(psi, theta, z, par[0], par[1], par[2], it, err, jac)
                if it == max_iterations:
                    break
                if not with_jacobian:
                    jac = self._kinematics(psi, theta, z, jacobian=True, check=False)[2]
                with_jacobian = False
            except ConvergenceError as exc:
                raise ConvergenceError(
                    f'forward kinematics diverged after {it} iterations for '
                    f'd={(d0, d1, d2)} ({exc})',
                    reason='diverged' if exc.reason != 'singular' else 'singular',
                    iterations=it,
                    residual=err,
                ) from None
            step = _solve3(jac, (f0, f1, f2))
            if step is None:
                raise ConvergenceError(
                    f'forward kinematics: singular Jacobian at iteration {it}',
                    reason='singular',
                    iterations=it,
                    residual=err,
                )
            psi -= step[0]
            theta -= step[1]
            z -= step[2]
        raise ConvergenceError(
            f'forward kinematics did not converge in {max_iterations} iterations '
            f'(residual {err:.3g} m)',
            reason='max_iterations',
            iterations=max_iterations,
            residual=err,
        )

    # ------------------------------------------------------------------ home
    @property
    def home_z(self) -> float:
        """Height at zero tilt that centres the sliders' span in the stroke (metres)."""
        cached = self.__dict__.get('_home_z')
        if cached is None:
            cached = self._compute_home_z()
            object.__setattr__(self, '_home_z', cached)
        return cached

    def _compute_home_z(self) -> float:
        mid = 0.5 * (self.stroke[0] + self.stroke[1])
        # d_i(z) is smooth and monotonic near home; Newton on the mid-span with a finite secant.
        # A joint is at most a link length from its slider (at mid-stroke at home: no higher than
        # mid for bases in the base plane): the home lies below mid + L when the joints are above
        # the sliders, above mid - L when below. Where the links cannot reach the first guess
        # (tilted rails), step inwards.
        sign = 1.0 if self.mode == 'above' else -1.0
        start = mid + sign * max(leg.length for leg in self.legs)
        z = start
        for k in range(60):
            try:
                d, _ = self._kinematics(0.0, 0.0, z, jacobian=False, check=False)
            except ConvergenceError:
                z = start - sign * 0.01 * (k + 1)
                continue
            f = 0.5 * (max(d) + min(d)) - mid
            if abs(f) < 1e-15:
                break
            h = 1e-7
            d2, _ = self._kinematics(0.0, 0.0, z + h, jacobian=False, check=False)
            slope = (0.5 * (max(d2) + min(d2)) - mid - f) / h
            z -= f / slope
        return z

    @property
    def home(self) -> tuple[float, float, float]:
        """Home pose ``(psi, theta, z) = (0, 0, home_z)``."""
        return (0.0, 0.0, self.home_z)


def tilt_from_axis(axis: Sequence[float]) -> tuple[float, float]:
    """
    Return the tilt ``(psi, theta)`` of a tool axis.

    The axis is ``T e_z = (sin(theta) cos(psi), -sin(psi), cos(theta) cos(psi))``, of any positive
    length; it must point above the base plane.
    """
    ax, ay, az = (float(v) for v in axis)
    norm = math.sqrt(ax * ax + ay * ay + az * az)
    if not (math.isfinite(norm) and norm > 0.0):
        raise WorkspaceError(
            f'tool axis {tuple(axis)} is not a usable direction', limit='non_finite'
        )
    ax, ay, az = ax / norm, ay / norm, az / norm
    if az <= 0.0:
        raise WorkspaceError(
            f'tool axis ({ax:.3g}, {ay:.3g}, {az:.3g}) points at or below the base plane',
            limit='tilt',
        )
    return math.atan2(-ay, math.hypot(ax, az)), math.atan2(ax, az)


def rotate(psi: float, theta: float, phi: float, v: Sequence[float]) -> tuple[float, float, float]:
    """``Ry(theta) Rx(psi) Rz(phi) @ v`` for one vector, in plain math (the control-cycle path)."""
    sp, cp, st, ct = math.sin(psi), math.cos(psi), math.sin(theta), math.cos(theta)
    sf, cf = math.sin(phi), math.cos(phi)
    vx, vy, vz = v
    # Rz(phi) v, then Rx(psi), then Ry(theta)
    ax, ay = cf * vx - sf * vy, sf * vx + cf * vy
    by, bz = cp * ay - sp * vz, sp * ay + cp * vz
    return (ct * ax + st * bz, by, -st * ax + ct * bz)


def rotation(psi, theta, phi):
    """``T = Ry(theta) @ Rx(psi) @ Rz(phi)``; scalars give (3, 3), arrays give (..., 3, 3)."""
    psi, theta, phi = np.broadcast_arrays(
        np.asarray(psi, float), np.asarray(theta, float), np.asarray(phi, float)
    )
    sp, cp, st, ct, sf, cf = (
        np.sin(psi),
        np.cos(psi),
        np.sin(theta),
        np.cos(theta),
        np.sin(phi),
        np.cos(phi),
    )
    t = np.empty(psi.shape + (3, 3))
    t[..., 0, 0] = ct * cf + st * sp * sf
    t[..., 0, 1] = -ct * sf + st * sp * cf
    t[..., 0, 2] = st * cp
    t[..., 1, 0] = cp * sf
    t[..., 1, 1] = cp * cf
    t[..., 1, 2] = -sp
    t[..., 2, 0] = -st * cf + ct * sp * sf
    t[..., 2, 1] = st * sf + ct * sp * cf
    t[..., 2, 2] = ct * cp
    return t


def _pm1_parasitic_array(psi: np.ndarray, theta: np.ndarray, r: float):
    """
    PM I closed form on arrays, each sine and cosine computed once.

    With ``N = sin(psi) sin(theta)``, ``D = cos(psi) + cos(theta)``, ``h = hypot(N, D)``:
    ``tan(phi) = N / D``, ``x = -r N cos(psi) / h``, ``y = r (cos^2 psi - cos^2 theta - N^2) / (2
    h)``.
    """
    sp, cp = np.sin(psi), np.cos(psi)
    st, ct = np.sin(theta), np.cos(theta)
    num = sp * st
    den = cp + ct
    h = np.hypot(num, den)
    phi = np.arctan2(num, den)
    x = num * cp
    x /= h
    x *= -r
    y = cp * cp - ct * ct
    y -= num * num
    y /= h
    y *= 0.5 * r
    return x, y, phi


def _solve3(a, b):
    """Solve the 3x3 system ``a @ s = b`` by Cramer's rule (plain floats); None when singular."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    b0, b1, b2 = b
    c0 = a11 * a22 - a12 * a21
    c1 = a12 * a20 - a10 * a22
    c2 = a10 * a21 - a11 * a20
    det = a00 * c0 + a01 * c1 + a02 * c2
    if det == 0.0 or not math.isfinite(det):
        return None
    inv = 1.0 / det
    s0 = (b0 * c0 + a01 * (a12 * b2 - b1 * a22) + a02 * (b1 * a21 - a11 * b2)) * inv
    s1 = (a00 * (b1 * a22 - a12 * b2) + b0 * c1 + a02 * (a10 * b2 - b1 * a20)) * inv
    s2 = (a00 * (a11 * b2 - b1 * a21) + a01 * (b1 * a20 - a10 * b2) + b0 * c2) * inv
    return (s0, s1, s2)


def _solve3_array(col0, col1, col2, rhs):
    """Cramer's rule on arrays: rows ``i`` of the matrix are ``(col0[i], col1[i], col2[i])``."""
    a00, a10, a20 = col0
    a01, a11, a21 = col1
    a02, a12, a22 = col2
    b0, b1, b2 = rhs
    c0 = a11 * a22 - a12 * a21
    c1 = a12 * a20 - a10 * a22
    c2 = a10 * a21 - a11 * a20
    det = a00 * c0 + a01 * c1 + a02 * c2
    with np.errstate(divide='ignore', invalid='ignore'):
        inv = 1.0 / det
        s0 = (b0 * c0 + a01 * (a12 * b2 - b1 * a22) + a02 * (b1 * a21 - a11 * b2)) * inv
        s1 = (a00 * (b1 * a22 - a12 * b2) + b0 * c1 + a02 * (a10 * b2 - b1 * a20)) * inv
        s2 = (a00 * (a11 * b2 - b1 * a21) + a01 * (b1 * a20 - a10 * b2) + b0 * c2) * inv
    return s0, s1, s2


# ---------------------------------------------------------------------- the paper's mechanisms
def pm1(
    R: float = 0.125,
    r: float = 0.080,
    leg_length: float = DEFAULT_LEG_LENGTH_M,
    *,
    stroke: tuple[float, float] = PAPER_STROKE_M,
    tilt_max: tuple[float, float] = PAPER_TILT_MAX_RAD,
    cone_max: float | None = None,
    mode: str = 'above',
) -> Mechanism:
    """
    Build the paper's 3-PRS PM I.

    Equilateral base (circumradius ``R``) and platform (``r``), vertical rails, each leg in the
    radial plane through its B_i (metres; defaults from the paper's Table 2).

    Frames as in the paper: Y from O_B to B3, X parallel to B1B2 (from B1 to B2), Z up; B1, B2, B3
    at 210, 330 and 90 degrees; S_i at the same angles on the platform.
    """
    legs = []
    for deg in (210.0, 330.0, 90.0):
        a = math.radians(deg)
        c, s = math.cos(a), math.sin(a)
        legs.append(
            Leg(
                base=(R * c, R * s, 0.0),
                rail=(0.0, 0.0, 1.0),
                normal=(-s, c, 0.0),
                attach=(r * c, r * s, 0.0),
                length=leg_length,
            )
        )
    return Mechanism(
        legs=tuple(legs),
        stroke=stroke,
        tilt_max=tilt_max,
        cone_max=cone_max,
        mode=mode,
        closed_form='pm1',
        closed_form_size=r,
        name='pm1',
    )


def pm2(
    a: float = 0.125,
    b: float = 0.150,
    c: float = 0.080,
    e: float = 0.060,
    leg_length: float = DEFAULT_LEG_LENGTH_M,
    *,
    stroke: tuple[float, float] = PAPER_STROKE_M,
    tilt_max: tuple[float, float] = PAPER_TILT_MAX_RAD,
    cone_max: float | None = None,
    mode: str = 'above',
) -> Mechanism:
    """
    Build the paper's 3-PRS PM II.

    B1, B2 = (-a, 0, 0), (a, 0, 0), B3 = (0, b, 0); S1, S2 = (-c, 0, 0), (c, 0, 0), S3 = (0, e, 0)
    in the platform frame; legs 1 and 2 in the XZ plane, leg 3 in the YZ plane; vertical rails
    (metres; defaults from the paper's Table 4).

    Parasitic motion: ``x = -e sin(psi) sin(theta)``, ``y = 0``, ``phi = 0``.
    """
    legs = (
        Leg(
            base=(-a, 0.0, 0.0),
            rail=(0.0, 0.0, 1.0),
            normal=(0.0, 1.0, 0.0),
            attach=(-c, 0.0, 0.0),
            length=leg_length,
        ),
        Leg(
            base=(a, 0.0, 0.0),
            rail=(0.0, 0.0, 1.0),
            normal=(0.0, 1.0, 0.0),
            attach=(c, 0.0, 0.0),
            length=leg_length,
        ),
        Leg(
            base=(0.0, b, 0.0),
            rail=(0.0, 0.0, 1.0),
            normal=(1.0, 0.0, 0.0),
            attach=(0.0, e, 0.0),
            length=leg_length,
        ),
    )
    return Mechanism(
        legs=legs,
        stroke=stroke,
        tilt_max=tilt_max,
        cone_max=cone_max,
        mode=mode,
        closed_form='pm2',
        closed_form_size=e,
        name='pm2',
    )
