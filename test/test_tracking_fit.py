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
The stream reference's fit and kinks, and the tracker's stop check, each against the test's own.

- Without kinks, jerk or window growth the reference is the least-squares quadratic of its
  window's setpoints (the newest ones within ``window_s``, at least three, at most
  ``capacity``): numpy's ``polyfit`` of the same setpoints, after every setpoint, on noisy
  streams, regular and irregular stamps, windows that slide and a capacity that cuts.
- An acceleration step is a kink: continued from the path and velocity before it when the new
  acceleration is within ``kink_accel`` (then the reference is the true stream at once), else
  the newest three setpoints' quadratic; a kink right after a kink is fitted so too.
- With a jerk estimate the reference is a cubic: evaluated anywhere, and averaged over a window,
  it is the cubic the test builds from its value at the newest setpoint and the jerk.
- The fastest stop from a state stays inside the bounds exactly when ruckig's own stop, planned
  here, does; the cheap bound that skips ruckig never says "inside" for a stop that is not.
- A stream followed to its stop is settled there once, exactly, without a jump.
"""

import math
import random

import numpy as np
from prs3_ros import tracking
from prs3_ros.datatypes import MotionLimits, SliderState, StreamSettings
from prs3_ros.tracking import StreamReference, StreamTracker, viable, VIABLE_ROUNDING
from prs3_ros.trajectory import PlanError, SliderTrajectory
import pytest
from ruckig import ControlInterface, InputParameter, Result, Ruckig, Trajectory

GAP = 1.0 / 1024.0  # a sample period whose multiples are exact in binary


# ---------------------------------------------------------------- the fit
def window_count(times, t, window_s, capacity):
    """Count the setpoints the fit holds: within the window (at least three), at most capacity."""
    inside = sum(1 for s in times if s >= t - window_s)
    return min(len(times), capacity, max(3, inside))


@pytest.mark.parametrize(
    'window_gaps, capacity, gaps',
    [
        (20, 8, (1.0,)),  # the capacity cuts the window
        (5, 128, (1.0,)),  # a short window slides
        (5.5, 128, (1.0,)),
        (3, 128, (1.0,)),  # the window holds three or fewer: three
        (40, 128, (1.0,)),
        (200, 16, (1.0,)),
        (10, 128, (1.0, 2.0, 0.5)),  # irregular stamps: the window grows and shrinks
        (12, 10, (3.0, 0.25, 1.0, 1.0)),
    ],
)
def test_the_fit_is_the_least_squares_quadratic_of_its_window(window_gaps, capacity, gaps):
    check_fit(window_gaps, capacity, gaps)
    # and by the general path alone (the one that is not the per-setpoint shortcut): setpoints
    # exactly on the window's edge (multiples of GAP) are inside it
    check_fit(window_gaps, capacity, gaps, general=True)


@pytest.mark.parametrize('noise', [1e-6, 3e-5])
def test_a_window_grown_for_noise_is_fitted_as_it_says(noise):
    """With ``max_window_s`` the window grows where the setpoints are noisy: the same check."""
    ref = check_fit(5, 128, (1.0, 1.0, 0.5), max_window_s=0.06, noise=noise, samples=250)
    assert ref.fit_window_now > 10 * GAP  # it grew


def check_fit(
    window_gaps, capacity, gaps, *, max_window_s=None, noise=1e-6, samples=90, general=False
):
    """Compare the reference with numpy's least squares after every setpoint; return it."""
    rng = np.random.default_rng(int(window_gaps * 10) + capacity)
    window_s = window_gaps * GAP
    ref = StreamReference(2, window_s=window_s, capacity=capacity, max_window_s=max_window_s)
    if general:
        ref._slide = lambda *args: False
    ref.acceleration_target = [0.02, 0.02]  # m/s^2: reached only with a longer window
    times, values = [], []
    t = 0.0
    for k in range(samples):
        t += gaps[k % len(gaps)] * GAP
        q = (
            0.15 + 0.01 * t + 0.1 * t * t + rng.normal(0.0, noise),
            0.16 - 0.02 * t + rng.normal(0.0, noise),
        )
        window_now = ref.fit_window_now  # the window this fit uses (it adapts for the next)
        ref.add(t, q)
        times.append(t)
        values.append(q)
        n = window_count(times, t, window_now, capacity)
        p, v, a = ref.evaluate(t)
        if n < 3:
            continue
        c2, c1, c0 = np.polyfit(np.array(times[-n:]) - t, np.array(values[-n:]), 2)
        np.testing.assert_allclose(p, c0, rtol=0, atol=1e-14, err_msg=f'setpoint {k}')
        np.testing.assert_allclose(v, c1, rtol=0, atol=1e-10, err_msg=f'setpoint {k}')
        np.testing.assert_allclose(a, 2.0 * c2, rtol=0, atol=1e-7, err_msg=f'setpoint {k}')
        # the noise is learnt as the newest residual's moving mean: positive, of its order
        assert all(0.0 < s < 10.0 * noise for s, _, _ in ref.standard_errors) or k < 8
    return ref


def fits_along(ref, window_gaps, gaps, *, noise, steps, samples=300, seed=0):
    """Feed a stream (its acceleration stepping at ``steps``); each setpoint's fit, as it says."""
    rng = np.random.default_rng(seed)
    ref.acceleration_target = [0.02, 0.02]
    ref.kink_jerk, ref.kink_accel = [20.0, 20.0], [KINK_ACCEL, KINK_ACCEL]
    p, v, a = np.array([0.15, 0.16]), np.array([0.01, -0.02]), np.array([0.2, 0.0])
    t, out = 0.0, []
    for k in range(samples):
        gap = gaps[k % len(gaps)] * GAP
        a = np.array(steps.get(k, a))
        p, v = p + v * gap + 0.5 * a * gap * gap, v + a * gap
        t += gap
        ref.add(t, tuple(p + rng.normal(0.0, noise, 2)))
        out.append((ref.evaluate(t + GAP), ref.fit_window_now, ref.standard_errors, ref._kind))
    return out


@pytest.mark.parametrize(
    'window_gaps, capacity, gaps',
    [
        (20, 8, (1.0,)),
        (5, 128, (1.0,)),
        (5.5, 128, (1.0,)),
        (3, 128, (1.0,)),
        (40, 128, (1.0,)),
        (200, 16, (1.0,)),
        (10, 128, (1.0, 2.0, 0.5)),
        (12, 10, (3.0, 0.25, 1.0, 1.0)),
        (1.5, 128, (1.0,)),  # the fit holds its minimum, three: each setpoint drops one
        (3.5, 128, (1.0, 1.0, 3.0)),  # a long gap takes two out of the window at once
        (2.5, 128, (1.0, 0.5, 0.5, 2.0)),
    ],
)
@pytest.mark.parametrize(
    'noise, max_window_s, steps',
    [
        (1e-6, None, {}),
        (3e-5, 0.06, {}),  # the window grows for the noise
        (0.0, None, {100: (1.0, -0.5), 180: (-0.3, 0.0)}),  # kinks, continued and free
        (1e-7, None, {100: (1.0, -0.5)}),
    ],
)
def test_the_sliding_fast_path_is_the_general_fit_bit_for_bit(
    monkeypatch, window_gaps, capacity, gaps, noise, max_window_s, steps
):
    """The per-setpoint path (the window slides by one) changes nothing but the work done."""
    taken = []
    slide = StreamReference._slide

    def counted(self, *args):
        took = slide(self, *args)
        taken.append(took)
        return took

    monkeypatch.setattr(StreamReference, '_slide', counted)

    def reference():
        return StreamReference(
            2, window_s=window_gaps * GAP, capacity=capacity, max_window_s=max_window_s
        )

    fast = fits_along(reference(), window_gaps, gaps, noise=noise, steps=steps)
    general = reference()
    general._slide = lambda *args: False  # every setpoint by the general path
    for k, (a, b) in enumerate(
        zip(fast, fits_along(general, window_gaps, gaps, noise=noise, steps=steps))
    ):
        # the fit and its kind to the bit; the standard errors, and the window grown from them,
        # to rounding
        assert (a[0], a[3]) == (b[0], b[3]), f'setpoint {k}'
        assert a[1] == pytest.approx(b[1], rel=1e-12), f'setpoint {k}'
        np.testing.assert_allclose(a[2], b[2], rtol=1e-12, atol=1e-300, err_msg=f'setpoint {k}')
    if capacity > 2 * window_gaps:  # where the capacity does not cut the window
        assert sum(taken) > 0.3 * len(fast)  # the fast path did its share


def test_a_moving_stream_that_holds_is_stationary_at_its_third_equal_setpoint():
    """``STILL_SAMPLES`` equal setpoints in a row, the first of them the last moving one."""
    ref = StreamReference(1, window_s=10 * GAP)
    t, q = 0.0, 0.15
    for _ in range(40):  # moving: the window slides, setpoint by setpoint
        t += GAP
        q += 1e-5
        ref.add(t, (q,))
    assert not ref.stationary
    ref.add(t + GAP, (q,))  # the second equal one
    assert not ref.stationary
    assert ref.kinks == 0
    ref.add(t + 2 * GAP, (q,))  # the third
    assert ref.stationary and ref.evaluate(t + 5 * GAP) == ([q], [0.0], [0.0])
    assert ref.kinks == 1  # the stop begins a stationary piece: one kink
    ref.add(t + 3 * GAP, (q,))
    assert ref.stationary and ref.kinks == 1
    for k in range(4, 20):  # on again (no kink: this reference looks for none), and a stop
        ref.add(t + k * GAP, (q + 1e-5 * (k - 3),))
    assert not ref.stationary and ref.kinks == 1
    for k in range(20, 23):
        ref.add(t + k * GAP, (q + 1e-5 * 16,))
    assert ref.stationary and ref.kinks == 2  # each stop counts


