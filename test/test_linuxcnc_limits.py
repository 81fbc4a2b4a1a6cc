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
``linuxcnc/limits.py``: LinuxCNC's axis limits derived from the head's slider limits.

Each figure is checked another way than the script computes it: the sliders' speeds and
accelerations by finite differences of the inverse kinematics along a move at the derived A/B
limits (not the analytic Jacobian), the jerk lag by integrating a jerk-limited follower, the Z
range by the inverse kinematics at its ends, the X/Y speed by the five-axis inverse; and the
INI's limits against what the script derives (rounded down from it). ROS-free.
"""

import configparser
import itertools
import math
from pathlib import Path
import re

import numpy as np
from prs3_ros.config import load_parameters, machine_from_params
import pytest
from scripts_under_test import load_script

REPO = Path(__file__).resolve().parents[1]


limits = load_script('prs3_limits', 'linuxcnc/limits.py')


@pytest.fixture(scope='module')
def head():
    """Return the PM I head of config/pm1.yaml, its slider limits and what the script derives."""
    params = limits.read_config(str(REPO / 'config' / 'pm1.yaml'))
    mech = limits.head_from_config(params)
    v, a, j = (min(params['limits'][k]) for k in (
        'max_velocity_m_s', 'max_acceleration_m_s2', 'max_jerk_m_s3'
    ))
    return mech, (v, a, j), limits.head_limits(mech, v, a, j)


def reachable(mech, step_deg):
    """Return psi, theta (rad) of the tilt square on a ``step_deg`` grid the head reaches."""
    psi_max, theta_max = mech.tilt_max
    pts = []
    for p, t in itertools.product(
        np.arange(-psi_max, psi_max + 1e-12, math.radians(step_deg)),
        np.arange(-theta_max, theta_max + 1e-12, math.radians(step_deg)),
    ):
        try:
            mech.inverse(float(p), float(t), mech.home_z)
        except ValueError:
            continue
        pts.append((p, t))
    return np.array(pts)[:, 0], np.array(pts)[:, 1]


def sliders(mech, psi, theta, z):
    """Return the slider positions (N, 3) at the poses (no limit checks)."""
    return mech.inverse_batch(psi, theta, z).d


def test_the_jerk_lag_is_what_a_jerk_limited_follower_trails_an_acceleration_step_by():
    """Integrate a follower whose acceleration ramps at ``j`` to the step ``a``: lag at a / j."""
    a, j = 1.3, 20.0
    t = np.linspace(0.0, a / j, 200_001)
    dt = t[1] - t[0]
    acc = np.minimum(j * t, a)
    vel = np.concatenate([[0.0], np.cumsum((acc[1:] + acc[:-1]) * 0.5 * dt)])
    pos = np.concatenate([[0.0], np.cumsum((vel[1:] + vel[:-1]) * 0.5 * dt)])
    lag = a * t[-1] ** 2 / 2.0 - pos[-1]
    assert limits.causal_lag_m(a, j) == pytest.approx(lag, rel=1e-6)
    assert limits.causal_lag_m(-a, j) == limits.causal_lag_m(a, j)


def test_the_z_range_ends_5_mm_before_the_first_slider_meets_a_stroke_end(head):
    mech, _, lim = head
    lo, hi = limits.zero_tilt_z_range(mech)
    d_lo, d_hi = sliders(mech, 0.0, 0.0, lo), sliders(mech, 0.0, 0.0, hi)
    assert d_lo.min() == pytest.approx(mech.stroke[0], abs=1e-9)
    assert d_hi.max() == pytest.approx(mech.stroke[1], abs=1e-9)
    z_lo, z_hi = (mech.home_z + end for end in lim.z_range_m)
    assert sliders(mech, 0.0, 0.0, z_lo).min() == pytest.approx(mech.stroke[0] + 0.005, abs=1e-9)
    assert sliders(mech, 0.0, 0.0, z_hi).max() == pytest.approx(mech.stroke[1] - 0.005, abs=1e-9)
    assert z_lo < mech.home_z < z_hi


def test_a_and_b_together_at_their_velocity_limit_need_half_the_slider_speed_at_most(head):
    """Every A/B sign pair over the tilt range, by finite differences of the sliders."""
    mech, (v_max, _, _), lim = head
    psi, theta = reachable(mech, 1.0)
    v, h = lim.tilt_velocity_rad_s, 1e-6
    worst = 0.0
    for sa, sb in itertools.product((-1.0, 1.0), repeat=2):
        ahead = sliders(mech, psi + sa * v * h, theta + sb * v * h, mech.home_z)
        behind = sliders(mech, psi - sa * v * h, theta - sb * v * h, mech.home_z)
        worst = max(worst, float(np.abs((ahead - behind) / (2 * h)).max()))
    assert worst == pytest.approx(limits.SHARE * v_max, rel=1e-5)
    # Z at its limit takes the other half (anywhere in the tilt range)
    h = 1e-7
    up = sliders(mech, psi, theta, mech.home_z + lim.z_velocity_m_s * h)
    down = sliders(mech, psi, theta, mech.home_z - lim.z_velocity_m_s * h)
    z_worst = float(np.abs((up - down) / (2 * h)).max())
    assert z_worst == pytest.approx((1 - limits.SHARE) * v_max, rel=1e-5)


def test_an_a_b_acceleration_step_at_its_limit_lags_0_01_mm_at_the_tool_tip(head):
    """
    The sliders' jerk lags of an A/B acceleration step, through finite-difference kinematics.

    A step of the A/B acceleration limit (A, B, or both) steps each slider's acceleration; each
    slider trails its step by the jerk lag, and the tilt those lags make is 0.01 mm at 120 mm
    (the acceleration limit is the largest that keeps it there, unless the slider acceleration
    share caps it first, which it does not for PM I).
    """
    mech, (_, a_max, j_max), lim = head
    psi, theta = reachable(mech, 1.0)
    z = np.full(len(psi), mech.home_z)
    h = 1e-6
    columns = []
    for dp, dt, dz in ((h, 0, 0), (0, h, 0), (0, 0, h)):
        ahead = sliders(mech, psi + dp, theta + dt, z + dz)
        columns.append((ahead - sliders(mech, psi - dp, theta - dt, z - dz)) / (2 * h))
    jac = np.stack(columns, axis=2)  # (N, slider, pose)
    a = lim.tilt_acceleration_rad_s2
    worst = 0.0
    for sa, sb in ((1.0, 0.0), (0.0, 1.0), (1.0, 1.0), (1.0, -1.0)):
        step = jac @ np.array([sa * a, sb * a, 0.0])
        lags = np.sign(step) * np.abs(step) ** 3 / (3.0 * j_max**2)
        tilt = np.linalg.solve(jac, lags[..., None])[..., 0][:, :2]
        worst = max(worst, float(np.linalg.norm(tilt, axis=1).max()))
    assert lim.slider_acceleration_at_limits_m_s2 < limits.SHARE * a_max  # not capped
    assert worst * 0.12 == pytest.approx(limits.TIP_BUDGET_M, rel=1e-4)
    assert lim.tilt_lag_rad == pytest.approx(worst, rel=1e-4)


def slider_acceleration(mech, psi, theta, v, a):
    """Return the worst slider acceleration of A/B moves at ``v``, ``a`` (second differences)."""
    h = 1e-4
    worst = 0.0
    z = mech.home_z
    for sa, sb in itertools.product((-1.0, 1.0), repeat=2):
        def at(t):
            return sliders(
                mech, psi + sa * (v * t + a * t * t / 2), theta + sb * (v * t + a * t * t / 2), z
            )

        acc = (at(h) - 2 * at(0.0) + at(-h)) / (h * h)
        worst = max(worst, float(np.abs(acc).max()))
    return worst


def test_the_slider_acceleration_at_the_a_b_limits_includes_the_velocity_term(head):
    mech, (_, a_max, _), lim = head
    psi, theta = reachable(mech, 1.0)
    worst = slider_acceleration(
        mech, psi, theta, lim.tilt_velocity_rad_s, lim.tilt_acceleration_rad_s2
    )
    # the script looks at a sample of the grid: at most what the whole grid has, and close to it
    assert worst * 0.98 < lim.slider_acceleration_at_limits_m_s2 <= worst * (1 + 1e-4)


def test_a_slider_acceleration_share_that_binds_lowers_the_a_b_acceleration_to_it(head):
    """With a tenth of PM I's slider acceleration the share caps A/B below the lag budget."""
    mech, (v_max, a_max, j_max), free = head
    a_low = a_max / 10
    lim = limits.head_limits(mech, v_max, a_low, j_max)
    assert lim.tilt_velocity_rad_s == free.tilt_velocity_rad_s
    assert lim.tilt_acceleration_rad_s2 < free.tilt_acceleration_rad_s2
    assert lim.tilt_lag_rad * 0.12 < limits.TIP_BUDGET_M
    assert lim.slider_acceleration_at_limits_m_s2 == pytest.approx(limits.SHARE * a_low)
    # from rest (no velocity term) the sliders accelerate within the share, and at full A/B
    # speed exactly up to it (a little more acceleration and a slider is beyond it)
    psi, theta = reachable(mech, 1.0)
    a, v = lim.tilt_acceleration_rad_s2, lim.tilt_velocity_rad_s
    assert slider_acceleration(mech, psi, theta, 0.0, a) <= limits.SHARE * a_low
    assert slider_acceleration(mech, psi, theta, v, a * 1.05) > limits.SHARE * a_low


