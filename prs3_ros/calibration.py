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
Kinematic calibration of a 3-PRS head: the as-built geometry from measured poses (ROS-free).

The model is :class:`~prs3_ros.kinematics.Mechanism`'s: leg ``i`` has a rail origin ``b``, a unit
rail ``u``, a leg-plane normal ``n`` (the revolute axis, ``n . u = 0``), a spherical joint ``s'``
in the platform frame and a link length ``L``; the slider sits at ``b + (d + zero) u``, where ``d``
is what the encoder reads. Each leg contributes ten parameters, all changes from the nominal leg,
in the leg's own nominal frame ``(u, n, w = u x n)``:

========== ===================================================================================
zero_m     slider zero offset (true position = reading + zero)
base_n_m   rail origin moved along ``n`` (out of the leg plane)
base_w_m   rail origin moved along ``w`` (in the leg plane, across the rail)
twist_rad  rotation of the leg frame about ``u``: turns the leg plane about its rail
tilt_n_rad rotation about ``n``: tilts the rail inside the leg plane
tilt_w_rad rotation about ``w``: tilts the rail out of the leg plane
attach_*_m spherical joint moved in the platform frame (x, y, z)
length_m   link length change
========== ===================================================================================

Gauge (what is fixed rather than fitted): the base frame and the platform frame are the frames the
measurements are given in, so nothing of the head is free to choose there. The rail origin's move
*along* its rail is the slider zero offset by another name; it is fixed (not a parameter), and the
offset carries it. With tip-only samples the platform frame is seen only through the tool tip, so
its three rotations about the tip are unobservable: the identifiability analysis finds them (zero
singular values) and holds them at nominal, like every other combination the data cannot determine.