def test_a_new_reference_holds_nothing_and_a_reset_one_holds_its_point():
    """What a reference says before its first setpoint, and after a reset (its noise kept)."""
    ref = StreamReference(3, window_s=10 * GAP)
    assert len(ref) == 0 and ref.newest is None and ref.newest_t == -math.inf
    assert ref.stationary and ref.jerk == [0.0] * 3 and ref.period_s is None
    assert ref.standard_errors == [(0.0, 0.0, 0.0)] * 3
    assert ref.evaluate(1.0) == ([], [], []) and ref.predict(1.0) == []  # nothing to say
    assert ref.history_s == 0.0 and ref.bandwidth_hz == 0.0  # no past pieces, no jerk
    t, q = 0.0, [0.15, 0.16, 0.14]
    rng = random.Random(3)
    for _ in range(60):  # a noisy moving stream: the noise is learnt
        t += GAP
        q = [v + 1e-5 + rng.gauss(0.0, 1e-7) for v in q]
        ref.add(t, q)
    assert not ref.stationary and all(s > 0.0 for s, _, _ in ref.standard_errors)
    point = (0.151, 0.159, 0.141)
    noise = list(ref._sigma)
    ref.reset(t + GAP, point)
    assert len(ref) == 1 and ref.newest == point and ref.newest_t == t + GAP
    assert ref.stationary and ref.jerk == [0.0] * 3 and ref.period_s is None
    assert ref.evaluate(t + 5 * GAP) == (list(point), [0.0] * 3, [0.0] * 3)
    assert ref.predict(t + 5 * GAP) == list(point)
    # a point and a line teach the noise nothing: what was learnt stays as it was
    ref.add(t + 2 * GAP, tuple(v + 1e-5 for v in point))
    assert ref._kind == 'line' and ref._sigma == noise
    ref.reset(t + GAP, point)
    assert ref._sigma == noise
    # a stream resumed on the setpoint it held is a point there too
    ref.reset(t + 2 * GAP, point)
    assert len(ref) == 1 and ref.newest == point and ref.stationary
    ref.reset(t + GAP, point)
    # the next setpoints start a fit from the point alone, as a new reference's would
    fresh = StreamReference(3, window_s=10 * GAP)
    fresh.add(t + GAP, point)
    for k in range(2, 6):
        step = tuple(v + 1e-5 * k for v in point)
        ref.add(t + k * GAP, step)
        fresh.add(t + k * GAP, step)
        for a, b in zip(ref.evaluate(t + (k + 1) * GAP), fresh.evaluate(t + (k + 1) * GAP)):
            assert a == pytest.approx(b, rel=1e-9, abs=1e-12)  # to rounding: another origin
        assert ref.stationary == fresh.stationary and len(ref) == len(fresh)


# ---------------------------------------------------------------- kinks
KINK_ACCEL = 2.0


def stream(accelerations, samples, q0=0.15, v0=0.01):
    """
    Return ``[(t, p, v, a)]``: the acceleration ``accelerations[k]`` holds from sample k on.

    ``a`` is the acceleration that led to the sample (a step at sample k shows from k + 1 on,
    as nothing before k + 1 can tell it).
    """
    out, p, v, a = [], q0, v0, accelerations[0]
    for k in range(samples):
        out.append((k * GAP, p, v, a))
        a = accelerations.get(k, a)
        p, v = p + v * GAP + 0.5 * a * GAP * GAP, v + a * GAP
    return out


def follow(samples):
    """Feed a one-joint stream to a reference that finds kinks; its state after each setpoint."""
    ref = StreamReference(1, window_s=0.03, max_window_s=0.1)
    ref.kink_jerk = [20.0]
    ref.kink_accel = [KINK_ACCEL]
    ref.history_s = 10.0
    out = []
    for t, p, _, _ in samples:
        ref.add(t, (p,))
        pos, vel, acc = ref.evaluate(t)
        out.append((ref.kinks, pos[0], vel[0], acc[0]))
    return ref, out


def assert_true_stream(out, samples, ks):
    for k in ks:
        _, p, v, a = out[k]
        _, tp, tv, ta = samples[k]
        assert p == pytest.approx(tp, abs=1e-14), k
        assert v == pytest.approx(tv, abs=1e-12), k
        assert a == pytest.approx(ta, abs=1e-8), k


def newest_three(samples, k):
    """Return the quadratic through setpoints k-2 to k at sample k: position, velocity, accel."""
    t = np.array([s[0] for s in samples[k - 2:k + 1]]) - samples[k][0]
    c2, c1, c0 = np.polyfit(t, np.array([s[1] for s in samples[k - 2:k + 1]]), 2)
    return c0, c1, 2.0 * c2


@pytest.mark.parametrize('new_accel', [1.0, 1.99, -1.99, 0.0, -0.5])
def test_a_step_to_an_acceleration_within_kink_accel_is_continued_exactly(new_accel):
    samples = stream({0: 0.2, 40: new_accel}, 70)
    ref, out = follow(samples)
    assert ref.kinks == 1
    assert [h[0] for h in ref._history] + [ref.piece_start] == [0.0, 40 * GAP]
    # from the third setpoint on, the kink's setpoint (41) and every one after it included
    assert_true_stream(out, samples, range(3, 70))


@pytest.mark.parametrize('new_accel', [2.01, -2.01, 3.0, 40.0])
def test_a_step_beyond_kink_accel_is_the_newest_three_setpoints_quadratic(new_accel):
    samples = stream({0: 0.2, 40: new_accel}, 70)
    ref, out = follow(samples)
    assert ref.kinks == 1
    kinked = out[41]
    assert kinked[1:] == pytest.approx(newest_three(samples, 41), abs=1e-9)
    assert abs(kinked[3] - new_accel) > 0.1  # not the step's acceleration: not continued
    assert_true_stream(out, samples, range(42, 70))


def test_a_kink_right_after_a_kink_is_fitted_by_the_newest_three():
    samples = stream({0: 0.2, 40: 1.0, 41: -0.5}, 70)
    ref, out = follow(samples)
    assert [kinks for kinks, *_ in out[40:44]] == [0, 1, 2, 2]
    assert [h[0] for h in ref._history] + [ref.piece_start] == [0.0, 40 * GAP, 41 * GAP]
    assert_true_stream(out, samples, [41])  # the first: continued
    assert out[42][1:] == pytest.approx(newest_three(samples, 42), abs=1e-9)
    assert_true_stream(out, samples, range(43, 70))


def test_a_stream_that_stops_dead_is_the_newest_three_not_a_continued_reversal():
    """
    Take a velocity step to zero as the newest three setpoints' quadratic.

    A continued piece would keep the path and velocity and reverse at once (``v' = -v``); the
    newest three setpoints' quadratic has ``-v / 2`` there, and the next setpoint alike makes
    it stationary.
    """
    samples = stream({0: 0.0}, 40, v0=0.02)
    held = samples[29][1]
    samples = samples[:30] + [(k * GAP, held, 0.0, 0.0) for k in range(30, 40)]
    ref, out = follow(samples)
    assert [kinks for kinks, *_ in out[28:32]] == [0, 0, 1, 1]
    assert out[30][1:] == pytest.approx(newest_three(samples, 30), abs=1e-9)
    assert out[30][2] == pytest.approx(-0.01, abs=1e-12)
    for k in range(31, 40):
        assert out[k][1:] == (pytest.approx(held, abs=1e-15), 0.0, 0.0), k
    assert ref.stationary


# ---------------------------------------------------------------- the cubic
def cubic_setpoint(t):
    """Return the setpoint at ``t`` of a two-joint stream with the jerk (3, -0.5)."""
    return (0.15 + 0.01 * t + 0.1 * t * t + 0.5 * t**3, 0.16 - t**3 / 12.0)


def cubic_stream_reference():
    ref = StreamReference(2, window_s=0.03, bandwidth_hz=30.0, max_window_s=0.1)
    for k in range(400):
        ref.add(k * GAP, cubic_setpoint(k * GAP))
    assert ref.jerk == pytest.approx([3.0, -0.5], rel=1e-6)  # estimated: the premise
    return ref, 399 * GAP


def taylor(ref, t0, t):
    """Return the reference's cubic at ``t`` from its value at ``t0`` and its jerk."""
    p, v, a = ref.evaluate(t0)
    u = t - t0
    return (
        [pi + u * (vi + u * (0.5 * ai + u * j / 6.0)) for pi, vi, ai, j in zip(p, v, a, ref.jerk)],
        [vi + u * (ai + 0.5 * u * j) for vi, ai, j in zip(v, a, ref.jerk)],
        [ai + u * j for ai, j in zip(a, ref.jerk)],
    )


@pytest.mark.parametrize('ahead', [-0.02, -0.004, 0.003, 0.05])
def test_with_a_jerk_the_reference_is_its_cubic_anywhere(ahead):
    ref, newest = cubic_stream_reference()
    got = ref.evaluate(newest + ahead)
    want = taylor(ref, newest, newest + ahead)
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-15)
    # the prediction a setpoint is judged by (kinks, noise) is that cubic's position too
    np.testing.assert_allclose(ref.predict(newest + ahead), want[0], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize('centre, half', [(-0.01, 0.004), (0.0, 0.01), (0.02, 0.006)])
def test_with_a_jerk_the_averaged_reference_is_the_cubics_average(centre, half):
    ref, newest = cubic_stream_reference()
    t = newest + centre
    nodes, weights = np.polynomial.legendre.leggauss(4)
    mean = [np.zeros(2) for _ in range(3)]
    for x, w in zip(nodes, weights):
        for i, part in enumerate(taylor(ref, newest, t + half * x)):
            mean[i] += 0.5 * w * np.array(part)
    for got, want in zip(ref.evaluate_smoothed(t, half), mean):
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-15)