def test_where_the_share_binds_the_sliders_stay_within_it_at_full_a_b_speed(head):
    """
    The velocity term dJ/dt q' does not scale with the acceleration: the cap allows for it.

    It had scaled the A/B acceleration by share / worst as though the whole slider acceleration
    did, and with a tenth of PM I's slider acceleration the sliders needed 0.058 m/s^2 of the
    0.05 share at full A/B speed (PM I's own limits are not where the share binds).
    """
    mech, (v_max, a_max, j_max), _ = head
    a_low = a_max / 10
    lim = limits.head_limits(mech, v_max, a_low, j_max)
    psi, theta = reachable(mech, 1.0)
    worst = slider_acceleration(
        mech, psi, theta, lim.tilt_velocity_rad_s, lim.tilt_acceleration_rad_s2
    )
    assert worst <= limits.SHARE * a_low * 1.001


def test_z_s_acceleration_lags_0_01_mm_on_a_slider(head):
    mech, (_, a_max, j_max), lim = head
    psi, theta = reachable(mech, 5.0)
    h = 1e-7
    up = sliders(mech, psi, theta, mech.home_z + lim.z_acceleration_m_s2 * h)
    down = sliders(mech, psi, theta, mech.home_z - lim.z_acceleration_m_s2 * h)
    step = float(np.abs((up - down) / (2 * h)).max())  # the worst slider's acceleration step
    assert step <= limits.SHARE * a_max
    assert limits.causal_lag_m(step, j_max) == pytest.approx(limits.TIP_BUDGET_M, rel=1e-5)
    assert lim.slider_lag_z_m == pytest.approx(limits.TIP_BUDGET_M, rel=1e-5)