Identification: Gauss-Newton on the measurement residuals, each divided by its noise (position
``sigma_position_m``, angle ``sigma_angle_rad``), with a robust loss (Cauchy by default, started
from the convex Huber solution; iteratively reweighted per sample, threshold in units of a robust
residual scale). Parameters are scaled to metres (angles times the head's characteristic length)
for the singular value decomposition of the identification Jacobian; a combination whose standard
deviation exceeds ``max_std_m`` is not identifiable from the data and is held at nominal, not
fitted to noise. The forward kinematics here is a vectorised Newton solve of the six leg
constraints over all samples at once; the derivatives of the pose with respect to the parameters
follow from the implicit function theorem. The samples left out for validation are screened for
blunders with the fitted model by the fit's own criterion, so a bad measurement there is reported
by its line and excluded from the headline figure (:meth:`Fit.headline`) rather than read as a
failed fit; :attr:`Fit.warnings` says when so many are excluded that it is not to be trusted.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
import functools
import math
from pathlib import Path
import time
from typing import Iterable, Sequence

import numpy as np

from .kinematics import ConvergenceError, Leg, LimitError, Mechanism, rotation

PARAMS_PER_LEG = (
    'zero_m',
    'base_n_m',
    'base_w_m',
    'twist_rad',
    'tilt_n_rad',
    'tilt_w_rad',
    'attach_x_m',
    'attach_y_m',
    'attach_z_m',
    'length_m',
)
#: Every parameter's name, ``leg<i>.<name>`` (i = 1, 2, 3).
PARAM_NAMES = tuple(f'leg{i + 1}.{p}' for i in range(3) for p in PARAMS_PER_LEG)
N_PARAMS = len(PARAM_NAMES)
_ANGLE = np.array([p.endswith('_rad') for p in PARAM_NAMES])

D_COLUMNS = ('d1', 'd2', 'd3')
POSE_COLUMNS = ('x', 'y', 'z', 'qx', 'qy', 'qz', 'qw')
TIP_COLUMNS = ('tip_x', 'tip_y', 'tip_z')
PLAN_COLUMNS = ('psi', 'theta', 'z', 'd1', 'd2', 'd3')
LOSSES = ('cauchy', 'huber', 'linear')


class CalibrationError(ValueError):
    """A sample file, a pose set or a fit that cannot be used; ``line`` names the CSV line."""

    def __init__(self, message: str, *, line: int | None = None) -> None:
        super().__init__(f'line {line}: {message}' if line is not None else message)
        self.line = line


@dataclass(frozen=True)
class Samples:
    """
    Measurements: slider readings and, per sample, a platform pose or a tool-tip point.

    :param d: (N, 3) slider readings [m].
    :param position: (N, 3) measured platform origin [m] (NaN rows for tip samples).
    :param rotation: (N, 3, 3) measured platform orientation (NaN for tip samples).
    :param tip: (N, 3) measured tool tip [m] (NaN rows for pose samples).
    :param lines: the CSV line of each sample (for messages), or 0.
    """

    d: np.ndarray
    position: np.ndarray
    rotation: np.ndarray
    tip: np.ndarray
    lines: np.ndarray

    @property
    def is_pose(self) -> np.ndarray:
        return np.isfinite(self.position[:, 0])

    def __len__(self) -> int:
        return len(self.d)

    def subset(self, index) -> Samples:
        return Samples(
            self.d[index], self.position[index], self.rotation[index], self.tip[index],
            self.lines[index],
        )  # fmt: skip

    @staticmethod
    def make(d, position=None, rotation=None, tip=None, lines=None) -> Samples:
        """Build from arrays; pass ``position`` + ``rotation`` and/or ``tip`` (NaN rows skip)."""
        d = np.asarray(d, float).reshape(-1, 3)
        n = len(d)
        nan3 = np.full((n, 3), np.nan)
        pos = nan3.copy() if position is None else np.asarray(position, float).reshape(n, 3)
        rot = (
            np.full((n, 3, 3), np.nan)
            if rotation is None
            else np.asarray(rotation, float).reshape(n, 3, 3)
        )
        tip = nan3.copy() if tip is None else np.asarray(tip, float).reshape(n, 3)
        # default: the lines the samples get in a CSV written by write_samples
        lines = np.arange(2, n + 2) if lines is None else np.asarray(lines, int)
        return Samples(d, pos, rot, tip, lines)


# ---------------------------------------------------------------------------------------- CSV
def _quaternion_matrix(qx, qy, qz, qw) -> np.ndarray:
    """Rotation matrix of a unit quaternion (x, y, z, w)."""
    return np.array(
        [
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
            [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
            [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)],
        ]
    )


def _matrix_quaternion(r: np.ndarray) -> tuple[float, float, float, float]:
    """Return the unit quaternion (x, y, z, w, w >= 0) of a rotation matrix (Shepperd)."""
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    k = int(np.argmax([tr, r[0, 0], r[1, 1], r[2, 2]]))
    if k == 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = ((r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, s / 4)
    elif k == 1:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = (s / 4, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s)
    elif k == 2:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = ((r[0, 1] + r[1, 0]) / s, s / 4, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = ((r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, s / 4, (r[1, 0] - r[0, 1]) / s)
    return q if q[3] >= 0 else tuple(-v for v in q)


#: A measured quaternion may deviate this much from unit length (it is then normalised).
QUATERNION_TOLERANCE = 1e-6


def read_samples(path: str | Path, mechanism: Mechanism | None = None) -> Samples:
    """
    Read a sample CSV (header line, then one sample per line); refuse bad lines with their number.

    Columns: ``d1,d2,d3`` (slider readings, m) and per line either the platform pose
    ``x,y,z,qx,qy,qz,qw`` (m; quaternion of the platform frame in the base frame) or a tool tip
    ``tip_x,tip_y,tip_z`` (m, base frame); the other group's cells are left empty. Unknown
    columns, missing cells, non-finite values, a quaternion that is not unit length and (with
    ``mechanism``) sliders outside its stroke raise :class:`CalibrationError`.
    """
    path = Path(path)
    try:
        handle = open(path, newline='')
    except OSError as exc:
        raise CalibrationError(f'cannot read {path}: {exc.strerror}') from None
    with handle:
        rows = list(csv.reader(handle))
    if not rows:
        raise CalibrationError(f'{path}: empty, a header line is needed')
    header = [h.strip() for h in rows[0]]
    known = set(D_COLUMNS + POSE_COLUMNS + TIP_COLUMNS)
    unknown = [h for h in header if h not in known]
    if unknown:
        raise CalibrationError(
            f'unknown column(s) {unknown}; known: {", ".join(D_COLUMNS + POSE_COLUMNS)}, '
            f'{", ".join(TIP_COLUMNS)}',
            line=1,
        )
    if len(set(header)) != len(header):
        raise CalibrationError('a column appears twice', line=1)
    missing = [c for c in D_COLUMNS if c not in header]
    has_pose = all(c in header for c in POSE_COLUMNS)
    has_tip = all(c in header for c in TIP_COLUMNS)
    partial = [
        c
        for group, has in ((POSE_COLUMNS, has_pose), (TIP_COLUMNS, has_tip))
        if not has
        for c in group
        if c in header
    ]
    if missing or partial or not (has_pose or has_tip):
        raise CalibrationError(
            'columns needed: d1,d2,d3 and the pose x,y,z,qx,qy,qz,qw and/or the tip '
            f'tip_x,tip_y,tip_z (missing {missing + [c for c in POSE_COLUMNS if c not in header]})'
            if not partial
            else f'incomplete column group: {partial}',
            line=1,
        )
    col = {h: k for k, h in enumerate(header)}
    d, pos, rot, tip, lines = [], [], [], [], []
    for number, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise CalibrationError(f'{len(row)} cells, the header has {len(header)}', line=number)

        def values(names, number=number, row=row):
            cells = [row[col[c]].strip() for c in names]
            if all(not c for c in cells):
                return None
            if not all(cells):
                empty = [c for c, v in zip(names, cells) if not v]
                raise CalibrationError(f'empty cell(s) {empty}', line=number)
            try:
                out = [float(v) for v in cells]
            except ValueError:
                raise CalibrationError(f'not a number in {list(names)}: {cells}', line=number)
            bad = [c for c, v in zip(names, out) if not math.isfinite(v)]
            if bad:
                raise CalibrationError(f'non-finite value(s) in {bad}', line=number)
            return out

        dv = values(D_COLUMNS)
        if dv is None:
            raise CalibrationError('no slider readings d1,d2,d3', line=number)
        pv = values(POSE_COLUMNS) if has_pose else None
        tv = values(TIP_COLUMNS) if has_tip else None
        if (pv is None) == (tv is None):
            raise CalibrationError(
                'a sample has either a pose (x..qw) or a tip (tip_x..tip_z), '
                + ('not both' if pv is not None else 'found neither'),
                line=number,
            )
        if mechanism is not None:
            lo, hi = mechanism.stroke
            out = [f'd{k + 1}={v:.6g}' for k, v in enumerate(dv) if not lo <= v <= hi]
            if out:
                raise CalibrationError(
                    f'slider(s) outside the stroke [{lo}, {hi}] m: {", ".join(out)}', line=number
                )
        d.append(dv)
        lines.append(number)
        if pv is not None:
            q = np.array(pv[3:])
            norm = float(np.linalg.norm(q))
            if abs(norm - 1.0) > QUATERNION_TOLERANCE:
                raise CalibrationError(
                    f'quaternion length {norm:.9g}, a unit quaternion is needed', line=number
                )
            pos.append(pv[:3])
            rot.append(_quaternion_matrix(*(q / norm)))
            tip.append([math.nan] * 3)
        else:
            pos.append([math.nan] * 3)
            rot.append(np.full((3, 3), math.nan))
            tip.append(tv)
    if not d:
        raise CalibrationError(f'{path}: no samples after the header')
    return Samples.make(d, pos, rot, tip, lines)


def write_samples(path: str | Path, samples: Samples) -> None:
    """Write samples in the format :func:`read_samples` reads (full precision)."""
    kinds = samples.is_pose
    header = list(D_COLUMNS)
    if kinds.any():
        header += POSE_COLUMNS
    if (~kinds).any():
        header += TIP_COLUMNS
    with open(path, 'w', newline='') as handle:
        w = csv.writer(handle)
        w.writerow(header)
        for k in range(len(samples)):
            row = [repr(float(v)) for v in samples.d[k]]
            pose = [''] * 7
            tip = [''] * 3
            if kinds[k]:
                pose = [repr(float(v)) for v in samples.position[k]]
                pose += [repr(float(v)) for v in _matrix_quaternion(samples.rotation[k])]
            else:
                tip = [repr(float(v)) for v in samples.tip[k]]
            if kinds.any():
                row += pose
            if (~kinds).any():
                row += tip
            w.writerow(row)


# ---------------------------------------------------------------------------------- geometry
def _rodrigues(v: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector."""
    angle = float(np.linalg.norm(v))
    k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    if angle < 1e-12:
        return np.eye(3) + k + 0.5 * k @ k
    return np.eye(3) + math.sin(angle) / angle * k + (1 - math.cos(angle)) / angle**2 * (k @ k)


def _rotvec(r: np.ndarray) -> np.ndarray:
    """Rotation vectors of (..., 3, 3) rotation matrices near the identity (any angle < pi)."""
    c = np.clip((np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(c)
    axis = np.stack(
        [r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]],
        axis=-1,
    )
    s = np.sin(angle)
    factor = np.where(s > 1e-9, angle / np.where(s > 1e-9, s, 1.0), 1.0 + angle**2 / 6.0)
    return 0.5 * factor[..., None] * axis


@dataclass(frozen=True)
class Geometry:
    """Arrays of one head's legs: ``base``, ``rail``, ``normal``, ``attach`` (3, 3), ``length``, ``zero`` (3,)."""  # noqa: E501

    base: np.ndarray
    rail: np.ndarray
    normal: np.ndarray
    attach: np.ndarray
    length: np.ndarray
    zero: np.ndarray


class Model:
    """
    The parameterised head around a nominal :class:`Mechanism`.

    ``geometry(p)`` and ``mechanism(p)`` give the head for a parameter vector ``p``
    (:data:`PARAM_NAMES`, zero = nominal); ``mechanism`` folds the zero offsets into the rail
    origins (``b + zero u``), so the node, which commands encoder readings, needs nothing else.
    """

    def __init__(self, nominal: Mechanism) -> None:
        self.nominal = nominal
        legs = nominal.legs
        self._b0 = np.array([leg.base for leg in legs])
        self._u0 = np.array([leg.rail for leg in legs])
        self._n0 = np.array([leg.normal for leg in legs])
        self._w0 = np.cross(self._u0, self._n0)
        self._s0 = np.array([leg.attach for leg in legs])
        self._l0 = np.array([leg.length for leg in legs])
        #: metres per radian for the scaled parameters: the head's characteristic length
        self.length_scale = float(nominal.characteristic_length)
        self.scale = np.where(_ANGLE, self.length_scale, 1.0)

    def geometry(self, p: Sequence[float]) -> Geometry:
        p = np.asarray(p, float).reshape(3, len(PARAMS_PER_LEG))
        base, rail, normal = self._b0.copy(), self._u0.copy(), self._n0.copy()
        for i in range(3):
            frame = np.stack([self._u0[i], self._n0[i], self._w0[i]], axis=1)
            turn = _rodrigues(frame @ p[i, 3:6])
            rail[i], normal[i] = turn @ self._u0[i], turn @ self._n0[i]
            base[i] = self._b0[i] + frame @ np.array([0.0, p[i, 1], p[i, 2]])
        return Geometry(base, rail, normal, self._s0 + p[:, 6:9], self._l0 + p[:, 9], p[:, 0])

    def mechanism(self, p: Sequence[float], name: str = 'calibrated') -> Mechanism:
        g = self.geometry(p)
        nominal = self.nominal
        legs = tuple(
            Leg(
                base=tuple(g.base[i] + g.zero[i] * g.rail[i]),
                rail=tuple(g.rail[i]),
                normal=tuple(g.normal[i]),
                attach=tuple(g.attach[i]),
                length=float(g.length[i]),
            )
            for i in range(3)
        )
        return Mechanism(
            legs=legs,
            stroke=nominal.stroke,
            tilt_max=nominal.tilt_max,
            cone_max=nominal.cone_max,
            mode=nominal.mode,
            name=name,
        )


def constraints(q: np.ndarray, g: Geometry, d: np.ndarray) -> np.ndarray:
    """
    Return the six leg constraints at poses ``q`` (N, 6: psi, theta, z, x, y, phi), 0 if solved.

    Per leg: the spherical joint in the leg plane (``n . (p + R s' - b)``) and at the link's
    length from the slider (``|p + R s' - b - (d + zero) u| - L``), metres.
    """
    r = rotation(q[:, 0], q[:, 1], q[:, 5])
    p = q[:, [3, 4, 2]]
    c = p[:, None, :] + np.einsum('nij,kj->nki', r, g.attach) - g.base[None]
    plane = np.einsum('nki,ki->nk', c, g.normal)
    arm = c - (d + g.zero)[:, :, None] * g.rail[None]
    return np.concatenate([plane, np.linalg.norm(arm, axis=-1) - g.length], axis=1)


_Q_STEP = 1e-6


def _constraint_jacobian(q: np.ndarray, g: Geometry, d: np.ndarray) -> np.ndarray:
    """Return d :func:`constraints` / d pose (N, 6, 6), by central differences."""
    jac = np.empty((len(q), 6, 6))
    for k in range(6):
        dq = np.zeros(6)
        dq[k] = _Q_STEP
        jac[:, :, k] = (constraints(q + dq, g, d) - constraints(q - dq, g, d)) / (2 * _Q_STEP)
    return jac


def solve_poses(
    g: Geometry, d: np.ndarray, seed: np.ndarray, *, tol_m: float = 1e-13, max_iterations: int = 30
) -> np.ndarray:
    """
    Forward kinematics of every sample at once: poses (N, 6) with all constraints ``<= tol_m``.

    Newton's method from ``seed`` (the nominal or the previous solution: it keeps the working
    mode). Raises :class:`ConvergenceError` naming the samples that do not converge.
    """
    q = np.array(seed, float, copy=True)
    # a sample whose iterate leaves the finite numbers stops there (and is named below); the
    # others go on: one diverging sample used to stop them all, and the error named the first
    # sample not yet converged, not the one that diverged
    finite = np.all(np.isfinite(q), axis=1)
    with np.errstate(over='ignore', invalid='ignore'):  # what leaves the numbers is handled
        for _ in range(max_iterations):
            f = constraints(q, g, d)
            err = np.abs(f).max(axis=1)
            active = finite & (err > tol_m)
            if not active.any():
                break
            jac, rhs = _constraint_jacobian(q[active], g, d[active]), f[active][:, :, None]
            try:
                step = np.linalg.solve(jac, rhs)[:, :, 0]
            except np.linalg.LinAlgError:  # one singular Jacobian fails the stack: each on its own
                step = np.full((len(jac), 6), math.nan)
                for k in range(len(jac)):
                    try:
                        step[k] = np.linalg.solve(jac[k], rhs[k])[:, 0]
                    except np.linalg.LinAlgError:
                        pass  # that sample stops here (NaN), and is named below
            q[active] -= step
            finite &= np.all(np.isfinite(q), axis=1)
        f = np.abs(constraints(q, g, d)).max(axis=1)
        bad = np.flatnonzero(~(f <= tol_m * 10))
        if len(bad):
            stopped = not np.all(np.isfinite(q[bad]))
            raise ConvergenceError(
                f'forward kinematics did not converge for {len(bad)} sample(s) (first: index '
                f'{bad[0]}, residual {f[bad[0]]:.3g} m)',
                reason='diverged' if stopped else 'max_iterations',
                iterations=max_iterations,
                residual=float(f[bad[0]]),
            )
        return q


def _angular_jacobian(q: np.ndarray) -> np.ndarray:
    """(N, 3, 6): the platform's angular velocity per pose rate, for ``T = Ry Rx Rz``."""
    psi, theta = q[:, 0], q[:, 1]
    out = np.zeros((len(q), 3, 6))
    # omega = Ry(theta) e_x psi' + e_y theta' + Ry(theta) Rx(psi) e_z phi'
    out[:, 0, 0], out[:, 2, 0] = np.cos(theta), -np.sin(theta)
    out[:, 1, 1] = 1.0
    out[:, 0, 5] = np.cos(psi) * np.sin(theta)
    out[:, 1, 5] = -np.sin(psi)
    out[:, 2, 5] = np.cos(psi) * np.cos(theta)
    return out


_P_STEP = 1e-7


def pose_sensitivity(model: Model, p: np.ndarray, q: np.ndarray, d: np.ndarray) -> np.ndarray:
    """
    (N, 6, n) derivative of the solved poses with respect to the parameters.

    Implicit function theorem: ``dq/dp = -(dG/dq)^-1 dG/dp``, with ``dG/dp`` by central
    differences of the constraints (cheap: no solve), in scaled parameters (metres).
    """
    gq = _constraint_jacobian(q, model.geometry(p), d)
    gp = np.empty((len(q), 6, N_PARAMS))
    for k in range(N_PARAMS):
        dp = np.zeros(N_PARAMS)
        dp[k] = _P_STEP / model.scale[k]
        gp[:, :, k] = (
            constraints(q, model.geometry(p + dp), d) - constraints(q, model.geometry(p - dp), d)
        ) / (2 * _P_STEP)
    return -np.linalg.solve(gq, gp)


@dataclass(frozen=True)
class Noise:
    """Measurement noise (one standard deviation): position [m] and angle [rad]."""

    position_m: float = 5e-6
    angle_rad: float = 2e-5


def predictions(q: np.ndarray, tool: np.ndarray | None):
    """Platform positions (N, 3), rotations (N, 3, 3) and tool tips (N, 3) of poses ``q``."""
    r = rotation(q[:, 0], q[:, 1], q[:, 5])
    p = q[:, [3, 4, 2]]
    tip = p + (r @ tool if tool is not None else np.zeros(3))
    return p, r, tip


def residuals(
    samples: Samples, q: np.ndarray, tool: np.ndarray | None, noise: Noise
) -> np.ndarray:
    """
    (N, 6) noise-normalised residuals, measured minus predicted (tip samples fill 3 of 6).

    Pose samples: position, then the rotation vector of ``R_measured R_predicted^T``.
    """
    p, r, tip = predictions(q, tool)
    out = np.zeros((len(q), 6))
    pose = samples.is_pose
    out[pose, :3] = (samples.position[pose] - p[pose]) / noise.position_m
    out[pose, 3:] = _rotvec(samples.rotation[pose] @ np.swapaxes(r[pose], 1, 2)) / noise.angle_rad
    out[~pose, :3] = (samples.tip[~pose] - tip[~pose]) / noise.position_m
    return out


def residual_jacobian(
    samples: Samples, q: np.ndarray, sens: np.ndarray, tool: np.ndarray | None, noise: Noise
) -> np.ndarray:
    """(N, 6, n) derivative of :func:`residuals` with respect to the scaled parameters."""
    omega = np.einsum('nij,njk->nik', _angular_jacobian(q), sens)  # (N, 3, n)
    dpos = sens[:, [3, 4, 2], :]
    out = np.zeros((len(q), 6, N_PARAMS))
    pose = samples.is_pose
    out[pose, :3] = -dpos[pose] / noise.position_m
    out[pose, 3:] = -omega[pose] / noise.angle_rad
    if (~pose).any():
        if tool is None:
            raise CalibrationError('tip samples need the tool offset (--tool-offset X Y Z)')
        _, r, _ = predictions(q[~pose], None)
        arm = r @ tool  # (M, 3)
        # d(R t) = omega x (R t) = -(R t) x omega
        cross = np.cross(arm[:, :, None], omega[~pose], axisa=1, axisb=1, axisc=1)
        out[~pose, :3] = -(dpos[~pose] - cross) / noise.position_m
    return out


def _sample_rms(samples: Samples, r: np.ndarray) -> np.ndarray:
    """Return each sample's RMS residual over the values it has (6 for a pose, 3 for a tip)."""
    return np.sqrt((r**2).sum(axis=1) / np.where(samples.is_pose, 6, 3))


def _rows(samples: Samples, per_sample: np.ndarray) -> np.ndarray:
    """Stack the used rows (6 for a pose sample, 3 for a tip sample) of (N, 6, ...) arrays."""
    used = np.ones((len(samples), 6), bool)
    used[~samples.is_pose, 3:] = False
    return per_sample[used]


def robust_weights(e: np.ndarray, loss: str, threshold: float) -> tuple[np.ndarray, float]:
    """
    Per-sample IRLS weights of the RMS residuals ``e`` (noise units), and the residual scale.

    The scale is the larger of 1 (the stated noise) and 1.4826 times the median of ``e``; a
    sample beyond ``threshold`` scales is down-weighted (Huber: ``c / e``; Cauchy:
    ``1 / (1 + (e / c)^2)``).
    """
    scale = max(1.0, 1.4826 * float(np.median(e)))
    c = threshold * scale
    if loss == 'linear':
        return np.ones_like(e), scale
    if loss == 'huber':
        return np.where(e <= c, 1.0, c / np.maximum(e, 1e-300)), scale
    if loss == 'cauchy':
        return 1.0 / (1.0 + (e / c) ** 2), scale
    raise CalibrationError(f'loss must be one of {LOSSES}, got {loss!r}')


@dataclass
class Fit:
    """What :func:`fit` found; every length in metres, every angle in radians."""

    model: Model
    params: np.ndarray
    std: np.ndarray
    identifiable: int
    held: list[dict]
    singular_std_m: np.ndarray
    #: rows: the combinations (unit vectors over the scaled parameters), largest singular first
    basis: np.ndarray
    iterations: int
    loss: str
    outliers: list[int]
    residual_scale: float
    variance_factor: float
    train: dict
    validation: dict | None
    seconds: float
    noise: Noise
    tool: np.ndarray | None
    train_lines: list[int] = field(default_factory=list)
    validation_lines: list[int] = field(default_factory=list)
    #: validation samples the fitted model puts beyond the fit's own blunder criterion (lines)
    validation_outliers: list[int] = field(default_factory=list)
    #: the largest share of either split that may be excluded before :attr:`warnings` objects
    max_excluded_fraction: float = 0.1
    #: a sample is a blunder beyond this many residual scales
    threshold: float = 3.0
    #: reasons not to trust the fit (one sentence each); empty when none
    warnings: list[str] = field(default_factory=list)

    @property
    def mechanism(self) -> Mechanism:
        return self.model.mechanism(self.params)

    def headline(self) -> dict:
        """
        Return the figure to judge the calibration by, and what it leaves out.

        The validation split's calibrated errors without its blunders (``calibrated``; ``None``
        when every sample is one), with every sample (``calibrated_all``), the count and lines
        excluded; the fit split's when there is no validation split (``split`` says which).
        """
        name, block = ('validation', self.validation) if self.validation else ('fit', self.train)
        return {
            'split': name,
            'samples': block['samples'] - block['excluded'],
            'excluded': block['excluded'],
            'excluded_lines': block['excluded_lines'],
            'calibrated': block['calibrated_inliers'],
            'calibrated_all': block['calibrated'],
        }

    def report(self) -> dict:
        """Return a JSON-ready report."""
        scale = self.model.scale
        return {
            'parameters': [
                {
                    'name': name,
                    'estimate': float(self.params[k]),
                    'std': float(self.std[k]),
                    'unit': 'rad' if _ANGLE[k] else 'm',
                }
                for k, name in enumerate(PARAM_NAMES)
            ],
            'identifiable_combinations': self.identifiable,
            'held_at_nominal': self.held,
            'combination_std_m': [float(v) for v in self.singular_std_m],
            'angle_scale_m_per_rad': float(scale[_ANGLE][0]),
            'iterations': self.iterations,
            'loss': self.loss,
            'outlier_lines': self.outliers,
            'validation_outlier_lines': self.validation_outliers,
            'blunder_threshold': self.threshold,
            'max_excluded_fraction': self.max_excluded_fraction,
            'warnings': self.warnings,
            'headline': self.headline(),
            'residual_scale': self.residual_scale,
            'variance_factor': self.variance_factor,
            'train': self.train,
            'validation': self.validation,
            'fit_seconds': self.seconds,
            'noise': {'position_m': self.noise.position_m, 'angle_rad': self.noise.angle_rad},
        }


def seed_poses(mechanism: Mechanism, d: np.ndarray, guesses=None) -> np.ndarray:
    """
    Forward kinematics of each slider reading with :meth:`Mechanism.forward_solve`: (N, 6).

    Each solve starts from ``guesses[k]`` (psi, theta, z) when given, else from the previous
    sample's pose, and once more from home if that does not converge.
    """
    out = np.empty((len(d), 6))
    guess = None
    for k, dk in enumerate(d):
        if guesses is not None:
            guess = guesses[k]
        try:
            res = mechanism.forward_solve(dk, guess)
        except ConvergenceError:
            res = mechanism.forward_solve(dk, None)
        out[k] = (res.psi, res.theta, res.z, res.x, res.y, res.phi)
        guess = (res.psi, res.theta, res.z)
    return out


def errors(samples: Samples, q: np.ndarray, tool: np.ndarray | None) -> dict:
    """Position / angle / tip error statistics (RMS and max) of poses ``q`` against samples."""
    unit = Noise(1.0, 1.0)
    r = residuals(samples, q, tool, unit)
    pose = samples.is_pose
    out = {'samples': int(len(samples)), 'pose_samples': int(pose.sum())}
    if pose.any():
        pos = np.linalg.norm(r[pose, :3], axis=1)
        ang = np.linalg.norm(r[pose, 3:], axis=1)
        out.update(
            position_rms_m=float(np.sqrt(np.mean(pos**2))),
            position_max_m=float(pos.max()),
            angle_rms_rad=float(np.sqrt(np.mean(ang**2))),
            angle_max_rad=float(ang.max()),
        )
    if (~pose).any():
        tip = np.linalg.norm(r[~pose, :3], axis=1)
        out.update(tip_rms_m=float(np.sqrt(np.mean(tip**2))), tip_max_m=float(tip.max()))
    return out


def split(n: int, fraction: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Return the indices of a reproducible random split: (train, validation)."""
    if not 0.0 <= fraction < 1.0:
        raise CalibrationError(f'validation fraction must lie in [0, 1), got {fraction}')
    count = int(round(n * fraction))
    order = np.random.default_rng(seed).permutation(n)
    return np.sort(order[count:]), np.sort(order[:count])


def _calibration_errors(function):
    """Turn a solve that does not converge into a :class:`CalibrationError` (one line)."""

    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        try:
            return function(*args, **kwargs)
        except (ConvergenceError, np.linalg.LinAlgError) as exc:
            raise CalibrationError(f'the identification did not converge: {exc}') from None

    return wrapper


@_calibration_errors
def fit(
    nominal: Mechanism,
    samples: Samples,
    *,
    tool: Sequence[float] | None = None,
    noise: Noise = Noise(),
    loss: str = 'cauchy',
    threshold: float = 3.0,
    max_std_m: float = 1e-4,
    validation_fraction: float = 0.0,
    seed: int = 0,
    max_iterations: int = 50,
    max_excluded_fraction: float = 0.1,
) -> Fit:
    """
    Identify the as-built head from ``samples``, starting from ``nominal``.

    :param tool: tool-tip offset in the platform frame [m] (needed for tip samples).
    :param noise: the measurements' standard deviations; residuals are in these units.
    :param loss: ``cauchy`` (default; it starts from the ``huber`` solution), ``huber`` or
        ``linear``; ``threshold`` in residual scales.
    :param max_std_m: a parameter combination whose standard deviation (scaled: angles times
        the head's characteristic length) is larger is held at nominal.
    :param validation_fraction: share of the samples left out of the fit and reported apart.
        The validation samples are screened for blunders with the fitted model and the fit's
        own criterion (RMS residual beyond ``threshold`` residual scales, noise units): the
        report has their figures with every sample and without the blunders, and the lines.
    :param max_excluded_fraction: more blunders than this share of the fit or of the
        validation samples puts a sentence in :attr:`Fit.warnings`.
    """
    start = time.perf_counter()
    if loss not in LOSSES:
        raise CalibrationError(f'loss must be one of {LOSSES}, got {loss!r}')
    if not 0.0 <= max_excluded_fraction <= 1.0:
        raise CalibrationError(
            f'the largest excluded fraction must lie in [0, 1], got {max_excluded_fraction}'
        )
    tool_v = None if tool is None else np.asarray(tool, float).reshape(3)
    if (~samples.is_pose).any() and tool_v is None:
        raise CalibrationError('tip samples need the tool offset (--tool-offset X Y Z)')
    train_i, val_i = split(len(samples), validation_fraction, seed)
    train = samples.subset(train_i)
    rows = 6 * int(train.is_pose.sum()) + 3 * int((~train.is_pose).sum())
    if rows < 2 * N_PARAMS:
        raise CalibrationError(
            f'{len(train)} samples give {rows} measured values: at least {2 * N_PARAMS} needed '
            f'for {N_PARAMS} parameters'
        )
    model = Model(nominal)
    scale = model.scale
    try:
        q0 = seed_poses(nominal, samples.d)
    except (ConvergenceError, LimitError) as exc:
        raise CalibrationError(f'the nominal head has no pose at a sample: {exc}') from None
    q = q0[train_i]
    p = np.zeros(N_PARAMS)
    iterations = 0
    s = np.zeros(0)
    vt = np.eye(N_PARAMS)
    # a redescending loss (Cauchy) starts from the convex Huber solution
    current = 'huber' if loss == 'cauchy' else loss
    for iterations in range(1, max_iterations + 1):
        q = solve_poses(model.geometry(p), train.d, q)
        r = residuals(train, q, tool_v, noise)
        jac = residual_jacobian(train, q, pose_sensitivity(model, p, q, train.d), tool_v, noise)
        weights, _ = robust_weights(_sample_rms(train, r), current, threshold)
        sw = np.sqrt(weights)
        rw = _rows(train, r * sw[:, None])
        jw = _rows(train, jac * sw[:, None, None])
        u, s, vt = np.linalg.svd(jw, full_matrices=False)
        keep = s > 1.0 / max_std_m
        held_v = vt[~keep].T
        # Gauss-Newton step in the identifiable subspace (scaled parameters)
        step = -vt[keep].T @ ((u[:, keep].T @ rw) / s[keep])
        ps = p * scale + step
        ps -= held_v @ (held_v.T @ ps)  # what the data cannot determine stays nominal
        p = ps / scale
        if np.abs(step).max() < 1e-11:  # scaled metres: the parameters no longer move
            if current == loss:
                break
            current = loss
    q = solve_poses(model.geometry(p), train.d, q)
    r = residuals(train, q, tool_v, noise)
    e = _sample_rms(train, r)
    weights, res_scale = robust_weights(e, loss, threshold)
    keep = s > 1.0 / max_std_m
    k = int(keep.sum())
    rss = float(((_rows(train, r * np.sqrt(weights)[:, None])) ** 2).sum())
    dof = rows - k
    variance = rss / dof if dof > 0 else 1.0
    cov_s = (vt[keep].T / s[keep] ** 2) @ vt[keep] * max(variance, 1.0)
    std = np.sqrt(np.diag(cov_s)) / scale
    held = []
    for j in np.flatnonzero(~keep):
        v = vt[j]
        top = np.argsort(-np.abs(v))[:4]
        held.append(
            {
                'std_m': float(1.0 / s[j]) if s[j] > 0 else math.inf,
                'combination': {PARAM_NAMES[t]: float(v[t]) for t in top if abs(v[t]) > 0.05},
            }
        )
    # one blunder criterion for both splits: a sample whose RMS residual (noise units) under the
    # fitted model exceeds threshold times the fit's robust residual scale
    limit = threshold * res_scale
    inliers = e <= limit
    outliers = [int(v) for v in train.lines[~inliers]]
    report_train = _split_report(train, q0[train_i], q, inliers, tool_v)
    report_val = None
    val_outliers: list[int] = []
    if len(val_i):
        val = samples.subset(val_i)
        q_val = solve_poses(model.geometry(p), val.d, q0[val_i])
        val_inliers = _sample_rms(val, residuals(val, q_val, tool_v, noise)) <= limit
        val_outliers = [int(v) for v in val.lines[~val_inliers]]
        report_val = _split_report(val, q0[val_i], q_val, val_inliers, tool_v)
    warnings = _exclusion_warnings(
        (('fit', len(train), len(outliers)), ('validation', len(val_i), len(val_outliers))),
        max_excluded_fraction,
    )
    return Fit(
        model=model,
        params=p,
        std=std,
        identifiable=k,
        held=held,
        singular_std_m=1.0 / np.maximum(s, 1e-300),
        basis=vt,
        iterations=iterations,
        loss=loss,
        outliers=outliers,
        residual_scale=res_scale,
        variance_factor=variance,
        train=report_train,
        validation=report_val,
        seconds=time.perf_counter() - start,
        noise=noise,
        tool=tool_v,
        train_lines=[int(v) for v in train.lines],
        validation_lines=[int(v) for v in samples.lines[val_i]],
        validation_outliers=val_outliers,
        max_excluded_fraction=max_excluded_fraction,
        threshold=threshold,
        warnings=warnings,
    )


def _split_report(
    part: Samples, q_nominal: np.ndarray, q: np.ndarray, inliers: np.ndarray, tool
) -> dict:
    """
    Error statistics of one split: every sample, and without the blunders (``*_inliers``).

    ``excluded_lines`` names the blunders; the ``*_inliers`` blocks are ``None`` when every
    sample of the split is one.
    """
    out = {
        'samples': int(len(part)),
        'excluded': int((~inliers).sum()),
        'excluded_lines': [int(v) for v in part.lines[~inliers]],
        'nominal': errors(part, q_nominal, tool),
        'calibrated': errors(part, q, tool),
        'nominal_inliers': None,
        'calibrated_inliers': None,
    }
    if inliers.any():
        kept = part.subset(inliers)
        out['nominal_inliers'] = errors(kept, q_nominal[inliers], tool)
        out['calibrated_inliers'] = errors(kept, q[inliers], tool)
    return out


def _exclusion_warnings(splits, max_fraction: float) -> list[str]:
    """
    Say when a split lost more than ``max_fraction`` of its samples as blunders.

    A redescending loss makes a model or set-up error (a wrong tool offset, thermal drift, a
    head the model does not describe) look like many blunders, and the figures without them look
    good: past this share the fit is not called good. ``splits``: (name, samples, excluded).
    """
    out = []
    for name, count, excluded in splits:
        if count == 0 or excluded == 0:
            continue
        share = excluded / count
        if excluded == count:
            out.append(
                f'every {name} sample ({count}) is beyond the blunder threshold: the fitted '
                'model does not describe these measurements'
            )
        elif share > max_fraction:
            out.append(
                f'{excluded} of {count} {name} samples ({100 * share:.0f} %) excluded as '
                f'blunders, more than {100 * max_fraction:.0f} %: the {name} figures without them '
                'may hide a bad fit; find what spoiled them before trusting this calibration'
            )
    return out


# -------------------------------------------------------------------------- synthetic heads
def perturbed(
    nominal: Mechanism,
    rng: np.random.Generator,
    *,
    max_m: float = 5e-4,
    max_rad: float = math.radians(0.3),
) -> tuple[np.ndarray, Mechanism]:
    """
    Make an as-built head: every parameter perturbed uniformly within +-``max_m``, +-``max_rad``.

    The rail origins also move along their rails (the gauge direction: it is a zero offset the
    identification sees as one). Returns the equivalent parameter vector and the mechanism.
    """
    model = Model(nominal)
    p = rng.uniform(-1.0, 1.0, N_PARAMS) * np.where(_ANGLE, max_rad, max_m)
    along = rng.uniform(-max_m, max_m, 3)
    p.reshape(3, -1)[:, 0] += along
    return p, model.mechanism(p, name='as-built')


def measure(
    truth: Mechanism,
    d: np.ndarray,
    rng: np.random.Generator | None = None,
    *,
    noise: Noise = Noise(),
    tool: Sequence[float] | None = None,
) -> Samples:
    """
    Measure the head ``truth`` at slider readings ``d``: poses, or tips when ``tool`` is given.

    The true pose is ``truth``'s forward kinematics (the :class:`Mechanism` solver); noise is
    Gaussian per position axis and a Gaussian rotation vector per sample.
    """
    d = np.asarray(d, float).reshape(-1, 3)
    q = seed_poses(truth, d)
    p, r, _ = predictions(q, None)
    if rng is not None:
        p = p + rng.normal(0.0, noise.position_m, p.shape)
        r = np.array([_rodrigues(rng.normal(0.0, noise.angle_rad, 3)) @ rk for rk in r])
    if tool is None:
        return Samples.make(d, p, r)
    tip = p + r @ np.asarray(tool, float)
    return Samples.make(d, tip=tip)


def workspace(
    mechanism: Mechanism,
    count: int,
    rng: np.random.Generator,
    *,
    tilt_fraction: tuple[float, float] = (0.0, 0.9),
    z_fraction: float = 0.9,
) -> np.ndarray:
    """
    Return ``count`` random reachable poses (psi, theta, z), tilts in a span of the range.

    ``tilt_fraction`` is the span of ``|tilt| / tilt_max``.

    The tilts are drawn in the square of the tilt range, the height in ``z_fraction`` of the range
    the sliders allow at zero tilt around home; a pose is kept when the inverse kinematics
    accepts it (every limit and the stroke).
    """
    lo_f, hi_f = tilt_fraction
    zlo, zhi = _height_range(mechanism)
    mid, half = 0.5 * (zlo + zhi), 0.5 * (zhi - zlo) * z_fraction
    out = []
    tries = 0
    while len(out) < count:
        tries += 1
        if tries > 200 * count + 1000:
            raise CalibrationError(f'found only {len(out)} of {count} reachable poses')
        t = rng.uniform(-1.0, 1.0, 2) * hi_f
        if max(abs(t[0]), abs(t[1])) < lo_f:
            continue
        psi, theta = t[0] * mechanism.tilt_max[0], t[1] * mechanism.tilt_max[1]
        z = mid + rng.uniform(-half, half)
        try:
            mechanism.inverse(psi, theta, z)
        except (LimitError, ConvergenceError):
            continue
        out.append((psi, theta, z))
    return np.array(out)


def _height_range(mechanism: Mechanism) -> tuple[float, float]:
    """Heights at zero tilt where every slider is inside the stroke (bisection from home)."""
    home = mechanism.home_z

    def inside(z):
        try:
            mechanism.inverse(0.0, 0.0, z)
        except (LimitError, ConvergenceError):
            return False
        return True

    ends = []
    for direction in (-1.0, 1.0):
        good, step = home, 1e-3
        while inside(good + direction * step) and step < 1.0:
            good += direction * step
            step *= 2
        bad = good + direction * step
        for _ in range(50):
            mid = 0.5 * (good + bad)
            good, bad = (mid, bad) if inside(mid) else (good, mid)
        ends.append(good)
    return ends[0], ends[1]


# -------------------------------------------------------------------------------- planning
@dataclass
class Plan:
    """Measurement poses and how well they condition the identification."""

    poses: np.ndarray  # (N, 3) psi, theta, z
    d: np.ndarray  # (N, 3) the nominal sliders of each pose
    planned: dict
    random: dict
    seconds: float

    def report(self) -> dict:
        return {'count': len(self.poses), 'planned': self.planned, 'random': self.random,
                'plan_seconds': self.seconds}  # fmt: skip


def _information(model: Model, poses: np.ndarray, kind: str, tool, noise: Noise) -> np.ndarray:
    """(N, m, n) scaled residual Jacobians at poses on the nominal head (m = 6 pose, 3 tip)."""
    mech = model.nominal
    d = np.array([mech.inverse(*pose) for pose in poses])
    seed = np.column_stack([poses[:, 0], poses[:, 1], poses[:, 2], np.zeros((len(poses), 3))])
    par = np.array([mech.parasitic_scalar(ps, th) for ps, th, _ in poses])
    seed[:, 3:] = par
    q = solve_poses(model.geometry(np.zeros(N_PARAMS)), d, seed)
    if kind == 'tip':
        samples = Samples.make(d, tip=np.zeros((len(d), 3)))
    else:
        samples = Samples.make(d, np.zeros((len(d), 3)), np.tile(np.eye(3), (len(d), 1, 1)))
    sens = pose_sensitivity(model, np.zeros(N_PARAMS), q, d)
    jac = residual_jacobian(samples, q, sens, None if tool is None else np.asarray(tool), noise)
    return jac[:, :3] if kind == 'tip' else jac


def _quality(blocks: np.ndarray, max_std_m: float, test: np.ndarray) -> dict:
    """Figures of a pose set's identification Jacobian blocks; ``test`` blocks for predictions."""
    jac = blocks.reshape(-1, N_PARAMS)
    _, s, vt = np.linalg.svd(jac, full_matrices=False)
    keep = s > 1.0 / max_std_m
    cov = (vt[keep].T / s[keep] ** 2) @ vt[keep]
    pred = np.einsum('nij,jk,nlk->nil', test, cov, test)
    var = np.diagonal(pred, axis1=1, axis2=2)[:, :3]  # position (or tip), noise units squared
    return {
        'identifiable_combinations': int(keep.sum()),
        'condition_number': float(s[keep][0] / s[keep][-1]),
        'worst_combination_std_m': float(1.0 / s[keep][-1]),
        'log_det': float(np.sum(np.log(s[keep] ** 2))),
        'predicted_position_std_rms': float(np.sqrt(np.mean(var.sum(axis=1)))),
    }


def plan(
    nominal: Mechanism,
    count: int,
    *,
    kind: str = 'pose',
    tool: Sequence[float] | None = None,
    noise: Noise = Noise(),
    candidates: int = 2000,
    tilt_fraction: float = 0.9,
    max_std_m: float = 1e-4,
    seed: int = 0,
    random_draws: int = 5,
) -> Plan:
    """
    Choose ``count`` measurement poses for a well-conditioned identification (greedy D-optimal).

    From ``candidates`` random reachable poses, add one at a time the pose that most increases
    the log-determinant of the information matrix (regularised, so the gauge directions of tip
    measurements do not stall it). Reported against the mean of ``random_draws`` random sets of
    the same size: identifiable combinations, condition number, worst combination's standard
    deviation, log-determinant and the predicted position standard deviation (noise units) on
    held-out poses.
    """
    start = time.perf_counter()
    if kind not in ('pose', 'tip'):
        raise CalibrationError(f"kind must be 'pose' or 'tip', got {kind!r}")
    if kind == 'tip' and tool is None:
        raise CalibrationError('tip measurements need the tool offset (--tool-offset X Y Z)')
    if count < 1:
        raise CalibrationError(f'count must be at least 1, got {count}')
    model = Model(nominal)
    rng = np.random.default_rng(seed)
    pool = workspace(nominal, max(candidates, count), rng, tilt_fraction=(0.0, tilt_fraction))
    blocks = _information(model, pool, kind, tool, noise)
    test_poses = workspace(nominal, 200, rng, tilt_fraction=(0.0, tilt_fraction))
    test = _information(model, test_poses, kind, tool, noise)
    eps = 1e-6 * float(np.einsum('nij,nij->', blocks, blocks)) / len(pool) / N_PARAMS
    info = eps * np.eye(N_PARAMS)
    chosen: list[int] = []
    free = np.ones(len(pool), bool)
    for _ in range(count):
        inv = np.linalg.inv(info)
        m = np.einsum('nij,jk,nlk->nil', blocks, inv, blocks)
        m += np.eye(m.shape[1])
        gain = np.linalg.slogdet(m)[1]
        gain[~free] = -np.inf
        best = int(np.argmax(gain))
        chosen.append(best)
        free[best] = False
        info = info + blocks[best].T @ blocks[best]
    poses = pool[chosen]
    planned = _quality(blocks[chosen], max_std_m, test)
    draws = [
        _quality(blocks[rng.choice(len(pool), count, replace=False)], max_std_m, test)
        for _ in range(random_draws)
    ]
    random = {key: float(np.mean([dr[key] for dr in draws])) for key in planned}
    d = np.array([nominal.inverse(*pose) for pose in poses])
    return Plan(poses, d, planned, random, time.perf_counter() - start)


def write_plan(path: str | Path, result: Plan) -> None:
    """Write planned poses: ``psi,theta,z`` (rad, m) and the nominal sliders ``d1,d2,d3`` (m)."""
    with open(path, 'w', newline='') as handle:
        w = csv.writer(handle)
        w.writerow(PLAN_COLUMNS)
        for pose, d in zip(result.poses, result.d):
            w.writerow([repr(float(v)) for v in (*pose, *d)])


def read_plan(path: str | Path) -> np.ndarray:
    """Read the ``d1,d2,d3`` columns of a plan (or any CSV that has them)."""
    with open(path, newline='') as handle:
        rows = list(csv.DictReader(handle))
    try:
        return np.array([[float(r[c]) for c in D_COLUMNS] for r in rows])
    except (KeyError, ValueError, TypeError) as exc:
        raise CalibrationError(f'{path}: needs numeric columns d1,d2,d3 ({exc})') from None


def prediction_errors(
    a: Mechanism, b: Mechanism, d: Iterable[Sequence[float]], tool=None, guesses=None
):
    """
    Max position and angle difference of two heads' forward kinematics at slider readings ``d``.

    Both through :meth:`Mechanism.forward_solve` (each seeded from its own previous solution),
    so it checks a calibrated head with the solver the node uses (``guesses``: the poses
    (psi, theta, z) to start each solve from, e.g. those ``d`` came from). Returns
    ``(position_max_m, angle_max_rad)``, or the tip's max difference with ``tool``.
    """
    d = np.asarray(list(d), float)
    qa, qb = seed_poses(a, d, guesses), seed_poses(b, d, guesses)
    pa, ra, ta = predictions(qa, None if tool is None else np.asarray(tool, float))
    pb, rb, tb = predictions(qb, None if tool is None else np.asarray(tool, float))
    if tool is not None:
        return float(np.linalg.norm(ta - tb, axis=1).max())
    ang = np.linalg.norm(_rotvec(ra @ np.swapaxes(rb, 1, 2)), axis=1)
    return float(np.linalg.norm(pa - pb, axis=1).max()), float(ang.max())