# ---------------------------------------------------------------- the stop check
LIMITS = MotionLimits((0.1,) * 3, (1.0,) * 3, (20.0,) * 3)
BOUNDS = [(0.1, 0.2)] * 3


def ruckig_stop_range(state, limits=LIMITS):
    """
    Plan the fastest stop with ruckig here; return each joint's position range, or None.

    The range is sampled at 2000 steps along the plan (ruckig 0.19's own ``position_extrema``
    is wrong for velocity stops): at an extreme the velocity is zero, so the sampling misses it
    by at most ``a dt^2 / 2``, below 1e-7 m here.
    """
    otg = Ruckig(3)
    inp = InputParameter(3)
    inp.control_interface = ControlInterface.Velocity
    inp.current_position = list(state.position)
    inp.current_velocity = list(state.velocity)
    inp.current_acceleration = list(state.acceleration)
    inp.target_velocity = [0.0] * 3
    inp.target_acceleration = [0.0] * 3
    inp.max_velocity = list(limits.max_velocity)
    inp.max_acceleration = list(limits.max_acceleration)
    inp.max_jerk = list(limits.max_jerk)
    traj = Trajectory(3)
    if otg.calculate(inp, traj) not in (Result.Working, Result.Finished):
        return None
    times = np.linspace(0.0, traj.duration, 2001)
    positions = np.array([traj.at_time(t)[0] for t in times])
    return positions.min(axis=0), positions.max(axis=0)


def test_the_stop_check_is_ruckigs_stop_and_its_shortcut_never_hides_an_overshoot():
    tracker = StreamTracker(LIMITS, BOUNDS, cycle_time_s=0.002)
    rng = random.Random(11)
    outside = inside = 0
    for _ in range(400):
        near = rng.choice((0.1, 0.2))
        position = (min(0.2, max(0.1, near + rng.uniform(-0.003, 0.003))), 0.15, 0.15)
        velocity = (rng.uniform(-0.1, 0.1), rng.uniform(-0.01, 0.01), 0.0)
        acceleration = (rng.uniform(-1.0, 1.0), 0.0, rng.uniform(-0.1, 0.1))
        state = SliderState(position, velocity, acceleration)
        found = ruckig_stop_range(state)
        if found is None:
            continue
        low, high = found
        margin = min(min(lo - 0.1, 0.2 - hi) for lo, hi in zip(low, high))
        if abs(margin) < 1e-7:
            continue  # on a bound to the sampling: either answer is right
        assert tracker.stoppable(state) is bool(margin > 0.0), (state, margin)
        outside += margin < 0.0
        inside += margin > 0.0
    assert outside > 40 and inside > 40  # both answers were asked for


@pytest.mark.parametrize('joint, where', [(0, 0.1), (1, 0.2), (2, 0.1)])
def test_a_head_at_rest_on_a_bound_can_stop_there(joint, where):
    tracker = StreamTracker(LIMITS, BOUNDS, cycle_time_s=0.002)
    position = [0.15] * 3
    position[joint] = where
    assert tracker.stoppable(SliderState(tuple(position), (0.0,) * 3, (0.0,) * 3))


@pytest.mark.parametrize('where', [0.1 - 1e-9, 0.2 + 1e-9])
def test_a_head_outside_a_bound_cannot_stop_and_says_which_joint(where):
    tracker = StreamTracker(LIMITS, BOUNDS, cycle_time_s=0.002, names=('a', 'b', 'c'))
    state = SliderState((0.15, where, 0.15), (0.0,) * 3, (0.0,) * 3)
    assert not tracker.stoppable(state)
    assert tracker._why == f'b at {where:.6g} outside [0.1, 0.2]'


def test_a_stop_past_a_bound_says_which_joint_and_where_it_would_stop():
    tracker = StreamTracker(LIMITS, BOUNDS, cycle_time_s=0.002, names=('a', 'b', 'c'))
    state = SliderState((0.15, 0.15, 0.199), (0.0, 0.0, 0.05), (0.0,) * 3)
    assert not tracker.stoppable(state)
    why = tracker._why
    assert why.startswith('c would stop at 0.2') and why.endswith(', outside [0.1, 0.2]'), why
    stop = float(why.split(' at ')[1].split(',')[0])
    assert 0.2 < stop < 0.199 + 0.05 * (0.05 / 1.0 + 1.0 / 20.0)


# ---------------------------------------------------------------- settling
def test_a_stream_that_stops_is_settled_once_exactly_on_its_last_setpoint_without_a_jump():
    dt = 0.002
    tracker = StreamTracker(LIMITS, BOUNDS, cycle_time_s=dt)
    state = SliderState((0.15,) * 3, (0.0,) * 3, (0.0,) * 3)
    q, v = 0.15, 0.0
    history = [state]
    now = 0.0
    for k in range(600):
        now = round(now + dt, 12)
        # accelerate to 20 mm/s, cruise, brake at 0.2 m/s^2 to a stop, then hold
        a = 0.2 if now < 0.1 else (-0.2 if 0.3 <= now < 0.4 else 0.0)
        q, v = q + v * dt + 0.5 * a * dt * dt, max(0.0, v + a * dt)
        if now >= 0.4:
            v = 0.0
        goal = (q, 0.15 + 0.5 * (q - 0.15), 0.15)
        if tracker.offer(now, goal) and not tracker.active:
            tracker.engage(state, now - dt)
        if tracker.active:
            out = tracker.step(now)
            assert out is not None
            state = out
            history.append(state)
    assert tracker.settles == 1 and not tracker.active
    assert state == SliderState(goal, (0.0,) * 3, (0.0,) * 3)
    for before, after in zip(history, history[1:]):
        for i in range(3):
            assert abs(after.velocity[i] - before.velocity[i]) <= 1.0 * dt * (1 + 1e-9)
            assert abs(after.acceleration[i] - before.acceleration[i]) <= 20.0 * dt * (1 + 1e-9)
    assert math.isclose(max(s.velocity[0] for s in history), 0.02, rel_tol=0.05)


# ---------------------------------------------------------------- a continued kink's errors
def test_a_continued_kinks_standard_errors_are_its_setpoints_propagated():
    """
    Position ``q``, velocity ``c1 + a gap`` and acceleration ``a = 2 (q - c0 - c1 gap) / gap^2``.

    Their derivatives by the new setpoint ``q`` are 1, ``2 / gap`` and ``2 / gap^2``: the
    standard errors per unit setpoint noise (the piece before is taken as exact).
    """
    rng = np.random.default_rng(5)
    samples = stream({0: 0.2, 40: 1.5}, 42)
    ref = StreamReference(1, window_s=0.03, max_window_s=0.1)
    ref.kink_jerk = [20.0]
    ref.kink_accel = [KINK_ACCEL]
    for t, p, _, _ in samples:
        ref.add(t, (p + rng.normal(0.0, 1e-10),))
    assert ref.kinks == 1 and ref._kind == 'kink'  # the premise: continued at the newest
    (sigma,) = ref._sigma
    assert sigma > 0.0
    ((se_p, se_v, se_a),) = ref.standard_errors
    assert se_p == pytest.approx(sigma, rel=1e-12)
    assert se_v == pytest.approx(2.0 * sigma / GAP, rel=1e-12)
    assert se_a == pytest.approx(2.0 * sigma / GAP**2, rel=1e-12)


# ---------------------------------------------------------------- viable states at the margin
def test_a_state_exactly_at_a_limit_and_its_rounding_margin_is_viable():
    """Ruckig's plans that reach a limit land a few units of the last place beyond it."""
    margin = 1.0 + VIABLE_ROUNDING
    assert viable(0.1 * margin, 0.0, 0.1, 1.0, 20.0)
    assert viable(-0.1 * margin, 0.0, 0.1, 1.0, 20.0)
    assert viable(0.0, 1.0 * margin, 0.1, 1.0, 20.0)
    assert viable(0.0, -1.0 * margin, 0.1, 1.0, 20.0)
    assert not viable(0.1 * margin * (1.0 + 1e-12), 0.0, 0.1, 1.0, 20.0)
    assert not viable(0.0, 1.0 * margin * (1.0 + 1e-12), 0.1, 1.0, 20.0)
    # velocity reached while the acceleration goes to zero: v + a |a| / (2 j)
    assert viable(0.075, 1.0, 0.1, 1.0, 20.0)  # reaches exactly 0.1
    assert not viable(0.0751, 1.0, 0.1, 1.0, 20.0)
    assert viable(-0.0751, 1.0, 0.1, 1.0, 20.0)  # braking a reverse motion


# ---------------------------------------------------------------- the joints' own frame
def run_refused(monkeypatch, refuse):
    """Track a stream engaged 3 mm off, ruckig refusing the plans ``refuse`` picks."""
    real = tracking.calculate

    def calculate(otg, inp, dofs):
        if refuse(inp):
            raise PlanError('refused by the test', reason='ruckig')
        return real(otg, inp, dofs)

    monkeypatch.setattr(tracking, 'calculate', calculate)
    tracker = StreamTracker(LIMITS, [(0.0, 1.0)] * 3, cycle_time_s=0.002)
    now = 0.0
    for _ in range(200):
        now = round(now + 0.002, 9)
        goal = (0.5 + 0.02 * math.sin(5.0 * now), 0.5, 0.5 + 0.01 * now)
        if tracker.offer(now, goal) and not tracker.active:
            tracker.engage(SliderState((0.503, 0.5, 0.5), (0.0,) * 3, (0.0,) * 3), now - 0.002)
        if tracker.active:
            assert tracker.step(now) is not None
            if tracker.brakes:
                break
    return tracker


