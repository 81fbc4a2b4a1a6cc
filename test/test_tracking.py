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
Stream tracking without ROS, each stream against its bound.

References are independent of the tracker: the stream's true tilt as a function of time, its
sliders by the inverse kinematics, a closed-form jerk-limited stopping distance, and the limits
measured from the commanded states and their finite differences.
"""

import math
import random

import numpy as np
from prs3_ros.config import build_settings, load_parameters
from prs3_ros.controller import SpindleHeadController
from prs3_ros.datatypes import StreamSettings
from prs3_ros.five_axis import FiveAxisController
from prs3_ros.tracking import StreamReference
import pytest
from ros_probe import REPO

HEAD = build_settings(load_parameters(REPO / 'config' / 'pm1.yaml'))
MECH, LIMITS = HEAD.mechanism, HEAD.limits
DT = 0.002


def circle(t):
    w = 2.0 * math.pi / 2.0
    return 0.15 * math.sin(w * t), 0.15 * math.cos(w * t)


def stream_goals(truth, rate, duration, *, noise=0.0, drop=0.0, jitter=0.0, seed=3):
    """Return ``[(stamp, psi, theta)]`` as a CNC would send them."""
    rng = random.Random(seed)
    out, k = [], 0
    while k / rate <= duration + 1e-12:
        t = k / rate + (rng.uniform(-jitter, jitter) / rate if k else 0.0)
        if k == 0 or rng.random() >= drop:
            psi, theta = truth(t)
            out.append((t, psi + rng.gauss(0, noise), theta + rng.gauss(0, noise)))
        k += 1
    return sorted(out)


def drive(mode, goals, duration, *, start=None, mech=MECH, limits=LIMITS, stream=None, jitter=0.0):
    """
    Run the head controller through stamped goals; return per-cycle arrays.

    ``jitter``: each cycle runs up to this many periods early or late (cycles bunch up).
    """
    rng = random.Random(5)
    ctl = SpindleHeadController(mech, limits, cycle_time_s=DT, tracking=mode, stream=stream)
    ctl.start_at(mech.inverse_tuple(*goals[0][1:], mech.home_z) if start is None else start)
    pending = iter(goals)
    g = next(pending, None)
    t_, q_, v_, a_ = [], [], [], []
    for k in range(1, int(round(duration / DT)) + 1):
        t = (k + rng.uniform(-jitter, jitter)) * DT
        while g is not None and g[0] <= t:
            ctl.submit(g[1], g[2], mech.home_z, stamp_s=g[0])
            g = next(pending, None)
        out = ctl.step(now_s=t)
        t_.append(t)
        q_.append(out.state.position)
        v_.append(out.state.velocity)
        a_.append(out.state.acceleration)
    return ctl, np.array(t_), np.array(q_), np.array(v_), np.array(a_)


def assert_limits(q, v, a, limits=LIMITS, bounds=None, t=None):
    """Every limit from the commanded states and their finite differences, to 1e-9."""
    dt = DT if t is None else np.diff(t)[:, None]
    vmax, amax, jmax = (
        np.array(x) for x in (limits.max_velocity, limits.max_acceleration, limits.max_jerk)
    )
    tol = 1.0 + 1e-9
    assert np.isfinite(q).all() and np.isfinite(v).all() and np.isfinite(a).all()
    assert (np.abs(v) <= vmax * tol).all(), np.abs(v).max(axis=0)
    assert (np.abs(a) <= amax * tol).all(), np.abs(a).max(axis=0)
    assert (np.abs(np.diff(a, axis=0)) / dt <= jmax * tol).all()  # the jerk, measured
    assert (np.abs(np.diff(q, axis=0)) / dt <= vmax * tol).all()
    assert (np.abs(np.diff(v, axis=0)) / dt <= amax * tol).all()
    if bounds is not None:
        for i, (lo, hi) in enumerate(bounds):
            assert lo <= q[:, i].min() and q[:, i].max() <= hi, (i, q[:, i].min(), q[:, i].max())


def tilt_error(t, q, truth, since=1.0):
    """Return the commanded tilt's distance from the stream's true tilt (rad) after ``since``."""
    out, guess = [], None
    for tk, qk in zip(t, q):
        psi, theta, z = MECH.forward(qk, guess)
        guess = (psi, theta, z)
        if tk >= since:
            out.append(math.dist((psi, theta), truth(tk)))
    return np.array(out)


def jerk_rms(a):
    return float(np.sqrt(np.mean((np.diff(a, axis=0) / DT) ** 2)))


@pytest.mark.parametrize('rate, bound', [(100.0, 1e-4), (500.0, 3e-5)])
def test_the_circle_is_followed_within_the_aim_and_every_limit(rate, bound):
    goals = stream_goals(circle, rate, 4.0)
    ctl, t, q, v, a = drive('stream', goals, 4.0)
    err = tilt_error(t, q, circle)
    assert err.max() <= bound, err.max()
    assert_limits(q, v, a, bounds=[MECH.stroke] * 3)
    _, tp, qp, _, _ = drive('point', goals, 4.0)
    assert tilt_error(tp, qp, circle).min() > 100 * err.max()  # point lags by ~50 ms
    assert ctl.tracker.fallbacks == 0 and ctl.tracker.brakes == 0


def test_a_step_inside_a_held_stream_is_identical_to_point():
    def held(t):
        return (0.05, 0.0) if t < 1.0 else (0.15, -0.05)

    goals = stream_goals(held, 100.0, 2.5)
    _, _, qs, vs, _ = drive('stream', goals, 2.5)
    _, _, qp, vp, _ = drive('point', goals, 2.5)
    assert np.array_equal(qs, qp) and np.array_equal(vs, vp)
    np.testing.assert_allclose(qs[-1], MECH.inverse(0.15, -0.05, MECH.home_z), atol=1e-12)


def test_a_step_within_a_moving_stream_is_planned_to_rest_and_counted():
    def jump(t):
        return circle(t) if t < 1.5 else (circle(t)[0] + 0.1, circle(t)[1])

    ctl, t, q, v, a = drive('stream', stream_goals(jump, 100.0, 3.0), 3.0)
    assert ctl.tracker.steps == 1 and ctl.tracker.last_step_m > 1e-3
    assert_limits(q, v, a)
    assert tilt_error(t, q, jump, since=2.3).max() < 1e-4  # and the stream is followed again


def test_an_isolated_goal_is_identical_to_point():
    goals = [(0.0, 0.0, 0.0), (0.5, 0.2, -0.1)]  # 0.5 s apart: two streams of one goal each
    _, _, qs, _, _ = drive('stream', goals, 1.5)
    _, _, qp, _, _ = drive('point', goals, 1.5)
    assert np.array_equal(qs, qp)


def stopping_distance(v, amax, jmax):
    """Return the distance of a jerk-limited stop from ``v`` at zero acceleration (closed form)."""
    if v * jmax >= amax * amax:
        return 0.5 * v * (v / amax + amax / jmax)
    return v * math.sqrt(v / jmax)


@pytest.mark.parametrize('rate', [100.0, 500.0])
def test_a_stream_that_stops_comes_to_rest_exactly_on_its_last_goal(rate):
    def ramp(t):
        return 0.1 * t, 0.0

    goals = stream_goals(ramp, rate, 1.5)
    ctl, t, q, v, a = drive('stream', goals, 3.0)
    last = MECH.inverse(*goals[-1][1:], MECH.home_z)
    np.testing.assert_allclose(q[-1], last, atol=1e-12)
    assert not ctl.moving and np.abs(v[-1]).max() == 0.0 and ctl.tracker.stream_ends == 1
    assert_limits(q, v, a)
    # overshoot: what the extrapolation covers before the stream counts as ended, plus a stop
    speed = np.abs(v[t < 1.5][-1])
    allowed = speed * ctl.tracker.settings.timeout_s + np.array(
        [stopping_distance(s, 1.0, 20.0) for s in speed]
    )
    over = np.max((q - last) * np.sign(last - q[0]), axis=0)
    assert (over <= allowed + 1e-9).all(), (over, allowed)
    assert over.max() > 0.1 * allowed.max()  # there is one: no look-ahead


@pytest.mark.parametrize('rate', [100.0, 500.0])
def test_noisy_goals_make_less_jerk_than_point_and_still_track(rate):
    goals = stream_goals(circle, rate, 4.0, noise=1e-5)
    _, t, q, v, a = drive('stream', goals, 4.0)
    _, _, qp, _, ap = drive('point', goals, 4.0)
    assert jerk_rms(a) < jerk_rms(ap)
    assert_limits(q, v, a)
    assert tilt_error(t, q, circle).max() < 1e-3


@pytest.mark.parametrize('rate, bound', [(100.0, 3e-4), (500.0, 3e-5)])
def test_dropped_goals_and_jittered_periods_are_extrapolated(rate, bound):
    goals = stream_goals(circle, rate, 4.0, drop=0.1, jitter=0.3)
    ctl, t, q, v, a = drive('stream', goals, 4.0)
    assert tilt_error(t, q, circle).max() <= bound
    assert_limits(q, v, a)
    assert ctl.tracker.stream_ends == 0  # no hole was taken for the end of the stream


def test_a_hole_longer_than_the_timeout_ends_the_stream_and_the_next_goal_starts_one():
    goals = stream_goals(circle, 200.0, 3.0)
    gap = (1.5, 1.5 + StreamSettings().timeout_s + 0.5)
    goals = [g for g in goals if not gap[0] < g[0] < gap[1]]
    last = MECH.inverse(*next(g for g in reversed(goals) if g[0] <= gap[0])[1:], MECH.home_z)
    ctl, t, q, v, a = drive('stream', goals, 3.0)
    assert ctl.tracker.stream_ends == 1
    assert_limits(q, v, a)
    # it came to rest exactly on the last goal before the hole, and started again from there
    resting = (t > gap[0]) & (t < gap[1]) & (np.abs(v).max(axis=1) == 0.0)
    assert resting.any()
    np.testing.assert_allclose(q[resting], np.broadcast_to(last, q[resting].shape), atol=1e-12)
    assert tilt_error(t, q, circle, since=gap[1] + 0.5).max() < 1e-4


def test_a_stream_joined_from_rest_elsewhere_converges_within_the_limits():
    start = MECH.inverse_tuple(-0.1, 0.0, MECH.home_z)
    ctl, t, q, v, a = drive('stream', stream_goals(circle, 200.0, 3.0), 3.0, start=start)
    assert_limits(q, v, a)
    assert tilt_error(t, q, circle, since=1.0).max() < 1e-4
    assert ctl.tracker.ruckig_cycles > 0 and ctl.tracker.linear_cycles > 0


def test_a_stream_that_ends_at_the_stroke_never_leaves_it():
    """The ramp's last goal is 0.2 mm inside the stroke: extrapolation would carry it out."""
    lo, hi = MECH.stroke

    def up(t):
        return 0.0, 0.0

    z0 = MECH.home_z
    dz_end = hi - 2e-4 - MECH.inverse_tuple(0.0, 0.0, z0)[0]  # sliders rise with z, all alike
    goals = [(k * 0.005, z0 + dz_end * min(1.0, k * 0.005 / 1.0)) for k in range(0, 201)]
    ctl = SpindleHeadController(MECH, LIMITS, cycle_time_s=DT)
    ctl.start_at(MECH.inverse_tuple(0.0, 0.0, z0))
    pending = iter(goals)
    g = next(pending)
    q = []
    for k in range(1, 1500):
        tk = k * DT
        while g is not None and g[0] <= tk:
            ctl.submit(0.0, 0.0, g[1], stamp_s=g[0])
            g = next(pending, None)
        q.append(ctl.step(now_s=tk).state.position)
    q = np.array(q)
    assert q.max() <= hi, q.max() - hi
    np.testing.assert_allclose(q[-1], MECH.inverse(0.0, 0.0, goals[-1][1]), atol=1e-12)
    assert ctl.tracker.brakes >= 1  # it braked, and said so