def test_the_parasitic_rates_are_those_of_a_b_moves_at_their_limits(head):
    """The parasitic x, y along A/B moves at the limits, differentiated in time."""
    mech, _, lim = head
    psi, theta = reachable(mech, 2.0)
    v, a = lim.tilt_velocity_rad_s, lim.tilt_acceleration_rad_s2
    h = 1e-4
    v_worst = a_worst = 0.0
    for sa, sb in itertools.product((-1.0, 1.0), repeat=2):
        def at(t):
            s = v * t + a * t * t / 2
            x, y, _ = mech.parasitic(psi + sa * s, theta + sb * s, mech.home_z)
            return np.stack([x, y])

        v_worst = max(v_worst, float(np.abs((at(h) - at(-h)) / (2 * h)).max()))
        a_worst = max(a_worst, float(np.abs((at(h) - 2 * at(0.0) + at(-h)) / (h * h)).max()))
    got_v, got_a = limits.parasitic_rates(mech, v, a)
    assert got_v == pytest.approx(v_worst, rel=1e-5)
    assert got_a == pytest.approx(a_worst, rel=1e-3)


def test_holding_the_tip_through_a_full_rate_a_b_move_takes_this_x_y_speed(head):
    """The X/Y the five-axis inverse puts under a fixed tip, differentiated along the move."""
    _, _, lim = head
    params = load_parameters(str(REPO / 'config' / 'pm1_xy.yaml'))
    machine = machine_from_params(params)
    mech = machine.head
    tip = machine.tip_of(0.0, 0.0, 0.0, 0.0, mech.home_z, 0.0, 0.0, 0.0)
    v, h = lim.tilt_velocity_rad_s, 1e-6
    psi, theta = reachable(mech, 5.0)
    worst = 0.0
    for p, t in zip(psi, theta):
        for sa, sb in itertools.product((-1.0, 1.0), repeat=2):
            ahead = machine.inverse(tip, p + sa * v * h, t + sb * v * h, check=False)
            behind = machine.inverse(tip, p - sa * v * h, t - sb * v * h, check=False)
            rates = [abs(ahead[k] - behind[k]) / (2 * h) for k in (0, 1)]
            worst = max(worst, *rates)
    tool = np.array(machine.tool_offset)
    assert limits.xy_tilt_coupling_m(mech, tool, v) == pytest.approx(worst, rel=1e-5)