def test_each_moving_frame_plan_refused_is_one_plan_in_the_joints_own_frame(monkeypatch):
    # the moving frame's plans have the shifted lower limits; the fallback's have none
    tracker = run_refused(monkeypatch, lambda inp: inp.min_velocity is not None)
    assert tracker.brakes == 0 and tracker.ruckig_cycles > 100
    assert tracker.fallbacks == tracker.ruckig_cycles


def test_a_fallback_ruckig_refuses_too_brakes_and_says_so(monkeypatch):
    tracker = run_refused(monkeypatch, lambda inp: True)
    assert (tracker.fallbacks, tracker.brakes) == (1, 1)
    assert tracker.last_brake == ('limits', 'no plan towards the stream: refused by the test')


# ---------------------------------------------------------------- the stream's end
def test_a_stream_is_bridged_for_exactly_its_timeout_and_ends_after():
    timeout = 0.125  # binary-exact, as the stamps below
    tracker = StreamTracker(
        LIMITS, BOUNDS, cycle_time_s=GAP, settings=StreamSettings(timeout_s=timeout)
    )
    state = SliderState((0.15,) * 3, (0.0,) * 3, (0.0,) * 3)
    for k in range(1, 50):
        t = k * GAP
        if tracker.offer(t, (0.15 + 0.01 * t,) * 3) and not tracker.active:
            tracker.engage(state, t)
        if tracker.active:
            state = tracker.step(t)
    last = 49 * GAP
    now = last
    while now < last + timeout:
        now += GAP
        assert tracker.step(now) is not None, now - last
    assert now - last == timeout  # the last cycle bridged was exactly the timeout after it
    assert tracker.stream_ends == 0
    assert tracker.step(now + GAP) is None
    assert tracker.stream_ends == 1 and not tracker.active


def test_a_window_ending_exactly_where_a_piece_starts_is_averaged_on_the_piece_before():
    """
    Average a window that ends on a piece's start on the piece before alone.

    Each piece holds from its start up to the next one's, and the next one may move otherwise
    there (a dead stop: the stationary piece starts at the last moving setpoint).
    """
    samples = stream({0: 0.0}, 40, v0=0.02)
    held = samples[29][1]
    samples = samples[:30] + [(k * GAP, held, 0.0, 0.0) for k in range(30, 40)]
    ref, _ = follow(samples)
    assert [h[0] for h in ref._history] + [ref.piece_start] == [0.0, 29 * GAP]  # the premise
    for end in (29, 28):  # on the start, and one setpoint before it
        (p,), (v,), (a,) = ref.evaluate_smoothed((end - 4) * GAP, 4 * GAP)
        assert p == pytest.approx(samples[end - 4][1], abs=1e-15)  # the cruise's mean
        assert v == pytest.approx(0.02, abs=1e-12)
        assert a == pytest.approx(0.0, abs=1e-8)
    (p,), (v,), _ = ref.evaluate_smoothed(29 * GAP, 2 * GAP)  # across it: half on each
    assert p == pytest.approx(held - 0.01 * GAP, abs=1e-15)
    assert v == pytest.approx(0.01, abs=1e-12)


# ---------------------------------------------------------------- the stop check, at its edge
@pytest.mark.parametrize(
    'limits',
    [
        MotionLimits((0.08,) * 3, (1.6,) * 3, (30.0,) * 3),  # no limit equal to 1
        MotionLimits((0.08,) * 3, (0.05,) * 3, (0.4,) * 3),  # slow: the stop takes long
    ],
)
def test_the_stop_check_decides_right_at_the_bound_however_the_state_moves(limits):
    """
    Place a state so its fastest stop ends a random fraction before or past a bound.

    Ruckig's stop is the same wherever it starts, so its extent (sampled here) places the state
    on either side of the decision: the cheap bound that skips ruckig must never say inside
    for one past it.
    """
    tracker = StreamTracker(limits, BOUNDS, cycle_time_s=0.002)
    rng = random.Random(17)
    answers = []
    v_max, a_max = limits.max_velocity[0], limits.max_acceleration[0]
    for _ in range(150):
        v = rng.uniform(-v_max, v_max)
        a = rng.uniform(-a_max, a_max)
        centre = SliderState((0.15,) * 3, (v, 0.0, 0.0), (a, 0.0, 0.0))
        found = ruckig_stop_range(centre, limits)
        if found is None:
            continue
        low, high = found[0][0], found[1][0]
        up, down = high - 0.15, 0.15 - low
        u = rng.uniform(-0.3, 0.3)
        if abs(u) < 1e-3:
            continue
        if up >= down:  # it goes furthest up: put it under the top bound
            position = 0.2 - up * (1.0 + u)
        else:
            position = 0.1 + down * (1.0 + u)
        if not 0.1 < position < 0.2:
            continue
        state = SliderState((position, 0.15, 0.15), (v, 0.0, 0.0), (a, 0.0, 0.0))
        answers.append(tracker.stoppable(state))
        assert answers[-1] is (u > 0.0), (state, u)
    assert answers.count(True) > 30 and answers.count(False) > 30


def test_a_stop_ruckig_cannot_plan_is_no_stop_and_says_why(monkeypatch):
    def refuse(otg, inp, dofs):
        raise PlanError('refused by the test', reason='ruckig')

    monkeypatch.setattr(tracking, 'calculate', refuse)
    tracker = StreamTracker(LIMITS, BOUNDS, cycle_time_s=0.002)
    near_top = SliderState((0.15, 0.15, 0.1999), (0.0, 0.0, 0.05), (0.0,) * 3)
    assert not tracker.stoppable(near_top)
    assert tracker._why == 'no stop could be planned: refused by the test'


# ---------------------------------------------------------------- late cycles and the brake
def engaged_on_a_ramp(delay_s=0.0):
    """Return a tracker that followed a 50 mm/s ramp for 0.1 s, a setpoint a cycle; the time."""
    tracker = StreamTracker(
        LIMITS, [(0.0, 1.0)] * 3, cycle_time_s=0.002, settings=StreamSettings(delay_s=delay_s)
    )
    state = SliderState((0.5,) * 3, (0.0,) * 3, (0.0,) * 3)
    now = 0.0
    for _ in range(50):
        now = round(now + 0.002, 9)
        if tracker.offer(now, (0.5 + 0.05 * now,) * 3) and not tracker.active:
            tracker.engage(state, now - 0.002)
        if tracker.active:
            state = tracker.step(now)
    return tracker, now


def sub_steps(tracker):
    """Return the sub-steps a tracker has run, whichever law ran each."""
    return tracker.linear_cycles + tracker.damped_cycles + tracker.ruckig_cycles


def test_each_cycle_is_one_sub_step_and_a_late_one_as_many_as_the_periods_it_stands_for():
    tracker, now = engaged_on_a_ramp()
    steps = sub_steps(tracker)
    assert steps == 49  # one per cycle since the engagement (the first setpoint engages)
    for late in (3, 1, 7, 2):
        for _ in range(late):  # the setpoints came on time
            t = round(now + 0.002, 9)
            tracker.offer(t, (0.5 + 0.05 * t,) * 3)
            now = t
        tracker.step(now)
        assert sub_steps(tracker) - steps == late
        steps += late


def test_a_cycle_very_late_advances_the_command_by_at_most_max_late_periods():
    tracker, now = engaged_on_a_ramp()
    before = tracker.state
    for _ in range(100):  # 0.2 s of setpoints, no cycle
        now = round(now + 0.002, 9)
        tracker.offer(now, (0.5 + 0.05 * now,) * 3)
    after = tracker.step(now)
    cap = tracking.MAX_LATE_PERIODS * 0.002
    assert sub_steps(tracker) == 49 + tracking.MAX_LATE_PERIODS
    for p0, p1, v0 in zip(before.position, after.position, before.velocity):
        assert v0 * cap < abs(p1 - p0) <= 0.1 * cap  # catching up, within the capped time


def test_a_brake_is_ruckigs_stop_stepped_by_each_cycles_own_time():
    tracker, now = engaged_on_a_ramp()
    tracker.bounds = [(0.0, tracker.state.position[0] + 1e-5)] * 3  # the stroke ends ahead
    tracker.set_limits(tracker.limits, tracker.bounds)
    twin = None
    for late in (3, 1, 2, 5, 1, 4):
        now = round(now + 0.002 * late, 9)
        tracker.offer(now, (0.5 + 0.05 * now,) * 3)
        before = tracker.state
        out = tracker.step(now)
        assert out is not None
        if twin is None:  # the first brake: planned from the command before it
            assert tracker.brakes == 1 and tracker.last_brake[0] == 'stroke'
            twin = SliderTrajectory(
                LIMITS, [(0.0, 1.0)] * 3, cycle_time_s=0.002, start=before.position
            )
            twin.reset(before.position, before.velocity, before.acceleration)
            twin.hold()
        expected = twin.step(0.002 * late)
        for part in ('position', 'velocity', 'acceleration'):
            got, want = getattr(out, part), getattr(expected, part)
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15, err_msg=part)
    assert tracker.braking or out.velocity == (0.0,) * 3


def test_the_latency_is_an_envelope_that_falls_at_latency_decay():
    """One setpoint 10 ms late, then each on time: the latency falls back at 0.05 s/s."""
    tracker, now = engaged_on_a_ramp()
    assert tracker.latency_s == pytest.approx(0.0, abs=1e-12)
    t = now + 0.002
    tracker.offer(t, (0.5 + 0.05 * t,) * 3)
    now = t + 0.010
    tracker.step(now)  # its first cycle after it came: 10 ms after its stamp
    assert tracker.latency_s == pytest.approx(0.010, abs=1e-12)
    fell = 0.0
    for _ in range(20):
        now += 0.002
        tracker.offer(now, (0.5 + 0.05 * now,) * 3)  # on time: age 0
        tracker.step(now)
        fell += 0.002 * tracking.LATENCY_DECAY
        assert tracker.latency_s == pytest.approx(0.010 - fell, abs=1e-12)