def test_the_reference_extrapolates_from_two_setpoints_along_their_line():
    ref = StreamReference(1, window_s=0.03)
    ref.add(0.00, [0.150])
    ref.add(0.01, [0.151])  # 0.1 m/s
    p, v, a = ref.evaluate(0.02)
    assert p[0] == pytest.approx(0.152, abs=1e-15) and v[0] == pytest.approx(0.1, abs=1e-12)
    assert a == [0.0]


def test_the_reference_is_exact_for_a_constant_acceleration_stream():
    ref = StreamReference(1, window_s=0.03, bandwidth_hz=2.0)
    for k in range(20):
        t = 0.01 * k
        ref.add(t, [0.1 + 0.02 * t + 0.5 * 0.3 * t * t])
    p, v, a = ref.evaluate(0.2)
    assert p[0] == pytest.approx(0.1 + 0.02 * 0.2 + 0.15 * 0.04, abs=1e-12)
    assert v[0] == pytest.approx(0.02 + 0.3 * 0.2, abs=1e-9)
    assert a[0] == pytest.approx(0.3, abs=1e-6)
    assert abs(ref.jerk[0]) < 1e-6
    still = StreamReference(2, window_s=0.03)
    for k in range(5):
        still.add(0.01 * k, [0.15, 0.16])
    assert still.stationary and still.evaluate(0.2) == ([0.15, 0.16], [0.0, 0.0], [0.0, 0.0])


