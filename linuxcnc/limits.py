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
Derive the LinuxCNC axis limits of linuxcnc/prs3_head.ini from what the head can follow.

Run with the project's venv from the repository root::

    .venv/bin/python linuxcnc/limits.py [--config config/pm1.yaml] [--xy-config config/pm1_xy.yaml]

Method (SI units inside, mm and degrees printed for the INI):

* Velocity. The sliders move as ``d' = J (psi', theta', z')`` (``Mechanism.jacobian``). LinuxCNC
  limits each axis on its own, so A and B may both run at their limit at once: the worst slider
  speed is ``max_i (|J_i0| + |J_i1|) v_AB`` over the tilt range. A/B get half the slider
  velocity limit, Z the other half, so A, B and Z together stay within it.
* Acceleration. LinuxCNC 2.9 limits acceleration, not jerk: at every segment start and end the
  setpoints' acceleration steps within one servo period. A follower limited to the slider jerk
  ``j`` cannot follow a step ``a`` of the slider acceleration: its acceleration ramps up in
  ``a / j``, and by then it is ``a^3 / (3 j^2)`` behind (reference ``a t^2 / 2`` against the
  follower's ``j t^3 / 6`` at ``t = a / j``). No causal follower does better: this is the lag the
  node cannot avoid without looking ahead (``stream.delay_s``). The acceleration of each axis is
  chosen so that this lag stays within a budget: 0.01 mm at the tool tip (120 mm tool: 8.3e-5 rad
  of tilt, through ``J^-1`` of the three slider lags) for A/B, 0.01 mm of slider for Z, 0.01 mm of
  axis for the tip's X/Y; and the slider acceleration, including the velocity-product term
  ``dJ/dt q'`` at full A/B speed, within half its limit.
* Ranges. A/B: the configured tilt limits. Z: the heights the head reaches at zero tilt (all
  sliders at a stroke end), less a margin, relative to the home height. X/Y: the configured
  travel.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
import itertools
import math
from pathlib import Path

import numpy as np
from prs3_ros.kinematics import Mechanism, pm1, rotation
import yaml

REPO = Path(__file__).resolve().parents[1]
TIP_BUDGET_M = 1e-5
"""Jerk lag budget at the tool tip, on a slider and on an X/Y axis (m): 0.01 mm."""
SHARE = 0.5
"""Share of a slider's velocity and acceleration limits given to A/B (the rest to Z)."""
Z_MARGIN_M = 0.005
"""Height kept from the stroke ends at zero tilt (m), so the head can still tilt there."""


@dataclass(frozen=True)
class HeadLimits:
    """Per-axis limits for the head's A, B and Z (SI units) and the figures behind them."""

    tilt_velocity_rad_s: float
    tilt_acceleration_rad_s2: float
    z_velocity_m_s: float
    z_acceleration_m_s2: float
    z_range_m: tuple[float, float]
    slider_speed_per_tilt_rate_m: float
    tilt_lag_per_acceleration_cubed: float
    slider_acceleration_at_limits_m_s2: float
    tilt_lag_rad: float
    slider_lag_z_m: float


def tilt_grid(mech: Mechanism, z_m: float, *, step_rad: float) -> list[tuple[float, float]]:
    """Return the reachable ``(psi, theta)`` of the tilt-limit square at height ``z_m``."""
    psi_max, theta_max = mech.tilt_max
    psis = np.arange(-psi_max, psi_max + 1e-12, step_rad)
    thetas = np.arange(-theta_max, theta_max + 1e-12, step_rad)
    pts = []
    for psi, theta in itertools.product(psis, thetas):
        try:
            mech.inverse(float(psi), float(theta), z_m)
        except ValueError:
            continue
        pts.append((float(psi), float(theta)))
    return pts


def zero_tilt_z_range(mech: Mechanism) -> tuple[float, float]:
    """Return the heights (m) where, at zero tilt, the first slider reaches each stroke end."""
    lo_stroke, hi_stroke = mech.stroke

    def solve(target: float, pick) -> float:
        z = mech.home_z
        for _ in range(50):
            d = mech.inverse_batch(0.0, 0.0, z)  # no stroke check in the Newton step
            f = float(pick(d.d)) - target
            if abs(f) < 1e-13:
                break
            slope = float(pick(mech.jacobian(0.0, 0.0, z)[:, 2]))
            z -= f / slope
        return z

    return solve(lo_stroke, np.min), solve(hi_stroke, np.max)


def causal_lag_m(step_m_s2: float, jerk_m_s3: float) -> float:
    """Return ``a^3 / (3 j^2)``: how far a jerk-limited follower trails an acceleration step."""
    return abs(step_m_s2) ** 3 / (3.0 * jerk_m_s3**2)


def head_limits(mech: Mechanism, v_max: float, a_max: float, j_max: float) -> HeadLimits:
    """Compute A/B and Z limits for one head from its slider limits (the tightest slider's)."""
    z0 = mech.home_z
    grid = tilt_grid(mech, z0, step_rad=math.radians(1.0))
    directions = [(1.0, 0.0), (0.0, 1.0), (1.0, 1.0), (1.0, -1.0)]
    speed = 0.0  # worst slider speed per unit A/B rate (m/rad)
    lag_k = 0.0  # worst tilt lag per (A/B acceleration step)^3 (rad / (rad/s^2)^3)
    hz = 0.0
    jacobians = []
    for psi, theta in grid:
        jac = mech.jacobian(psi, theta, z0)
        jacobians.append((psi, theta, jac))
        speed = max(speed, float(np.max(np.abs(jac[:, 0]) + np.abs(jac[:, 1]))))
        hz = max(hz, float(np.max(np.abs(jac[:, 2]))))
        inv = np.linalg.inv(jac)
        for sa, sb in directions:
            step = jac @ np.array([sa, sb, 0.0])  # slider acceleration step per unit A/B step
            lags = np.array([math.copysign(causal_lag_m(s, j_max), s) for s in step])
            lag_k = max(lag_k, float(np.linalg.norm((inv @ lags)[:2])))
    v_tilt = SHARE * v_max / speed
    tilt_budget = TIP_BUDGET_M / 0.12
    a_tilt = (tilt_budget / lag_k) ** (1.0 / 3.0)
    # slider acceleration at the chosen limits, with the velocity-product term dJ/dt q': per
    # slider ``g a + c``, g the part per unit A/B acceleration, c the velocity term (at full A/B
    # speed, which does not scale with the acceleration)
    h = 1e-6
    terms = []
    for psi, theta, jac in jacobians:
        dj_dpsi = (mech.jacobian(psi + h, theta, z0) - mech.jacobian(psi - h, theta, z0)) / (2 * h)
        dj_dth = (mech.jacobian(psi, theta + h, z0) - mech.jacobian(psi, theta - h, z0)) / (2 * h)
        for sa, sb in itertools.product((-1.0, 1.0), repeat=2):
            qd = np.array([sa * v_tilt, sb * v_tilt, 0.0])
            jdot = dj_dpsi * qd[0] + dj_dth * qd[1]
            terms.append((jac @ np.array([sa, sb, 0.0]), jdot @ qd))
    g = np.concatenate([t[0] for t in terms])
    c = np.concatenate([t[1] for t in terms])
    share = SHARE * a_max
    # where the lag budget allows more than the acceleration share: the largest acceleration
    # that keeps every |g a + c| within it (each slider's bound, a >= 0)
    moving = np.abs(g) > 0.0
    a_share = float(np.min((share - np.sign(g[moving]) * c[moving]) / np.abs(g[moving])))
    if a_share <= 0.0:  # the velocity term alone takes the whole share: no acceleration left
        raise ValueError(
            f'at full A/B speed ({v_tilt:.4g} rad/s) the sliders need '
            f'{float(np.max(np.abs(c))):.4g} m/s^2 without any A/B acceleration, the share '
            f'being {share:.4g}: these slider limits leave A/B no acceleration'
        )
    if a_tilt > a_share:
        a_tilt = a_share
    worst_acc = float(np.max(np.abs(g * a_tilt + c)))
    v_z = SHARE * v_max / hz
    a_z = min((3.0 * j_max**2 * TIP_BUDGET_M) ** (1.0 / 3.0), SHARE * a_max) / hz
    lo, hi = zero_tilt_z_range(mech)
    return HeadLimits(
        tilt_velocity_rad_s=v_tilt,
        tilt_acceleration_rad_s2=a_tilt,
        z_velocity_m_s=v_z,
        z_acceleration_m_s2=a_z,
        z_range_m=(lo - z0 + Z_MARGIN_M, hi - z0 - Z_MARGIN_M),
        slider_speed_per_tilt_rate_m=speed,
        tilt_lag_per_acceleration_cubed=lag_k,
        slider_acceleration_at_limits_m_s2=worst_acc,
        tilt_lag_rad=lag_k * a_tilt**3,
        slider_lag_z_m=causal_lag_m(a_z * hz, j_max),
    )


def tilt_reach_deg(mech: Mechanism, z_m: float) -> float:
    """Return the largest tilt (degrees) reachable about X alone and about Y alone at ``z_m``."""
    best = 0.0
    for deg in np.arange(0.0, 60.01, 0.1):
        rad = math.radians(float(deg))
        try:
            mech.inverse(rad, 0.0, z_m)
            mech.inverse(0.0, rad, z_m)
            mech.inverse(-rad, 0.0, z_m)
            mech.inverse(0.0, -rad, z_m)
        except ValueError:
            break
        best = float(deg)
    return best


def xy_tilt_coupling_m(mech: Mechanism, tool_offset_m: np.ndarray, v_tilt: float) -> float:
    """
    Return the worst X/Y axis speed (m/s) that an A/B move at ``v_tilt`` needs to hold the tip.

    With the tip fixed, ``X = tip_x - x(psi, theta) - (T tool)_x`` (likewise Y): the parasitic
    motion and the tool's lever both move with the tilt (finite differences over the range).
    """

    def xy(psi: float, theta: float) -> np.ndarray:
        x, y, phi = mech.parasitic(psi, theta, mech.home_z)
        lever = rotation(psi, theta, phi) @ tool_offset_m
        return -np.array([x + lever[0], y + lever[1]])

    worst = 0.0
    h = 1e-6
    for psi, theta in tilt_grid(mech, mech.home_z, step_rad=math.radians(5.0)):
        d_psi = (xy(psi + h, theta) - xy(psi - h, theta)) / (2 * h)
        d_theta = (xy(psi, theta + h) - xy(psi, theta - h)) / (2 * h)
        worst = max(worst, float(np.max(np.abs(d_psi) + np.abs(d_theta))) * v_tilt)
    return worst


def parasitic_rates(mech: Mechanism, v_tilt: float, a_tilt: float) -> tuple[float, float]:
    """
    Return the worst speed (m/s) and acceleration (m/s^2) of the parasitic x, y at A/B limits.

    What X/Y must follow when they take the parasitic offset back (external offsets, head
    mode): ``p' = G q'`` and ``p'' = G q'' + q'^T H q'`` over the tilt range, A and B together.
    """

    def xy(psi: float, theta: float) -> np.ndarray:
        x, y, _ = mech.parasitic(psi, theta, mech.home_z)
        return np.array([x, y])

    h = 1e-5
    v_worst = a_worst = 0.0
    for psi, theta in tilt_grid(mech, mech.home_z, step_rad=math.radians(2.0)):
        g_psi = (xy(psi + h, theta) - xy(psi - h, theta)) / (2 * h)
        g_th = (xy(psi, theta + h) - xy(psi, theta - h)) / (2 * h)
        c = xy(psi, theta)
        h_pp = (xy(psi + h, theta) - 2 * c + xy(psi - h, theta)) / h**2
        h_tt = (xy(psi, theta + h) - 2 * c + xy(psi, theta - h)) / h**2
        h_pt = (
            xy(psi + h, theta + h)
            - xy(psi + h, theta - h)
            - xy(psi - h, theta + h)
            + xy(psi - h, theta - h)
        ) / (4 * h * h)
        for sa, sb in itertools.product((-1.0, 1.0), repeat=2):
            vel = g_psi * sa * v_tilt + g_th * sb * v_tilt
            acc = (g_psi * sa + g_th * sb) * a_tilt + (
                h_pp + 2 * sa * sb * h_pt + h_tt
            ) * v_tilt**2
            v_worst = max(v_worst, float(np.max(np.abs(vel))))
            a_worst = max(a_worst, float(np.max(np.abs(acc))))
    return v_worst, a_worst


def read_config(path: str) -> dict:
    """Return the ``ros__parameters`` of a prs3_ros parameter file (the node's section)."""
    data = yaml.safe_load(Path(path).read_text())
    return next(v['ros__parameters'] for k, v in data.items() if k.endswith('prs3_kinematics'))


def head_from_config(params: dict) -> Mechanism:
    """Build the PM I head a parameter file describes (``mechanism.preset: pm1`` only)."""
    mech = params['mechanism']
    if mech.get('preset') != 'pm1':
        raise SystemExit(f'limits.py: only mechanism.preset pm1 is handled, not {mech!r}')
    limits = params['limits']
    return pm1(
        mech['pm1']['R_m'],
        mech['pm1']['r_m'],
        mech['leg_length_m'],
        stroke=tuple(limits['stroke_m']),
        tilt_max=tuple(limits['tilt_max_rad']),
        mode=mech.get('mode', 'above'),
    )


def main(argv: list[str] | None = None) -> int:
    """Print the limits and the figures behind them."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--config', default=str(REPO / 'config' / 'pm1.yaml'))
    parser.add_argument('--xy-config', default=str(REPO / 'config' / 'pm1_xy.yaml'))
    args = parser.parse_args(argv)

    params = read_config(args.config)
    mech = head_from_config(params)
    v_max = min(params['limits']['max_velocity_m_s'])
    a_max = min(params['limits']['max_acceleration_m_s2'])
    j_max = min(params['limits']['max_jerk_m_s3'])
    lim = head_limits(mech, v_max, a_max, j_max)
    print(f'head {args.config}: home z {mech.home_z * 1e3:.3f} mm, stroke {mech.stroke} m')
    print(f'  slider limits: {v_max} m/s, {a_max} m/s^2, {j_max} m/s^3')
    print(
        f'  worst slider speed per A/B rate (A and B together): '
        f'{lim.slider_speed_per_tilt_rate_m * 1e3:.2f} mm/rad'
    )
    print(
        f'  A/B velocity   {lim.tilt_velocity_rad_s:.4f} rad/s = '
        f'{math.degrees(lim.tilt_velocity_rad_s):.2f} deg/s ({SHARE:.0%} of the slider speed)'
    )
    print(
        f'  A/B accel.     {lim.tilt_acceleration_rad_s2:.4f} rad/s^2 = '
        f'{math.degrees(lim.tilt_acceleration_rad_s2):.1f} deg/s^2 '
        f'(jerk lag {lim.tilt_lag_rad:.2e} rad = {lim.tilt_lag_rad * 0.12 * 1e3:.4f} mm '
        f"at a 120 mm tool; slider accel. incl. dJ/dt q' "
        f'{lim.slider_acceleration_at_limits_m_s2:.3f} m/s^2)'
    )
    for deg_s2 in (50.0, 100.0, 300.0):
        lag = lim.tilt_lag_per_acceleration_cubed * math.radians(deg_s2) ** 3
        print(f'    jerk lag at {deg_s2:5.0f} deg/s^2: {lag:.2e} rad ({lag * 0.12e3:.4f} mm tip)')
    print(
        f'  Z velocity     {lim.z_velocity_m_s * 1e3:.1f} mm/s, accel. '
        f'{lim.z_acceleration_m_s2 * 1e3:.0f} mm/s^2 '
        f'(slider jerk lag {lim.slider_lag_z_m * 1e3:.4f} mm)'
    )
    lo, hi = lim.z_range_m
    print(
        f'  Z range        [{lo * 1e3:.2f}, {hi * 1e3:.2f}] mm about home '
        f'(zero tilt, {Z_MARGIN_M * 1e3:.0f} mm from the stroke ends); '
        f'tilt reach alone there: {tilt_reach_deg(mech, mech.home_z + hi):.1f} deg, '
        f'at home: {tilt_reach_deg(mech, mech.home_z):.1f} deg'
    )
    print(f'  A/B range      +-{math.degrees(mech.tilt_max[0]):.1f} deg (tilt_max_rad)')
    v_par, a_par = parasitic_rates(mech, lim.tilt_velocity_rad_s, lim.tilt_acceleration_rad_s2)
    print(
        f'  parasitic x, y at the A/B limits: up to {v_par * 1e3:.1f} mm/s and '
        f'{a_par * 1e3:.0f} mm/s^2 (what external offsets on X/Y must follow in head mode)'
    )

    xy_params = read_config(args.xy_config)
    xy_limits = xy_params['limits']
    xy = [float(v) for v in xy_limits['xy_max_velocity_m_s']]
    xy_a = [float(v) for v in xy_limits['xy_max_acceleration_m_s2']]
    xy_j = [float(v) for v in xy_limits['xy_max_jerk_m_s3']]
    travel = [float(v) for v in xy_params['machine']['xy_travel_m']]
    ox, oy = xy_params['machine'].get('tool_offset_xy_m', [0.0, 0.0])
    tool = np.array([ox, oy, -float(xy_params['machine']['tool_length_m'])])
    coupling = xy_tilt_coupling_m(head_from_config(xy_params), tool, lim.tilt_velocity_rad_s)
    a_xy = min((3.0 * min(xy_j) ** 2 * TIP_BUDGET_M) ** (1.0 / 3.0), SHARE * min(xy_a))
    print(f'five-axis {args.xy_config}: tool offset {tool.tolist()} m')
    print(f'  X/Y axis limits: {xy} m/s, {xy_a} m/s^2, {xy_j} m/s^3; travel {travel} m')
    print(
        f'  X/Y speed an A/B move at full rate needs to hold the tip: {coupling * 1e3:.1f} mm/s; '
        f'tip X/Y velocity {(min(xy) - coupling) * SHARE * 1e3:.1f} mm/s '
        f'(half of what is left)'
    )
    print(
        f'  tip X/Y accel. {a_xy * 1e3:.0f} mm/s^2 (axis jerk lag '
        f'{causal_lag_m(a_xy, min(xy_j)) * 1e3:.4f} mm)'
    )
    # external offsets take OFFSET_AV_RATIO of the axis limits, the program the rest: give
    # each half, so the program keeps the tip X/Y limits above
    ratio = 0.5
    v_axis, a_axis = (min(xy) - coupling) * SHARE / (1 - ratio), a_xy / (1 - ratio)
    v_eo, a_eo = v_axis * ratio, a_axis * ratio
    print(
        f'  X/Y axes with OFFSET_AV_RATIO {ratio}: MAX_VELOCITY {v_axis * 1e3:.0f} mm/s, '
        f'MAX_ACCELERATION {a_axis * 1e3:.0f} mm/s^2; external offsets get {v_eo * 1e3:.0f} mm/s '
        f'and {a_eo * 1e3:.0f} mm/s^2 (the parasitic x, y need {v_par * 1e3:.1f}, '
        f'{a_par * 1e3:.0f})'
    )
    for v_off in (0.0035, v_par):
        print(
            f'    the offset planner (LinuxCNC simple_tp) trails an offset moving at '
            f'{v_off * 1e3:.1f} mm/s by v^2 / (2 a) = {v_off**2 / (2 * a_eo) * 1e3:.4f} mm'
        )
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