# ---------------------------------------------------------------- the loop's bandwidth
def jerk_per_noise(w, f0, f1, f2):
    """Return the jerk the linear law answers one standard error of the fit with, per noise."""
    return w**3 * f0 + 3.0 * w**2 * f1 + 3.0 * w * f2


def test_the_loop_bandwidth_is_the_full_one_unless_the_noise_jerk_would_pass_its_fraction():
    """
    Per joint the largest ``w`` whose noise jerk stays within the fraction of the jerk limit.

    Solved here with numpy's cubic roots; below the fraction at the full bandwidth it stays
    full, and it never goes below :data:`MIN_LOOP_BANDWIDTH_HZ`.
    """
    tracker = StreamTracker(LIMITS, BOUNDS, cycle_time_s=0.002)
    for k in range(40):  # a fit to take the standard-error factors from
        t = k * GAP
        tracker.offer(t, (0.15 + 0.01 * t, 0.15 - 0.02 * t, 0.15 + 0.1 * t * t))
    ref = tracker.reference
    f0, f1, f2 = ref._se_factors
    assert f0 > 0.0 and f1 > 0.0 and f2 > 0.0  # the premise
    w_full = 2.0 * math.pi * tracker.settings.bandwidth_hz
    target = tracking.NOISE_JERK_FRACTION * LIMITS.max_jerk[0]
    at_full = jerk_per_noise(w_full, f0, f1, f2)
    # just within at the full bandwidth (the formula's every term counts), above it, far above
    ref._sigma = [(1.0 - 1e-9) * target / at_full, 1.5 * target / at_full, 1e3 * target / at_full]
    got = tracker._loop_bandwidths()
    sigma = ref._sigma[1]
    roots = np.roots([f0 * sigma, 3.0 * f1 * sigma, 3.0 * f2 * sigma, -target])
    (w_mid,) = [r.real for r in roots if abs(r.imag) < 1e-9 and r.real > 0.0]
    assert got[0] == w_full
    assert got[1] == pytest.approx(w_mid, rel=1e-7) and got[1] < w_full
    assert got[2] == 2.0 * math.pi * tracking.MIN_LOOP_BANDWIDTH_HZ
    ref._sigma = [0.5 * target / at_full] * 3
    assert tracker._loop_bandwidths() == [w_full] * 3


# ---------------------------------------------------------------- counters over a run
def test_every_brake_and_every_settle_is_counted():
    """Two stops on a stationary stream (two settles), then a run into the stroke (brakes)."""
    dt = 0.002
    tracker = StreamTracker(LIMITS, [(0.1, 0.2)] * 3, cycle_time_s=dt)
    state = SliderState((0.15,) * 3, (0.0,) * 3, (0.0,) * 3)
    now, q = 0.0, 0.15
    for speed, length in ((0.01, 0.1), (0.0, 0.4), (-0.01, 0.1), (0.0, 0.4), (0.05, 1.2)):
        for _ in range(round(length / dt)):
            now = round(now + dt, 9)
            q += speed * dt
            if tracker.offer(now, (q,) * 3) and not tracker.active:
                tracker.engage(state, now - dt)
            if tracker.active:
                state = tracker.step(now) or state
        if speed == 0.0:
            assert not tracker.active and state.velocity == (0.0,) * 3  # settled
    assert tracker.settles == 2
    # each cycle whose command could not stop inside was a brake, each counted by its cause
    assert tracker.brakes == tracker.brake_causes['stroke'] > 1
    assert tracker.brake_causes['limits'] == 0
    assert all(0.1 <= p <= 0.2 for p in state.position)


# ---------------------------------------------------------------- a delay
def accel_limited_move(t, accel=0.3, speed=0.02, start=0.1, brake=0.4):
    """Return a LinuxCNC-like move at ``t``: rest, accelerate to ``speed``, cruise, brake."""
    ta = speed / accel
    u = t - start
    if u <= 0.0:
        return 0.5
    if u < ta:
        return 0.5 + 0.5 * accel * u * u
    p1 = 0.5 + 0.5 * accel * ta * ta
    if u < brake:
        return p1 + speed * (u - ta)
    w = min(u, brake + ta) - brake
    return p1 + speed * (brake - ta) + speed * w - 0.5 * accel * w * w


@pytest.mark.parametrize('delay', [0.02, 0.03])
def test_with_a_delay_the_head_follows_the_stream_that_much_later(delay):
    """
    Follow an acceleration-limited move ``delay`` late, within microns.

    Its acceleration steps (0.3 m/s^2) ramp over the averaging window (``2 h``, 20 ms at least):
    within the jerk limit, so the head stays closer to the stream ``delay`` earlier than a step
    alone would cost, never moves back, and settles exactly on the end once the delayed stream
    is at rest there.
    """
    dt = 0.002
    tracker = StreamTracker(
        LIMITS, [(0.0, 1.0)] * 3, cycle_time_s=dt, settings=StreamSettings(delay_s=delay)
    )
    state = SliderState((0.5,) * 3, (0.0,) * 3, (0.0,) * 3)
    end = accel_limited_move(10.0)
    now, worst, settled_at = 0.0, 0.0, None
    for _ in range(400):
        now = round(now + dt, 9)
        for t in (round(now - 0.001, 9), now):  # 1 kHz setpoints, on time
            if tracker.offer(t, (accel_limited_move(t),) * 3) and not tracker.active:
                tracker.engage(state, now - dt)
        if tracker.active:
            settles = tracker.settles
            state = tracker.step(now)
            if tracker.settles > settles:
                settled_at = now
        worst = max(worst, abs(state.position[0] - accel_limited_move(now - delay)))
        assert state.velocity[0] >= -1e-5, now
    assert worst < 0.3**3 / (3.0 * 20.0**2)  # a^3 / (3 j^2): what a step alone would cost
    assert state == SliderState((end,) * 3, (0.0,) * 3, (0.0,) * 3)
    stopped = 0.1 + 0.4 + 0.02 / 0.3  # the stream at rest
    assert stopped + delay <= settled_at < stopped + 3.0 * delay + 0.05


# ---------------------------------------------------------------- what a setpoint is
def offered(*points, timeout=0.125):
    """Return a fresh tracker after offering ``(t, q)`` points, and what each offer said."""
    tracker = StreamTracker(
        LIMITS, [(0.0, 1.0)] * 3, cycle_time_s=0.002, settings=StreamSettings(timeout_s=timeout)
    )
    return tracker, [tracker.offer(t, (q, 0.5, 0.5)) for t, q in points]


def test_a_second_setpoint_is_a_step_only_beyond_what_the_joints_could_travel():
    """With one setpoint there is no velocity: its slack is twice the gap at the velocity limit."""
    threshold, gap = StreamSettings().step_threshold_m, 0.125
    reach = threshold + 2.0 * gap * LIMITS.max_velocity[0]
    t0 = 1.0  # the slack is the gap's, not the stamps'
    tracker, said = offered((t0, 0.5), (t0 + gap, 0.5 + reach * (1.0 - 1e-9)))
    assert said == [False, True] and tracker.steps == 0 and len(tracker.reference) == 2
    tracker, said = offered((t0, 0.5), (t0 + gap, 0.5 - reach * (1.0 + 1e-9)))
    assert said == [False, False] and tracker.steps == 1 and len(tracker.reference) == 1
    assert tracker.last_step_m == pytest.approx(reach * 1e-9 + threshold, rel=1e-6)


def test_a_later_setpoint_is_a_step_beyond_the_threshold_from_the_prediction_alone():
    threshold, gap = StreamSettings().step_threshold_m, 1.0 / 1024.0
    line = [(k * gap, 0.5 + 0.01 * k * gap) for k in range(2)]  # 10 mm/s
    predicted = 0.5 + 0.01 * 2 * gap
    tracker, said = offered(*line, (2 * gap, predicted + threshold * (1.0 - 1e-9)))
    assert said == [False, True, True] and tracker.steps == 0
    tracker, said = offered(*line, (2 * gap, predicted - threshold * (1.0 + 1e-6)))
    assert said == [False, True, False] and tracker.steps == 1
    assert tracker.last_step_m == pytest.approx(threshold * (1.0 + 1e-6), rel=1e-9)


def test_a_setpoint_no_later_than_the_newest_or_after_the_timeout_starts_a_new_stream():
    gap = 1.0 / 1024.0
    line = [(k * gap, 0.5 + 0.01 * k * gap) for k in range(3)]
    tracker, said = offered(*line, (2 * gap, 0.5))  # the same stamp again
    assert said == [False, True, True, False] and len(tracker.reference) == 1
    tracker, said = offered(*line, (2 * gap + 0.125, 0.5 + 0.01 * (2 * gap + 0.125)))
    assert said[-1] is True and len(tracker.reference) == 4  # exactly the timeout: bridged
    tracker, said = offered(*line, (2 * gap + 0.125 + gap, 0.5))
    assert said[-1] is False and len(tracker.reference) == 1  # later: a new stream


# ---------------------------------------------------------------- the noise it learns
@pytest.mark.parametrize('noise', [1e-6, 2e-5])
def test_the_noise_learnt_from_the_residuals_is_the_setpoints_standard_deviation(noise):
    """
    Gaussian noise of a known standard deviation on a quadratic stream.

    The estimate is a moving average (each residual 20 %), so one value scatters by about a
    quarter; its mean over many setpoints is the standard deviation, not the mean absolute
    deviation (0.80 of it), which the residuals' own size is.
    """
    rng = np.random.default_rng(3)
    ref = StreamReference(1, window_s=0.03)
    seen = []
    for k in range(4000):
        t = k * GAP
        ref.add(t, (0.15 + 0.01 * t + 0.1 * t * t + rng.normal(0.0, noise),))
        if k > 500:
            seen.append(ref._sigma[0])
    assert np.mean(seen) == pytest.approx(noise, rel=0.04)