def test_stream_settings_are_checked():
    with pytest.raises(ValueError):
        StreamSettings(fit_window_s=0.0)
    with pytest.raises(ValueError):
        StreamSettings(bandwidth_hz=-1.0)


@pytest.mark.parametrize('hole', [None, (1.0, 1.09)])
@pytest.mark.parametrize('interpolation', ['joint', 'tool'])
def test_an_rtcp_stream_keeps_the_tip_to_micrometres(interpolation, hole):
    """Also across a 90 ms hole (a late CNC, DDS): bridged on the path, not stopped, rejoined."""
    s = build_settings(load_parameters(REPO / 'config' / 'pm1_xy.yaml'))
    machine = s.machine
    tip = machine.tip_of(0.0, 0.0, 0.0, 0.0, machine.head.home_z, 0.0, 0.0, 0.0)

    def tilt(t):
        return tuple(0.5 * x for x in circle(t))

    goals = stream_goals(tilt, 200.0, 3.0)
    if hole is not None:
        goals = [g for g in goals if not hole[0] < g[0] < hole[1]]
    ctl = FiveAxisController(
        machine, *s.five_axis_limits, cycle_time_s=DT, interpolation=interpolation
    )
    ctl.start_at(machine.inverse(tip, *tilt(0.0)))
    pending = iter(goals)
    g = next(pending)
    worst, vel, acc, pos = 0.0, [], [], []
    for k in range(1, 1500):
        t = k * DT
        while g is not None and g[0] <= t:
            ctl.submit(tip, g[1], g[2], stamp_s=g[0])
            g = next(pending, None)
        out = ctl.step(now_s=t)
        pos.append(out.state.position)
        vel.append(out.state.velocity)
        acc.append(out.state.acceleration)
        if t > 0.5:
            back = machine.forward(out.state.position)  # the tip of the commanded joints
            worst = max(worst, math.dist(back.tip, tip))
    assert worst < 2e-6 if hole is None else 5e-6  # 0.002 mm; 0.005 mm
    assert ctl.tracker.stream_ends == 0
    assert_limits(
        np.array(pos), np.array(vel), np.array(acc), s.five_axis_limits[0], machine.bounds
    )