def test_the_ini_s_axis_limits_are_the_derived_ones_rounded_down(head, capsys):
    """prs3_head.ini says its limits come from this script: at most what it derives, within 5%."""
    mech, _, lim = head
    ini = configparser.ConfigParser(strict=False, interpolation=None)
    ini.read(REPO / 'linuxcnc' / 'prs3_head.ini')

    def within(section, key, derived):
        value = float(ini[section][key])
        assert 0.95 * derived <= value <= derived, (section, key, value, derived)

    for axis in ('AXIS_A', 'AXIS_B', 'JOINT_3', 'JOINT_4'):
        within(axis, 'MAX_VELOCITY', math.degrees(lim.tilt_velocity_rad_s))
        within(axis, 'MAX_ACCELERATION', math.degrees(lim.tilt_acceleration_rad_s2))
        assert float(ini[axis]['MAX_LIMIT']) == pytest.approx(math.degrees(mech.tilt_max[0]))
    for axis in ('AXIS_Z', 'JOINT_2'):
        within(axis, 'MAX_VELOCITY', lim.z_velocity_m_s * 1e3)
        within(axis, 'MAX_ACCELERATION', lim.z_acceleration_m_s2 * 1e3)
        lo, hi = (float(ini[axis][k]) for k in ('MIN_LIMIT', 'MAX_LIMIT'))
        assert (lo, hi) == pytest.approx([end * 1e3 for end in lim.z_range_m], abs=0.01)
    assert limits.main([]) == 0
    printed = capsys.readouterr().out
    found = re.search(r'MAX_VELOCITY (\d+) mm/s, MAX_ACCELERATION (\d+) mm/s\^2', printed)
    assert found, printed
    for axis in ('AXIS_X', 'AXIS_Y', 'JOINT_0', 'JOINT_1'):
        within(axis, 'MAX_VELOCITY', float(found[1]))
        within(axis, 'MAX_ACCELERATION', float(found[2]))


def test_slider_limits_whose_speed_alone_takes_the_acceleration_share_are_refused(head):
    """A hundredth of PM I's slider acceleration: dJ/dt q' at full A/B speed exceeds the share."""
    mech, (v_max, a_max, j_max), _ = head
    with pytest.raises(ValueError, match='leave A/B no acceleration'):
        limits.head_limits(mech, v_max, a_max / 100, j_max)
    limits.head_limits(mech, v_max / 10, a_max / 100, j_max)  # slower, some is left