def test_the_normal_equations_of_setpoints_at_one_instant_are_refused_by_name():
    """Three setpoints at one time have no line, let alone a quadratic, through them."""
    with pytest.raises(ZeroDivisionError, match='^degenerate setpoint times$'):
        tracking._normal_inverse(3.0, 0.0, 0.0, 0.0, 0.0)
    inv = tracking._normal_inverse(3.0, 0.0, 2.0, 0.0, 2.0)  # u = -1, 0, 1
    m = np.array([[3.0, 0.0, 1.0], [0.0, 2.0, 0.0], [1.0, 0.0, 0.5]])  # basis 1, u, u^2 / 2
    np.testing.assert_allclose(np.linalg.inv(m)[np.triu_indices(3)], inv, rtol=1e-12)


# ---------------------------------------------------------------- the window's law
@pytest.mark.parametrize(
    'start, ratio',
    [(1.0, 1.5), (1.0, 1.0), (1.0, 0.7), (2.0, 0.0), (2.0, 0.5), (3.0, 1.2), (1.0, 1e4)],
)
def test_the_window_moves_half_way_to_the_one_that_brings_the_error_to_its_target(start, ratio):
    """
    Move the window half way to the one that brings the acceleration error to its target.

    The acceleration's standard error falls about as ``W^-2.5``: the window that brings it to
    its target is ``W ratio^0.4`` (the shortest where the fit is exact, ``ratio`` 0); the next
    fits use the mean of that and the present one, between ``window_s`` and ``max_window_s``.
    """
    shortest, longest = 0.01, 0.1
    ref = StreamReference(1, window_s=shortest, max_window_s=longest)
    ref.fit_window_now = start * shortest
    ref._adapt_window(ratio)
    if ratio <= 1.0 and start == 1.0:
        want = shortest  # precise enough at the shortest: it stays
    else:
        wanted = start * shortest * ratio**0.4 if ratio > 0.0 else shortest
        want = min(longest, max(shortest, 0.5 * (start * shortest + wanted)))
    assert ref.fit_window_now == pytest.approx(want, rel=1e-12)


# ---------------------------------------------------------------- kinks in noise
def noisy_stream_kinks(step_sigmas, seed, samples=600, step_at=400, noise=1e-7):
    """Feed a noisy quadratic with an acceleration step; return the first kink's sample, kinks."""
    rng = np.random.default_rng(seed)
    ref = StreamReference(1, window_s=0.03, max_window_s=0.1)
    ref.kink_jerk = [20.0]
    jump = 2.0 * step_sigmas * noise / GAP**2  # its first setpoint off by step_sigmas noises
    p, v, a = 0.15, 0.01, 0.1
    first = None
    for k in range(samples):
        ref.add(k * GAP, (p + rng.normal(0.0, noise),))
        if ref.kinks and first is None:
            first = k
        if k == step_at:
            a += jump
        p, v = p + v * GAP + 0.5 * a * GAP * GAP, v + a * GAP
    return first, ref.kinks


@pytest.mark.parametrize('seed', range(4))
def test_a_step_twelve_noises_off_is_a_kink_at_once_and_noise_alone_never(seed):
    """
    Find a step whose first setpoint is 12 noises off there, and no kink in noise alone.

    The threshold is KINK_SIGMAS (8) noises of the prediction, whose own variance (its leverage
    in setpoint variances) widens it.
    """
    assert noisy_stream_kinks(12.0, seed) == (401, 1)
    assert noisy_stream_kinks(0.0, seed, samples=3000, step_at=10**9) == (None, 0)


# ------------------------------------------------ the fit with a jerk, against numpy each setpoint
def numpy_fit(tau, values):
    """
    Return numpy's least-squares ``(c0, c1, c2)`` and their covariance per unit noise.

    The quadratic ``c0 + c1 tau + c2 tau^2 / 2``; the covariance ``(X^T X)^-1``.
    """
    x = np.stack([np.ones_like(tau), tau, 0.5 * tau * tau], axis=1)
    coef, *_ = np.linalg.lstsq(x, values, rcond=None)
    return coef, np.linalg.inv(x.T @ x)


def prediction_leverage(ref, t):
    """Return the leverage at ``t`` of the setpoints ``ref``'s fit holds, by numpy."""
    u = np.array(list(ref._times)[-ref._fit_n:]) - t
    return float(numpy_fit(u, np.zeros(len(u)))[1][0, 0])


@pytest.mark.parametrize(
    'window_gaps, gaps, jerk_noise_limit, max_window_gaps, unit, bandwidth_gap',
    [
        (8, (1.0,), math.inf, None, GAP, 30.0),  # the window slides by one: the per-setpoint path
        (8, (1.0,), 0.5, None, GAP, 30.0),  # the jerk gain cut: its noise passes the limit
        (6.5, (1.0, 2.0, 0.5), 2.0, None, GAP, 30.0),  # irregular stamps: the general path too
        (2.5, (1.0, 0.5, 0.5, 2.0), math.inf, None, GAP, 30.0),  # the minimum three
        (6, (1.0,), math.inf, 40, GAP, 30.0),  # the window grows for the noise
        (6, (1.0, 3.0), math.inf, 40, GAP, 30.0),
        (30, (1.0,), math.inf, None, 0.125, 30.0),  # a slow stream: a window of seconds
        (8, (1.0, 1.0, 2.0), math.inf, None, GAP, 250.0),  # alpha = 2 pi bw gap capped at 1
    ],
)
def test_each_fit_with_a_jerk_estimate_is_numpys_with_its_errors_noise_and_jerk(
    window_gaps, gaps, jerk_noise_limit, max_window_gaps, unit, bandwidth_gap
):
    """
    A noisy cubic stream, the jerk estimated (``bandwidth_hz``), after every setpoint.

    - The reference at the newest setpoint is numpy's least-squares quadratic of the window's
      setpoints less the estimated jerk's cubic: the quadratic fit's bias for a jerk taken out.
    - The jerk estimate moves toward the raw fit's change of acceleration over the gap by the
      gain ``alpha = min(1, 2 pi bw gap)``, cut to ``2 (limit / noise)^2`` where the noise of that
      change (``sqrt 2`` acceleration standard errors over the gap) passes ``jerk_noise_limit``.
    - The standard errors are the noise estimate times the square roots of numpy's covariance.
    - The noise estimate moves toward the newest residual over ``sqrt(1 - leverage)`` (and the
      mean absolute value of a Gaussian), by ``RESIDUAL_GAIN``.
    - With ``max_window_s`` the next window is half way to the one that would bring the worst
      acceleration standard error (the noise before this residual) to its target, as
      ``W ratio^0.4``, between ``window_s`` and ``max_window_s``.

    ``unit``: the time unit the stream's stamps are in (the same stream, slower);
    ``bandwidth_gap``: the jerk bandwidth for stamps a GAP apart (scaled with ``unit``).
    """
    bandwidth = bandwidth_gap * GAP / unit
    window_s = window_gaps * unit
    max_window_s = None if max_window_gaps is None else max_window_gaps * unit
    ref = StreamReference(2, window_s=window_s, bandwidth_hz=bandwidth, max_window_s=max_window_s)
    ref.jerk_noise_limit = [jerk_noise_limit] * 2
    target = 0.02 * (GAP / unit) ** 2  # reached by a window between the two
    ref.acceleration_target = [target] * 2
    rng = np.random.default_rng(7)
    times, values = [], []
    raw_before = None
    t, cut, checked, windows = 0.0, 0, 0, set()
    for k in range(160):
        gap = gaps[k % len(gaps)] * unit
        t += gap
        x = t * GAP / unit  # the stream's own time
        q = (
            0.15 + 0.01 * x + 0.1 * x * x + 30.0 * x**3 + rng.normal(0.0, 2e-7),
            0.16 - 0.02 * x - 20.0 * x**3 + rng.normal(0.0, 2e-7),
        )
        jerk_before, sigma_before = list(ref.jerk), list(ref._sigma)
        window_now = ref.fit_window_now
        ref.add(t, q)
        times.append(t)
        values.append(q)
        n = window_count(times, t, window_now, 128)
        if n < 3:
            continue
        if max_window_s and n <= 3:  # a fit of three has no noise to adapt the window to
            assert ref.fit_window_now == window_now, f'setpoint {k}'
        tau = np.array(times[-n:]) - t
        v = np.array(values[-n:])
        raw, cov = numpy_fit(tau, v)
        if k < 12:  # the window fills and the piece outgrows it
            raw_before = raw
            continue
        checked += 1
        where = f'setpoint {k}'
        # the jerk: the raw fit's acceleration change over the gap, by the gain, once the piece
        # has outgrown the window
        f = np.sqrt(np.diag(cov))
        alpha = min(1.0, 2.0 * math.pi * bandwidth * gap)
        for i in range(2):
            noise = math.sqrt(2.0) * f[2] * sigma_before[i] / gap
            gain = alpha
            if noise > jerk_noise_limit:
                gain = min(alpha, 2.0 * (jerk_noise_limit / noise) ** 2)
                cut += gain < alpha
            change = (raw[2, i] - raw_before[2, i]) / gap
            want = jerk_before[i] + gain * (change - jerk_before[i])
            if n == len(times):  # the window holds the whole piece: no jerk is learnt
                want = jerk_before[i]
            tol = 1e-3 * (GAP / unit) ** 3
            assert ref.jerk[i] == pytest.approx(want, rel=1e-6, abs=tol), where
        # the reference: the quadratic of the setpoints less the jerk's cubic
        jerk = np.array(ref.jerk)
        coef, _ = numpy_fit(tau, v - np.outer(tau**3 / 6.0, jerk))
        p, vel, acc = ref.evaluate(t)
        np.testing.assert_allclose(p, coef[0], rtol=0, atol=1e-13, err_msg=where)
        np.testing.assert_allclose(vel, coef[1], rtol=1e-9, atol=1e-9, err_msg=where)
        np.testing.assert_allclose(acc, coef[2], rtol=1e-7, atol=1e-6, err_msg=where)
        # the noise: the newest residual learnt (three setpoints fit exactly: nothing to learn)
        sigma = np.array(sigma_before)
        if n > 3:
            residual = np.abs(np.array(q) - coef[0])
            scale = math.sqrt(1.0 - cov[0, 0]) * tracking.GAUSS_MEAN_ABS
            sigma += tracking.RESIDUAL_GAIN * (residual / scale - sigma)
        np.testing.assert_allclose(ref._sigma, sigma, rtol=1e-8, err_msg=where)
        # the standard errors: that noise times the square roots of the covariance's diagonal
        np.testing.assert_allclose(
            ref.standard_errors, np.outer(ref._sigma, f), rtol=1e-9, err_msg=where
        )
        if max_window_s and n > 3:
            ratio = max(sg * f[2] / target for sg in sigma_before)
            half_way = 0.5 * (window_now + window_now * ratio**0.4)
            want = min(max_window_s, max(window_s, half_way))
            if ratio <= 1.0 and window_now == window_s:
                want = window_s
            assert ref.fit_window_now == pytest.approx(want, rel=1e-12), where
        windows.add(ref.fit_window_now)
        raw_before = raw
    assert checked > 140
    if jerk_noise_limit < 1.0:
        assert cut > 20  # the cut gain was exercised
    if max_window_s:  # the window moved, and not only to its bounds
        assert len(windows - {window_s, max_window_s}) > 20