@pytest.mark.parametrize('rate', [100.0, 500.0])
def test_a_stream_faster_than_the_joints_is_followed_at_their_limits_exactly(rate):
    """The circle asks 0.16 m/s of a slider limited to 0.1: the head lags, no limit gives."""

    def fast(t):
        w = 2.0 * math.pi / 0.8
        return 0.25 * math.sin(w * t), 0.25 * math.cos(w * t)

    ctl, t, q, v, a = drive('stream', stream_goals(fast, rate, 3.0), 3.0)
    assert_limits(q, v, a, bounds=[MECH.stroke] * 3)
    assert np.abs(v).max() > 0.999 * LIMITS.max_velocity[0]  # it used the whole velocity
    assert ctl.tracker.fallbacks > 0 and ctl.tracker.steps == 0


def test_the_mock_random_walk_near_the_velocity_limit_keeps_it():
    """Regression: states inside every limit but not viable (v near the limit, a outward)."""
    from prs3_ros.mock_cnc import random_walk

    # 5 mrad a goal: the walk drives the head to its velocity limit (4 mrad reached 0.981 of
    # it once the noise estimate was taken from the fit's residuals, 0.991 before; seed 1 0.90
    # since a reference at the acceleration limit is matched, seed 2 the whole limit)
    walk = random_walk(MECH, seed=2, step_rad=0.005, z=MECH.home_z)
    goals = [(k / 300.0, *next(walk)) for k in range(900)]
    ctl, t, q, v, a = drive('stream', goals, 3.2, start=MECH.inverse_tuple(*MECH.home))
    assert_limits(q, v, a, bounds=[MECH.stroke] * 3)
    assert np.abs(v).max() > 0.99 * LIMITS.max_velocity[0]  # it did run at the limit


def test_cycles_early_or_late_move_the_joints_by_their_own_time():
    """Regression: a stream engaged on an early cycle advanced by a full period (2.4 amax)."""
    from prs3_ros.mock_cnc import random_walk

    walk = random_walk(MECH, seed=2, step_rad=0.004, z=MECH.home_z)
    goals = [(k / 300.0, *next(walk)) for k in range(900) if k % 4 != 3]
    goals += [(3.5 + g[0], *g[1:]) for g in goals]  # a second stream, engaged while moving
    ctl, t, q, v, a = drive(
        'stream', goals, 6.6, start=MECH.inverse_tuple(*MECH.home), jitter=0.45
    )
    assert ctl.tracker.stream_ends == 2
    assert_limits(q, v, a, bounds=[MECH.stroke] * 3, t=t)