@pytest.mark.parametrize(
    'step_accel, probe_reach, window_gaps',
    [
        (0.0, False, 8),
        (0.6, False, 8),
        (1.5, False, 8),
        (3.0, False, 8),
        (0.0, True, 8),
        (0.0, False, 40),  # a long window: a prediction's leverage below 1
    ],
)
def test_each_innovation_teaches_the_noise_and_finds_suspects_and_kinks_by_the_rule(
    step_accel, probe_reach, window_gaps
):
    """
    Each setpoint's deviation from the prediction, against the test's own leverage and rule.

    The prediction's variance is ``1 + h`` setpoint variances, ``h`` its leverage on the fit
    before it (numpy's ``x (X^T X)^-1 x^T``; a fit continued from a kink: ``KINK_LEVERAGE``), and
    ``x = |innovation| / sqrt(1 + h)``. The first ``KINK_MIN_SAMPLES`` innovations of the fit's
    life are a running mean of ``x``; then an innovation beyond what the kink jerk reaches over
    the gap is a suspect past ``KINK_SUSPECT_SIGMAS`` and a kink past ``KINK_SIGMAS`` (in
    standard deviations of a prediction: the mean over ``NOISE_MEAN_ABS``), and the mean moves
    by ``NOISE_GAIN`` toward ``x`` clipped at ``NOISE_CLIP`` means (or the kink jerk's reach).

    ``probe_reach``: the kink jerk set before each setpoint so that its reach is just below or
    above that setpoint's innovation (or far either side), and some setpoints five noises off:
    the reach decides suspects and the clip on both sides of it.
    """
    rng = np.random.default_rng(11)
    ref = StreamReference(2, window_s=window_gaps * GAP)
    kink_jerk = [20.0, 20.0]
    ref.kink_jerk, ref.kink_accel = list(kink_jerk), [KINK_ACCEL, KINK_ACCEL]
    p, v, a = np.array([0.15, 0.16]), np.array([0.01, -0.02]), np.array([0.2, 0.0])
    t, learnt = 0.0, 0
    mean = [0.0, 0.0]
    kinds, suspects, kinks, leverages = set(), 0, 0, []
    for k in range(240):
        gap = (1.0, 1.0, 2.0)[k % 3] * GAP
        if k == 122:  # before a long gap: the step shows at once
            a = a + np.array([step_accel, -0.5 * step_accel])
        p, v = p + v * gap + 0.5 * a * gap * gap, v + a * gap
        t += gap
        q = p + rng.normal(0.0, 1e-7, 2)
        if probe_reach and k % 7 == 3:
            q[0] += 5e-7
        q = tuple(q)
        kind = ref._kind
        judged = kind in ('free', 'kink')
        if judged:
            predicted = ref.predict(t)
            if probe_reach:  # the reach (kink_jerk gap^3 / 6) this many times the innovation
                f = (0.5, 0.95, 1.05, 1.3, 2.0, 0.9)[k % 6]
                kink_jerk = [f * abs(qi - pi) * 6.0 / gap**3 for qi, pi in zip(q, predicted)]
                ref.kink_jerk = list(kink_jerk)
            if kind == 'kink':
                h = tracking.KINK_LEVERAGE
            else:
                h = prediction_leverage(ref, t)
                leverages.append(h)
            root = math.sqrt(1.0 + h)
            learnt += 1
            expect_suspect = expect_kink = False
            for i in range(2):
                r = abs(q[i] - predicted[i])
                m = mean[i]
                if learnt <= tracking.KINK_MIN_SAMPLES:
                    mean[i] = m + (r / root - m) / learnt
                    continue
                reach = kink_jerk[i] * gap**3 / 6.0
                sd = m / tracking.NOISE_MEAN_ABS * root  # a prediction's standard deviation
                if r > reach and r > tracking.KINK_SUSPECT_SIGMAS * sd:
                    expect_suspect = True
                    expect_kink = expect_kink or r > tracking.KINK_SIGMAS * sd
                clip = max(tracking.NOISE_CLIP * m, reach / root)
                mean[i] = m + tracking.NOISE_GAIN * (min(r / root, clip) - m)
        kinks_before = ref.kinks
        ref.add(t, q)
        where = f'setpoint {k}'
        if judged:
            kinds.add(kind)
            np.testing.assert_allclose(ref._noise, mean, rtol=1e-9, err_msg=where)
            assert (ref.kinks > kinks_before) == expect_kink, where
            if not expect_kink:
                assert ref._suspect == expect_suspect, where
            suspects += expect_suspect
            kinks += expect_kink
    assert 'free' in kinds
    if window_gaps > 20:
        assert min(leverages) < 0.5
    if step_accel == 0.0:
        assert kinks == 0 and ref.kinks == 0
    else:
        assert kinks >= 1 and suspects >= 1
    if step_accel == 1.5:
        assert 'kink' in kinds  # a kink at once, continued: it judged the next setpoint


def kinds_along(values, general=False):
    """Return the fit's kind after each setpoint of ``values`` (one joint, one GAP apart)."""
    ref = StreamReference(1, window_s=8 * GAP)
    ref.kink_jerk, ref.kink_accel = [20.0], [KINK_ACCEL]
    if general:  # not the per-setpoint shortcut
        ref._slide = lambda *args: False
    out = []
    for k, q in enumerate(values):
        ref.add(k * GAP, (q,))
        out.append(ref._kind)
        # a bool, at rest exactly where every setpoint the fit holds is one value
        held = set(list(ref._values)[-ref._fit_n:])
        assert ref.stationary is (len(held) == 1), f'setpoint {k}'
    return out


def test_each_fit_is_of_the_kind_its_setpoints_allow():
    """
    What the fit is after each setpoint (the kind decides what the next one is judged by).

    A moving stream: a point, a line through two, then free quadratics; a stream that holds
    first: its two equal setpoints are a few at rest; a kink within ``kink_accel``: continued
    (``kink``), beyond it: the newest three (``few``: one of them before the new piece); both
    free again at the next.
    """
    t = np.arange(30) * GAP
    for general in (False, True):
        assert kinds_along(0.15 + 0.01 * t, general) == ['point', 'line'] + ['free'] * 28
    held = [0.15] * 3 + list(0.15 + 0.01 * t[1:28])
    assert kinds_along(held) == ['point', 'few'] + ['free'] * 28
    for new_accel, kind in ((1.5, 'kink'), (30.0, 'few')):
        values = [p for _, p, _, _ in stream({0: 0.2, 20: new_accel}, 32)]
        assert kinds_along(values) == ['point', 'line'] + ['free'] * 19 + [kind] + ['free'] * 10


@pytest.mark.parametrize('capacity, kept', [(128, 128), (1, 4), (4, 4), (9, 9)])
def test_a_reference_keeps_its_capacity_of_setpoints_and_at_least_four(capacity, kept):
    ref = StreamReference(1, window_s=1.0, capacity=capacity)
    for k in range(200):
        ref.add(k * GAP, (0.15 + 1e-5 * k,))
    assert len(ref) == kept
    default = StreamReference(1, window_s=1.0)
    for k in range(200):
        default.add(k * GAP, (0.15 + 1e-5 * k,))
    assert len(default) == 128


@pytest.mark.parametrize('kind', [list, np.array])
def test_setpoints_of_any_sequence_are_kept_as_tuples_of_floats(kind):
    """A tuple is taken as it is (the controller's own, of floats); anything else is made one."""
    ref = StreamReference(2, window_s=8 * GAP)
    for k in range(6):
        q = kind([0.15 + 1e-5 * k, np.float32(0.16)])
        ref.add(k * GAP, q)
        assert type(ref.newest) is tuple and all(type(v) is float for v in ref.newest)
        assert ref.newest == (0.15 + 1e-5 * k, float(np.float32(0.16)))
    assert not ref.stationary


def test_a_jerk_estimate_switched_off_is_dropped_at_once_and_the_fit_is_plain_again():
    """``bandwidth_hz`` 0 means no jerk estimate: the one held goes, not only its updates."""
    ref, newest = cubic_stream_reference()
    ref.bandwidth_hz = 0.0
    assert ref.jerk == [0.0, 0.0]
    times = [k * GAP for k in range(440)]
    for t in times[400:]:
        ref.add(t, cubic_setpoint(t))
        assert ref.jerk == [0.0, 0.0]
    n = window_count(times, times[-1], ref.fit_window_now, 128)
    window = times[-n:]
    values = np.array([cubic_setpoint(t) for t in window])
    want, _ = numpy_fit(np.array(window) - times[-1], values)
    p, v, a = ref.evaluate(times[-1])
    np.testing.assert_allclose(p, want[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(a, want[2], rtol=1e-6)
    # the tracker's settings switch it off so too
    tracker = StreamTracker(LIMITS, BOUNDS, cycle_time_s=0.002)
    tracker.reference.bandwidth_hz = 30.0
    tracker.reference.jerk = [1.0, 2.0, 3.0]
    tracker.set_settings(StreamSettings(jerk_bandwidth_hz=0.0))
    assert tracker.reference.bandwidth_hz == 0.0 and tracker.reference.jerk == [0.0] * 3


def learnt_reference(samples=80):
    """Return a one-joint reference that has learnt its noise (1e-7) on a moving stream."""
    rng = np.random.default_rng(5)
    ref = StreamReference(1, window_s=8 * GAP)
    ref.kink_jerk, ref.kink_accel = [20.0], [KINK_ACCEL]
    for k in range(samples):
        t = k * GAP
        ref.add(t, (0.15 + 0.01 * t + 0.1 * t * t + rng.normal(0.0, 1e-7),))
    return ref, (samples - 1) * GAP


def deviating(ref, t, sigmas):
    """Return the setpoint at ``t`` that many of a prediction's standard deviations off it."""
    root = math.sqrt(1.0 + prediction_leverage(ref, t))
    sd = ref._noise[0] / tracking.NOISE_MEAN_ABS * root
    return (ref.predict(t)[0] + sigmas * sd,)


@pytest.mark.parametrize('suspects', [0, 1, 2, 3, 5])
def test_a_kink_begins_at_the_first_of_the_suspects_before_it_as_many_as_kink_backtrack(suspects):
    """
    Setpoints 5 deviations off are suspects (counted in a row); one 30 off is a kink.

    Its piece begins at the setpoint before the first suspect (``KINK_BACKTRACK`` of them at most):
    with suspects before it, the new piece is fitted freely from there (numpy's quadratic of
    its setpoints); without, the kink's own two (continued, or the newest three).
    """
    ref, t = learnt_reference()
    for k in range(suspects):
        t += GAP
        ref.add(t, deviating(ref, t, 5.0))
        assert ref._suspect and ref._suspects == k + 1 and ref.kinks == 0
    t += GAP
    ref.add(t, deviating(ref, t, 30.0))
    assert ref.kinks == 1 and ref._suspects == 0
    back = min(suspects, tracking.KINK_BACKTRACK)
    assert ref._piece_n == 2 + back
    if back:
        assert ref._kind == 'free' and ref._fit_n == 2 + back
        times = np.array(list(ref._times)[-(2 + back):]) - t
        values = np.array(list(ref._values)[-(2 + back):])
        want, _ = numpy_fit(times, values)
        p, v, a = ref.evaluate(t)
        np.testing.assert_allclose([p[0], v[0], a[0]], want[:, 0], rtol=1e-6, atol=1e-12)
    else:
        assert ref._kind in ('kink', 'few')


def test_in_a_young_piece_a_second_suspect_in_a_row_is_a_kink():
    """
    A piece younger than ``YOUNG_PIECE`` whose setpoints keep deviating began on a spread step.

    LinuxCNC's planner ends an acceleration over three periods: the kink's piece began on the
    ramp, and its fit missed every next setpoint by 5-7 of a young fit's (wide) prediction
    deviations, never the kink's 8, while its acceleration decayed setpoint by setpoint. The
    second suspect in a row starts the piece again, at the setpoint before the first; on an
    older piece suspects in a row stay suspects (the test above).
    """
    ref, t = learnt_reference()
    t += GAP
    ref.add(t, deviating(ref, t, 30.0))
    assert ref.kinks == 1
    for _ in range(2):  # on the new piece's prediction: a free fit of three, then four
        t += GAP
        ref.add(t, deviating(ref, t, 0.0))
    assert ref._kind == 'free' and ref._piece_n == 4 < tracking.YOUNG_PIECE
    t += GAP
    ref.add(t, deviating(ref, t, 5.0))
    assert ref._suspect and ref._suspects == 1 and ref.kinks == 1
    t += GAP
    ref.add(t, deviating(ref, t, 5.0))
    assert ref.kinks == 2 and ref._suspects == 0
    assert ref._piece_n == 3 and ref._kind == 'free'


def test_a_piece_of_young_piece_setpoints_is_old_for_the_second_suspect():
    """
    The rule's bound: a second suspect on a piece of ``YOUNG_PIECE`` setpoints stays a suspect.

    One fewer, and it is a kink (the young piece of the test above).
    """
    for grown, kink in ((tracking.YOUNG_PIECE - 2, True), (tracking.YOUNG_PIECE - 1, False)):
        ref, t = learnt_reference()
        t += GAP
        ref.add(t, deviating(ref, t, 30.0))
        while ref._piece_n < grown:
            t += GAP
            ref.add(t, deviating(ref, t, 0.0))
        assert ref.kinks == 1 and ref._piece_n == grown
        for _ in range(2):
            t += GAP
            ref.add(t, deviating(ref, t, 5.0))
        assert ref.kinks == (2 if kink else 1), grown
        assert ref._suspects == (0 if kink else 2), grown


def test_a_reduced_bandwidth_goes_full_for_an_error_beyond_its_fits_noise():
    """
    Per joint, the full bandwidth where the error is beyond ``SIGNAL_SIGMAS`` standard errors.

    ``_signal_bandwidths``: where one of the error's position, velocity or acceleration is
    beyond that many of its own standard error, strictly.
    """
    tracker = StreamTracker(LIMITS, BOUNDS, cycle_time_s=0.002)
    full = tracker._full_bandwidths[0]
    reduced = [0.25 * full, 0.5 * full, full]
    se = (0.25, 0.5, 2.0)  # of the position, the velocity, the acceleration

    class Fit:
        standard_errors = [se] * 3

    tracker.reference = Fit()
    k = tracking.SIGNAL_SIGMAS
    zero = [0.0] * 3
    # within the noise: each joint keeps what it had (the third its full one)
    assert tracker._signal_bandwidths(zero, zero, zero, reduced) == reduced
    for part in range(3):  # one of position, velocity, acceleration on the first joint

        def error(x):
            return [[x, 0.0, 0.0] if j == part else zero for j in range(3)]

        # exactly at the bound: still noise; beyond it, either sign, the full bandwidth
        assert tracker._signal_bandwidths(*error(k * se[part]), reduced) == reduced, part
        assert tracker._signal_bandwidths(*error(-1.01 * k * se[part]), reduced) == [
            full, 0.5 * full, full
        ], part
        # a joint's own standard error times the sigmas, not over them: 3 is beyond 4 x 0.25
        # and 4 x 0.5, below 4 / 0.25 and 4 / 0.5; below 4 x 2, beyond 4 / 2
        beyond = tracker._signal_bandwidths(*error(3.0), reduced)
        assert beyond == ([full, 0.5 * full, full] if part < 2 else reduced), part


def test_a_kink_right_after_a_reset_has_no_suspects_before_it():
    """A reset stream's first fits (a point, a line) are judged by nothing: no suspects."""
    ref, t = learnt_reference()
    ref.reset(t + GAP, (0.2,))
    for k in range(2, 4):  # the line, then the first free fit
        ref.add(t + k * GAP, (0.2 + 1e-5 * (k - 1),))
    assert ref._kind == 'free' and ref._suspects == 0
    t += 4 * GAP
    ref.add(t, deviating(ref, t, 200.0))  # its fourth setpoint: a kink at once
    assert ref.kinks == 1 and ref._piece_n == 2  # nothing to backtrack to


def test_a_kink_just_after_a_stop_backtracks_no_further_than_the_stop():
    """
    A slow stream stops: its held setpoints deviate (suspects) and begin a stationary piece.

    Moving on at once, the next setpoint is a kink with two suspects before it, but the piece
    that began at the stop holds three setpoints: the new one begins at the last of them.
    """
    rng = np.random.default_rng(5)
    ref = StreamReference(1, window_s=8 * GAP)
    ref.kink_jerk, ref.kink_accel = [20.0], [KINK_ACCEL]
    q = 0.15
    for k in range(80):
        q += 7e-4 * GAP
        ref.add(k * GAP, (q + rng.normal(0.0, 1e-7),))
    held, t = ref.newest, 79 * GAP
    for _ in range(2):
        t += GAP
        ref.add(t, held)
    assert ref.kinks == 1 and ref._piece_n == tracking.STILL_SAMPLES and ref.stationary
    assert ref._suspects == 2  # the premise: both held setpoints deviated
    ref.add(t + GAP, (held[0] + 2e-5,))
    assert ref.kinks == 2 and ref._piece_n == 3  # the new piece: the last held one, on
    assert ref._kind == 'free' and not ref.stationary
