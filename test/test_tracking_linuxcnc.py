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
The stream tracker on what a real CNC streams: LinuxCNC's recorded servo setpoints (1 kHz).

LinuxCNC 2.9 limits acceleration, not jerk: its setpoints start from rest, stop, dwell, reverse
and end in a rapid with an acceleration step at every segment's start and end. Each is to be
followed as the stream it is (no re-plan to rest, no step, no stream end), within the lag that a
jerk-limited follower cannot avoid at an acceleration step (``bench/replay.py``'s
:func:`lag_bounds`: ``2 da^3 / (3 j^2)`` per joint), within every limit, and at rest exactly on
the setpoint where the stream stops. The replay (``bench/replay.py``) feeds the recordings to the
controller the node builds from ``config/pm1.yaml`` / ``config/pm1_xy.yaml``, stamped by sample
index; the reference pose is LinuxCNC's own setpoint at each cycle's time. Also, against a direct
least-squares solve: the running-sum fit is the fit.
"""

from dataclasses import replace
import math
import random

import numpy as np
from prs3_ros.linuxcnc import linuxcnc_missing
from prs3_ros.tracking import StreamReference
import pytest
from ros_probe import REPO
from scripts_under_test import load_script


replay = load_script('replay', 'bench/replay.py')


def held(r):
    """Tell whether every commanded joint state kept every limit and bound (finite too)."""
    use = r.use
    return use['finite'] and use['bounds'] and max(use['v'], use['a'], use['j']) <= 1.0 + 1e-9


class PlanCounter:
    """Counts the rest-to-rest plans a controller makes once the stream has started."""

    def __init__(self):
        self.plans = 0

    def __call__(self, ctl):
        plan = ctl.joints.plan

        def counted(target):
            self.plans += 1
            return plan(target)

        ctl.joints.plan = counted


# ---------------------------------------------------------------------- the fit
def least_squares_errors(ref, dofs):
    """Return the fit's coefficients' worst relative distance from numpy's lstsq, same window."""
    n = ref._fit_n
    if n < 3 or ref._kind not in ('free', 'few') or ref.stationary:
        return None
    times = np.array(list(ref._times)[-n:])
    values = np.array(list(ref._values)[-n:])
    tau = times - times[-1]
    span = -tau[0]
    x = np.stack([np.ones(n), tau, 0.5 * tau**2], axis=1)
    worst = 0.0
    for j in range(dofs):
        d = values[:, j] - values[-1, j]
        c, *_ = np.linalg.lstsq(x, d, rcond=None)
        c[0] += values[-1, j]
        fit = np.array(ref._raw[j])
        spread = max(float(np.ptp(d)), 1e-300)
        # the velocity and acceleration relative to themselves, or to what the data's spread
        # over the window makes of them where they are nearly zero; the position to itself
        scale = np.array([abs(c[0]), spread / span, spread / span**2])
        err = np.abs(fit - c) / np.maximum(np.abs(c), scale)
        err[0] = abs(fit[0] - c[0]) / abs(c[0])
        worst = max(worst, float(err.max()))
    return worst


def streams():
    rng = random.Random(4)

    def smooth(rate, duration, *, jitter=0.0, noise=0.0, t0=0.0):
        out = []
        for k in range(int(duration * rate)):
            t = t0 + (k + (rng.uniform(-jitter, jitter) if k else 0.0)) / rate
            out.append(
                (
                    t,
                    (
                        0.15 + 0.012 * math.sin(3.0 * t) + rng.gauss(0.0, noise),
                        0.16 + 0.01 * math.cos(2.0 * t),
                        0.14 + 0.005 * t,
                    ),
                )
            )
        return out

    def piecewise(rate, duration, *, t0=0.0):
        out, p, v, a = [], np.zeros(3), np.zeros(3), np.zeros(3)
        for k in range(int(duration * rate)):
            if k % 137 == 0:  # an acceleration step every 137 setpoints
                a = np.array([rng.uniform(-0.3, 0.3) for _ in range(3)])
            p, v = p + v / rate + 0.5 * a / rate**2, v + a / rate
            out.append((t0 + k / rate, tuple(np.round(0.15 + p, 9))))  # nm quantised
        return out

    return {
        '1 kHz circle': smooth(1000.0, 2.0),
        '1 kHz, jittered and noisy': smooth(1000.0, 2.0, jitter=0.3, noise=1e-7),
        '100 Hz, jittered': smooth(100.0, 4.0, jitter=0.3),
        '1 kHz, acceleration steps': piecewise(1000.0, 3.0),
        '1 kHz at t = 1e5 s': smooth(1000.0, 1.0, t0=1e5),
        'steps at t = 1e5 s': piecewise(1000.0, 2.0, t0=1e5),
    }


@pytest.mark.parametrize('name', list(streams()))
def test_the_running_sum_fit_is_the_least_squares_fit_of_its_window(name):
    """Independent reference: numpy's lstsq on the same setpoints (the old direct solve: 8e-13)."""
    ref = StreamReference(3, window_s=0.03, max_window_s=0.1, bandwidth_hz=2.0)
    ref.kink_jerk = [20.0] * 3  # as the tracker sets them (config/pm1.yaml's jerk limit)
    ref.acceleration_target = [1e-3] * 3
    ref.jerk_noise_limit = [0.6] * 3
    worst, fits = 0.0, 0
    for k, (t, q) in enumerate(streams()[name]):
        ref.reset(t, q) if k == 0 else ref.add(t, q)
        err = least_squares_errors(ref, 3)
        if err is not None:
            worst, fits = max(worst, err), fits + 1
    assert fits > 0.8 * len(streams()[name])  # nearly every setpoint was checked
    assert worst < 1e-11, worst


def test_a_start_from_rest_is_a_kink_and_the_reference_has_the_acceleration_at_once():
    ref = StreamReference(1, window_s=0.03, bandwidth_hz=2.0)
    ref.kink_jerk = [20.0]
    ref.reset(0.0, [0.15])
    for k in range(1, 200):  # a CNC at rest streams its setpoint
        ref.add(k * 1e-3, [0.15])
    assert ref.stationary
    a = 0.2
    for k in range(1, 4):  # then accelerates at 0.2 m/s^2 (no jerk limit in the CNC)
        ref.add(0.199 + k * 1e-3, [0.15 + 0.5 * a * (k * 1e-3) ** 2])
        p, v, acc = ref.evaluate(0.199 + k * 1e-3)
        # reference: the setpoint's own path, from its first setpoint on
        assert acc[0] == pytest.approx(a, rel=1e-6) and v[0] == pytest.approx(a * k * 1e-3)
    assert ref.kinks == 1
    # a 30 ms quadratic fit across the start (the old reference) had 0.017 m/s^2 here


@pytest.mark.parametrize('rate', [100.0, 500.0])
def test_setpoint_noise_is_not_taken_for_kinks(rate):
    """1e-5 rad of noise on a circle: the noise is learnt, the threshold rises above it."""
    rng = random.Random(1)
    ref = StreamReference(3, window_s=0.03, max_window_s=0.1, bandwidth_hz=2.0)
    ref.kink_jerk = [20.0] * 3
    for k in range(int(4 * rate)):
        t = k / rate
        q = [0.15 + 0.01 * math.sin(math.pi * t + i) + rng.gauss(0, 1.2e-6) for i in range(3)]
        ref.reset(t, q) if k == 0 else ref.add(t, q)
    assert ref.kinks == 0
    sigma = np.array(ref._sigma)
    assert np.all((0.5e-6 < sigma) & (sigma < 3e-6)), sigma  # the noise it was given: 1.2e-6


# ---------------------------------------------------------------------- LinuxCNC's programs
@pytest.fixture(scope='module')
def lines():
    """Replay the straight-moves program (head mode, 500 Hz), counting its plans."""
    counter = PlanCounter()
    r = replay.replay('lines', on_controller=counter)
    return r, counter


def test_lines_every_transition_is_followed_as_the_stream_it_is(lines):
    """G61 stops, reversals, a 0.5 s dwell, a blended corner, a Z move, the final G0."""
    r, counter = lines
    assert held(r)
    kinds = set(r.by_kind())
    assert {'start', 'accel step', 'reversal', 'stop', 'rapid', 'rest'} <= kinds
    # never re-planned to rest, no step, no stream end: the dwell's stationary stretch is the
    # same stream; it was followed to rest on the setpoint (settles) and joined again from there
    assert counter.plans == 0
    assert r.counters['steps'] == 0 and r.counters['stream_ends'] == 0
    assert r.counters['settles'] >= 2 and r.counters['brakes'] == 0
    assert r.final_error_m <= 1e-12 and r.at_rest
    # the old tracker: 3.6e-3 rad (the dwell's stop), 1.2e-3 at the start, 1.6e-3 at steps
    assert r.tilt_error.max() <= 1.5e-4, r.peak()
    for t, kind, measured, bound in r.event_ratios():
        assert measured <= 2.0 * bound, (t, kind, measured, bound)


def test_lines_stream_is_far_below_point(lines):
    r, _ = lines
    point = replay.replay('lines', tracking='point')
    assert held(point)
    assert point.tilt_error.max() > 20.0 * r.tilt_error.max()
    assert np.sqrt(np.mean(point.tilt_error**2)) > 20.0 * np.sqrt(np.mean(r.tilt_error**2))


@pytest.mark.parametrize('rate', [500.0, 1000.0])
def test_short_moves_are_followed_without_a_swing_and_with_a_delay_within_1e4_rad(rate):
    """
    ``steps.ngc``: moves of 0.02 to 2 degrees under G61, three acceleration steps 14-140 ms apart.

    The second step of a move (its acceleration reversing at the middle) comes while the first is
    still being caught up. The time-optimal catch-up met it with its own acceleration above the
    stream's, and steps in a row swung the command further each time: 6.1e-3 rad at 500 Hz (a
    slider 675 um off a stream moving 100 um). The damped law takes those errors: 2.1e-3 rad
    (500 Hz) and 2.5e-3 (1 kHz), 1.16 and 1.11 times the time-optimal follower's lag over each run
    of steps (:func:`lag_runs`), which no formula of one step says: up to 6 and 7 times a step's
    own bound alone. With ``stream.delay_s`` 20 ms each step is a ramp the jerk follows.
    """
    causal = replay.replay('steps', rate_hz=rate)
    assert held(causal), causal.use
    assert causal.counters['steps'] == 0 and causal.counters['stream_ends'] == 0
    assert causal.counters['brakes'] == 0
    assert causal.final_error_m <= 1e-12 and causal.at_rest
    assert causal.counters['damped'] > causal.counters['ruckig']
    assert causal.tilt_error.max() <= 3e-3, causal.peak()
    runs = causal.run_ratios()
    assert runs
    for t, kinds, measured, bound in runs:
        assert measured <= 1.3 * bound, (t, kinds, measured, bound)
    delayed = replay.replay('steps', rate_hz=rate, delay_s=0.02)
    assert held(delayed), delayed.use
    assert delayed.counters['steps'] == 0 and delayed.counters['stream_ends'] == 0
    assert delayed.final_error_m <= 1e-12 and delayed.at_rest
    assert delayed.tilt_error.max() <= 1e-4, delayed.peak()
    # a re-plan to rest at every setpoint is far behind
    point = replay.replay('steps', rate_hz=rate, tracking='point')
    assert held(point)
    assert point.tilt_error.max() > 20.0 * delayed.tilt_error.max()


@pytest.mark.parametrize('rate', [500.0, 1000.0])
def test_the_cone_is_followed_within_1e4_rad(rate):
    r = replay.replay('cone', rate_hz=rate)
    assert held(r)
    assert r.tilt_error.max() <= 1e-4, r.peak()  # the old tracker: 1.1e-3 (reversals, steps)
    assert r.counters['steps'] == 0 and r.counters['stream_ends'] == 0
    assert r.final_error_m <= 1e-12 and r.at_rest


def test_with_a_delay_the_rtcp_tip_is_held_within_a_hundredth_of_a_millimetre():
    """Five-axis (head_xy: every joint is the node's), ``stream.delay_s`` 20 ms (README's rule)."""
    r = replay.replay('rtcp', delay_s=0.02)
    assert held(r)
    assert r.tip_error.max() <= 1e-5, r.peak(r.tip_error)  # the old tracker: 0.24 mm
    assert r.tilt_error.max() <= 1e-4, r.peak()
    assert r.counters['steps'] == 0 and r.counters['stream_ends'] == 0
    assert r.final_error_m <= 1e-12 and r.at_rest


@pytest.mark.parametrize('name', ['cone', 'chamfer'])
def test_setpoints_in_halsampler_bursts_with_a_delay_keep_every_limit(name):
    """
    As over DDS: the setpoints arrive in 10 ms bursts, 1 ms late; ``stream.delay_s`` 20 ms.

    The jerk is judged as a drive differentiating the commanded velocities sees it, too: the
    averaged stream's own end of each cycle had made commands whose velocities differenced to
    1.02-1.13 times the jerk limit over DDS, while their accelerations kept it. The averaging
    window ends where the setpoints are known (its half-width the delay less their age): with
    the window's newest 11 ms extrapolated the chamfer's tip was 0.13 mm off.
    """
    r = replay.replay(name, delay_s=0.02, batch_s=0.01, latency_s=0.001)
    assert held(r), r.use
    assert r.counters['steps'] == 0 and r.counters['stream_ends'] == 0
    assert r.final_error_m <= 1e-12 and r.at_rest
    assert r.tilt_error.max() <= 1e-4, r.peak()
    if name == 'chamfer':
        assert r.tip_error.max() <= 1e-5, r.peak(r.tip_error)


@pytest.mark.parametrize('tracking', ['point', 'stream'])
def test_helical_five_axis_arcs_keep_every_joints_jerk_at_the_servo_rate(tracking):
    """
    ``helix.ngc`` at 1 kHz: every joint starts, stops and reverses with the tip and the tilt.

    A tool-space plan bounds each tool coordinate's jerk; a slider's is the sum of their shares:
    under point tracking (a plan per setpoint) a slider had been commanded 1.12 times its jerk
    limit, before the plans were checked against the joints' jerk too.
    """
    r = replay.replay('helix', rate_hz=1000.0, tracking=tracking)
    assert held(r), r.use
    assert r.final_error_m <= 1e-12 and r.at_rest
    if tracking == 'stream':
        assert r.counters['steps'] == 0 and r.counters['stream_ends'] == 0
        assert r.tilt_error.max() <= 1e-4, r.peak()


@pytest.mark.parametrize('name', ['indexing', 'corners'])
def test_a_job_of_positioning_and_short_moves_is_followed_as_the_aims_say(name):
    """
    Two programs written after the tracker was tuned, run once each to judge it by the aims.

    ``indexing.ngc`` (head): G0 positioning, Z plunges and a dwell under G61, 0.3 degree nudges, a
    blended zigzag, slow and fast sweeps. ``corners.ngc`` (head_xy): a square under G61 with the
    tilt turned at rest at three corners, then circles blended at a tilt. Measured when they were
    added: every transition judged (those whose lag bound is at least a fifth of the program's
    largest) within 1.4 (indexing) and 1.01 (corners) times its bound; ``point``
    34 and 39 times the stream's largest error; with the delay 4.4e-5 and 4.1e-5 rad, the corners'
    tip within 0.0063 mm.
    """
    r = replay.replay(name)
    assert held(r), r.use
    assert r.counters['steps'] == 0 and r.counters['stream_ends'] == 0
    assert r.counters['brakes'] == 0
    assert r.final_error_m <= 1e-12 and r.at_rest
    ratios = r.event_ratios()
    assert len(ratios) >= 10  # the programs' transitions were found and judged
    for t, kind, measured, bound in ratios:
        assert measured <= 2.0 * bound, (t, kind, measured, bound)
    point = replay.replay(name, tracking='point')
    assert held(point), point.use
    assert point.tilt_error.max() > 20.0 * r.tilt_error.max()
    delayed = replay.replay(name, delay_s=0.02)
    assert held(delayed), delayed.use
    assert delayed.final_error_m <= 1e-12 and delayed.at_rest
    assert delayed.tilt_error.max() <= 1e-4, delayed.peak()
    if name == 'corners':
        assert delayed.tip_error.max() <= 1e-5, delayed.peak(delayed.tip_error)


def test_a_tilted_pocket_is_followed_and_point_keeps_the_joints_jerk_across_its_replans():
    """
    A tilted pocket (head_xy), written with the judge of ``bench/replay.py``.

    ``pocket.ngc``: squares blended under G64 at a constant tilt, the tilt's end blended into a
    G0 retract. In ``point`` tool interpolation re-plans at every goal, and each plan's joint
    jerks were checked, not the one across its start: where the tilt decelerated into the
    retract a slider went to 1.031 times its jerk limit (500 Hz; 1.047 in a longer pocket). The
    stream's largest error is the lag at that blend, 0.89 of its bound; ``point`` is only 7.8
    times it, as the tilt stays constant for most of the program (the issue's 20 times is not
    reached here).
    """
    point = replay.replay('pocket', tracking='point')
    assert held(point), point.use
    assert point.final_error_m <= 1e-12 and point.at_rest
    r = replay.replay('pocket')
    assert held(r), r.use
    assert r.counters['steps'] == 0 and r.counters['stream_ends'] == 0
    assert r.counters['brakes'] == 0
    assert r.final_error_m <= 1e-12 and r.at_rest
    for t, kind, measured, bound in r.event_ratios():
        assert measured <= 2.0 * bound, (t, kind, measured, bound)
    assert point.tilt_error.max() > 5.0 * r.tilt_error.max()
    delayed = replay.replay('pocket', delay_s=0.02)
    assert held(delayed), delayed.use
    assert delayed.tilt_error.max() <= 1e-4, delayed.peak()
    assert delayed.tip_error.max() <= 1e-5, delayed.peak(delayed.tip_error)


# ---------------------------------------------------------------------- a profile built here
def profile(spread=()):
    """
    Return X Y Z A B setpoints (mm, degrees) at 1 kHz, as LinuxCNC's planner would make them.

    Constant accelerations of 100 deg/s^2 switched on and off within one period: a start from
    rest, a stop, a 0.5 s dwell, a move the other way that reverses through zero velocity on a
    constant acceleration, both axes at once, and a last move at the A/B velocity limit
    (23 deg/s, a rapid), each ending at rest; quantised to 1e-6 deg as halsampler prints.
    ``spread``: the fractions of the old acceleration left in each of the first periods after
    a switch (LinuxCNC's planner, reaching a segment's velocity, takes 100 deg/s^2 to 0 over
    three periods: 91, 51, 8 deg/s^2).
    """
    acc = 100.0
    # (duration s, A acceleration, B acceleration) in deg/s^2
    phases = [
        (0.3, 0.0, 0.0),
        (0.15, acc, 0.0),
        (0.3, 0.0, 0.0),
        (0.15, -acc, 0.0),
        (0.5, 0.0, 0.0),  # the dwell
        (0.15, -acc, -acc),
        (0.2, 0.0, 0.0),
        (0.3, acc, acc),  # through zero velocity: a reversal
        (0.2, 0.0, 0.0),
        (0.15, -acc, -acc),
        (0.3, 0.0, 0.0),
        (0.23, acc, 0.0),  # to 23 deg/s
        (0.3, 0.0, 0.0),
        (0.23, -acc, 0.0),
        (0.4, 0.0, 0.0),
    ]
    rows, p, v, old = [], np.zeros(2), np.zeros(2), np.zeros(2)
    dt = 1e-3
    for duration, a_a, a_b in phases:
        new = np.array([a_a, a_b])
        for k in range(int(round(duration / dt))):
            a = new + (old - new) * spread[k] if k < len(spread) else new
            p, v = p + v * dt + 0.5 * a * dt * dt, v + a * dt
            rows.append([0.0, 0.0, 0.0, *np.round(p, 6)])
        old = new
    return np.array(rows)


def profile_recording(spread=()):
    """Return :func:`profile` as a recording of the head-mode machine."""
    lines_rec = replay.load_recording('lines')  # for its axis limits and configuration
    return replay.Recording(
        'profile', profile(spread), 1e-3, lines_rec.meta, REPO / 'config' / 'pm1.yaml'
    )


def test_a_built_profile_of_every_transition_is_followed_within_twice_the_jerk_lag():
    rec = profile_recording()
    assert np.abs(np.diff(rec.values[:, 3], axis=0)).max() <= 0.023 + 1e-9  # 23 deg/s at most
    counter = PlanCounter()
    r = replay.replay(rec, on_controller=counter, span=(0.0, len(rec.values) * 1e-3))
    assert held(r)
    assert {'start', 'stop', 'reversal', 'accel step'} <= set(r.by_kind())
    assert counter.plans == 0 and r.counters['steps'] == 0 and r.counters['stream_ends'] == 0
    assert r.counters['settles'] >= 3
    ratios = r.event_ratios()
    assert len(ratios) >= 10
    for t, kind, measured, bound in ratios:
        assert measured <= 2.0 * bound, (t, kind, measured, bound)
    assert r.tilt_error.max() <= 2.5e-4, r.peak()
    # the look-ahead a delay gives takes the lag below the causal one: by far with a 10 ms delay
    # (5 ms of averaging, what these steps need), less with the README's 20 ms (10 ms of
    # averaging, whose path error grows with its square: the price of robustness to latency)
    span = (0.0, len(rec.values) * 1e-3)
    for delay, factor in ((0.01, 0.25), (0.02, 0.6)):
        delayed = replay.replay(rec, delay_s=delay, span=span)
        assert held(delayed)
        assert delayed.tilt_error.max() <= 1e-4, (delay, delayed.peak())
        assert delayed.tilt_error.max() < factor * r.tilt_error.max(), (delay, delayed.peak())


@pytest.mark.parametrize('rate_hz', [500.0, 1000.0])
def test_an_acceleration_step_spread_over_three_periods_is_met_at_once(rate_hz):
    """
    A step as LinuxCNC's planner ends an acceleration reaching a velocity: over three periods.

    The kink's new piece began on setpoints of the ramp and its fit kept part of the old
    acceleration, decaying setpoint by setpoint (0.05, 0.03, 0.02 m/s^2 of a 0.1 step); the
    young piece's imprecise fit lowered the loop's bandwidth to 2-7 Hz, and the error grew at
    it. Measured before the fix: 1.47 (500 Hz) and 1.78 (1 kHz) times the runs' lag bounds,
    1.7e-4 and 2.1e-4 rad; after it 0.93 and 1.02, 1.1e-4 rad.
    """
    rec = profile_recording(spread=(0.91, 0.51, 0.08))
    r = replay.replay(rec, rate_hz=rate_hz, span=(0.0, len(rec.values) * 1e-3))
    assert held(r)
    assert r.counters['steps'] == 0 and r.counters['stream_ends'] == 0
    ratios = r.run_ratios()
    assert len(ratios) >= 10
    for t, kinds, measured, bound in ratios:
        assert measured <= 1.25 * bound, (t, kinds, measured, bound)
    assert r.tilt_error.max() <= 1.3e-4, r.peak()


def test_the_time_optimal_follower_lags_a_step_by_its_bound_and_a_run_as_a_whole():
    """A step alone: ``2 da^3 / (3 j^2)``; two within a catch-up are one run, lagged further."""
    p, j = 1e-3, 20.0
    t = np.arange(600) * p

    def joints(steps):
        acc = np.zeros(len(t))
        for at, da in steps:
            acc[t >= at] += da
        vel = np.concatenate([[0.0], np.cumsum(acc[:-1]) * p])
        pos = np.concatenate([[0.0], np.cumsum(vel[:-1] * p + 0.5 * acc[:-1] * p * p)])
        return pos[:, None]

    def sensitivity(k):
        return np.eye(1), None

    da = 0.5
    alone = 2.0 * da**3 / (3.0 * j * j)
    lag = replay.follower_lag(joints([(0.1, da)]), t, np.array([j]))
    assert np.abs(lag).max() == pytest.approx(alone, rel=0.05)
    assert np.abs(lag[t < 0.1]).max() == 0.0
    # the same acceleration in two halves 20 ms apart (within the catch-up, 2 da / j = 50 ms)
    half = 2.0 * (da / 2) ** 3 / (3.0 * j * j)
    pair = joints([(0.1, da / 2), (0.12, da / 2)])
    lag = replay.follower_lag(pair, t, np.array([j]))
    bounds = [(0.1, 'accel step', half, None), (0.12, 'accel step', half, None)]
    runs = replay.lag_runs(bounds, lag, t, sensitivity)
    assert len(runs) == 1
    start, end, kinds, tilt, tip = runs[0]
    assert (start, kinds, tip) == (0.1, 'accel step', None)
    assert end == pytest.approx(0.12 + replay.EVENT_WINDOW_S)
    assert tilt == pytest.approx(np.abs(lag[(t >= 0.1) & (t < end)]).max())
    assert 1.3 * half < tilt < alone  # more than either step alone makes, less than one step
    # further apart than RUN_GAP_S: two runs, each its own
    apart = [(0.1, 'accel step', half, None), (0.1 + replay.RUN_GAP_S + 0.01, 'stop', half, None)]
    runs = replay.lag_runs(apart, np.zeros_like(lag), t, sensitivity)
    assert [(r[0], r[2], r[3]) for r in runs] == [
        (0.1, 'accel step', half),
        (apart[1][0], 'stop', half),
    ]
    # the second starts before the first ends (EVENT_WINDOW_S after its transition): the error
    # in either's window may be the other's, so both are judged against the larger bound
    window = replay.EVENT_WINDOW_S
    assert [r[1] for r in runs] == [0.1 + window, apart[1][0] + window]
    second = replay.follower_lag(joints([(apart[1][0], da)]), t, np.array([j]))
    runs = replay.lag_runs(apart, second, t, sensitivity)
    assert runs[0][3] == runs[1][3] == pytest.approx(alone, rel=0.05)
    # and in a chain of overlaps, all of them; apart, each its own
    chain = apart + [(apart[1][0] + replay.RUN_GAP_S + 0.01, 'start', half, None)]
    runs = replay.lag_runs(chain, second, t, sensitivity)
    assert len(runs) == 3 and runs[0][3] == runs[2][3] == runs[1][3] > 2 * half
    far = [(0.1, 'accel step', half, None), (0.1 + window + 0.01, 'stop', 0.0, None)]
    runs = replay.lag_runs(far, np.zeros_like(lag), t, sensitivity)
    assert [r[3] for r in runs] == [half, 0.0]


@pytest.mark.parametrize('name, missed', [('lines', set()), ('steps', {'20 times'})])
def test_the_judge_says_each_aim_met_or_missed_with_its_figures(name, missed):
    """
    ``--judge``'s verdicts, the tool for programs not seen: the lines meet every aim.

    The short moves miss one: ``point`` is only 4.8 times the stream's largest error there (the
    steps' lag is the stream's error, and point's own re-plans are short moves too).
    """
    verdicts = replay.judge(replay.load_recording(name), 500.0)
    aims = [aim for aim, _, _ in verdicts]
    assert aims == [
        'every goal accepted',
        'limits held, at rest on the end',
        'stream at least 20 times below point',
        'every run of transitions within 2 times its lag bound',
        'with stream.delay_s 20 ms within 1e-4 rad',
    ]
    assert {aim for aim, ok, _ in verdicts if not ok} == {
        aim for aim in aims if any(m in aim for m in missed)
    }
    what = {aim: text for aim, _, text in verdicts}
    assert ' judged, 0 over; the worst (' in what[aims[3]]


def test_with_late_cycles_point_and_stream_take_every_goal_and_keep_the_limits():
    """
    Every seventh cycle three quarters of a period late, as on a loaded machine.

    The tool plans' jerk check across a plan's start once took the cycles as a period apart:
    live, point mode refused the goals of ``rtcp.ngc``; this replay refused 3272 of them.
    """
    for tracking in ('point', 'stream'):
        r = replay.replay('rtcp', tracking=tracking, late_every=replay.LATE_EVERY, tail_s=5.0)
        spacing = np.round(np.diff(r.t) / 2e-3, 6)
        assert set(spacing) == {1.0, 1.75, 0.25}  # the late one, and the next on time again
        assert r.rejected == 0, r.rejection
        assert held(r), (tracking, r.use)
        assert r.final_error_m <= 1e-12 and r.at_rest


# ---------------------------------------------------------------------- any program
def test_which_programs_end_in_a_rapid_is_read_from_their_text():
    # the programs: every one that ends in a G0 home, and cone and steps (a G1 back)
    for name in replay.PROGRAMS:
        text = (REPO / 'linuxcnc' / 'programs' / f'{name}.ngc').read_text()
        expected = name not in ('cone', 'steps')
        assert replay.ends_in_rapid(text) is expected, name
        assert replay.load_recording(name).ends_in_rapid is expected, name
    cases = {
        'G0 X1\nG1 X2 F100\nM2\n': False,
        'G1 X2 F100\nG0 X0\nM2\n': True,
        'G0 X1\nY2\nM2\n': True,  # the mode stays in force on the next line
        'G1 X1 F100\nG28\nM2\n': True,  # home at rapid rate
        'G0 X1\nG1 X2 F100 (then G0 X0 in a comment)\nM2\n': False,
        'G1 X2 F100 ; G0 X0\nM2\n': False,
        'N10 G1 X2 F100\nN20 G0 A0\nN30 M2\n': True,
        'G0 X1\nG1 X2 F100\n#1 = 2\nG4 P0.5\nM5\nM2\n': False,  # no move after the G1
        'G1 X1 F100\no100 if [#1 GT 0]\nG0 X0\no100 endif\nM2\n': True,
        '(nothing moves)\nM2\n': False,
        'G0X1\nG1X2F100\nG00X0\nM2\n': True,  # no spaces, G00
        '/G0 X1\nG1 X2 F100\n': False,  # block delete marks a line that still runs
        'G1 X1 F100\nG0\n#<x1> = 3\nM2\n': False,  # a named parameter is no axis word
        'G0 X0\nG1 F100\nG10 L20 P1 X0\nM2\n': True,  # G10's X sets an offset, no move
        'G1 X1 F100\nG92 X0\nM2\n': False,
        'G1 X1 F100\nG0 X0\nM30\nG1 X5\n': True,  # nothing after the program's end runs
        '%\nG1 X1 F100\nG0 X0\n%\nG1 X5\n': True,
    }
    for text, expected in cases.items():
        assert replay.ends_in_rapid(text) is expected, text


def test_a_called_subroutines_moves_are_where_it_is_called(tmp_path):
    """A subroutine runs where it is called: in the text, or from its file beside the program."""
    sub = 'o<back> sub\nG0 X0 (home at rapid rate)\no<back> endsub\n'
    cases = {
        sub + 'G1 X2 F100\no<back> call\nM2\n': True,
        sub + 'o<back> call\nG1 X2 F100\nM2\n': False,  # the definition is no move
        'G1 X2 F100\no<back> call\nM2\n' + sub: True,  # defined after the call
        'o100 sub\nG1 X1 F100\no100 endsub\nG0 X0\no100 call\nM2\n': False,
        'o<up> sub\nG1 Z1 F100\no<back> call\no<up> endsub\n' + sub + 'o<up> call\nM2\n': True,
        'o<lift> sub\nG1 Z1 F100\no<lift> endsub\nG0 X0\no<lift> call\nM2\n': False,
        'G1 X2 F100\no<away> call\nM2\n': False,  # not found: nothing seen to move
        'o<r> sub\nG0 X0\no<r> call\no<r> endsub\nG1 X1 F100\no<r> call\nM2\n': True,
    }
    for text, expected in cases.items():
        assert replay.ends_in_rapid(text) is expected, text
    # from a file, as LinuxCNC finds it: <name>.ngc, lower case, in the program's directory
    (tmp_path / 'park.ngc').write_text('o<park> sub\nG1 X1 F100\nG0 Z10\no<park> endsub\nM2\n')
    (tmp_path / 'feed.ngc').write_text('o<feed> sub\nG1 X3 F100\no<feed> endsub\n')
    assert replay.ends_in_rapid('G1 X2 F100\no<park> call\nM2\n', tmp_path)
    assert not replay.ends_in_rapid('G1 X2 F100\no<park> call\nM2\n')  # where is it?
    assert not replay.ends_in_rapid('G0 X2\no<PARK> call\no<feed> call\nM2\n', tmp_path)


def test_the_machines_period_and_limits_are_what_the_recordings_say():
    meta = replay.machine_meta()
    for name in replay.PROGRAMS:
        rec = replay.load_recording(name)
        assert meta['servo_period_s'] == rec.period_s == 0.001
        assert meta['axes'] == rec.meta['axes'], name


def test_the_aims_are_judged_from_the_runs_and_a_miss_is_told(monkeypatch):
    """``--judge``: indexing.ngc meets every aim; a tracker lagging at its transitions does not."""
    rec = replay.load_recording('indexing')
    verdicts = replay.judge(rec, 500.0)
    assert [ok for _, ok, _ in verdicts] == [True] * 5, verdicts
    assert [aim for aim, _, _ in verdicts][:2] == [
        'every goal accepted',
        'limits held, at rest on the end',
    ]
    assert 'every run' in verdicts[0][2] and ' judged, 0 over' in verdicts[3][2]
    real = replay.replay

    def lagging(*args, **kwargs):  # a stream four times as far off, point as it is
        r = real(*args, **kwargs)
        if kwargs.get('tracking', 'stream') == 'stream':
            r.tilt_error = 4.0 * r.tilt_error
        return r

    monkeypatch.setattr(replay, 'replay', lagging)
    worse = replay.judge(rec, 500.0)
    # the limits are the commands', as they were; every aim on the error is missed and told
    assert [ok for _, ok, _ in worse] == [True, True, False, False, False], worse
    assert ' over; the worst ' in worse[3][2] and ' 0 over' not in worse[3][2]


def test_goals_the_controller_refuses_are_counted_and_judged_a_miss():
    # A-30 B30 at the home height is inside LinuxCNC's +-30 deg box, beyond the head's stroke:
    # the replay crashed on the first refusal; the node counts it and goes on, as this does now
    rec = replay.load_recording('cone')
    values = rec.values.copy()
    first, last = rec.motion()
    k = int(0.5 * (first + last) / rec.period_s)
    values[k:k + 5, 3:5] = (-30.0, 30.0)
    r = replay.replay(replace(rec, values=values))
    assert r.rejected == 5 and 'above stroke max' in r.rejection
    judged = replay.judge(replace(rec, values=values), 500.0)
    verdicts = {aim: (ok, what) for aim, ok, what in judged}
    ok, what = verdicts['every goal accepted']
    assert not ok and what.startswith('stream: 5 (leg ') and 'point: 5 (' in what


LINUXCNC_MISSING = linuxcnc_missing()


@pytest.mark.skipif(LINUXCNC_MISSING is not None, reason=str(LINUXCNC_MISSING))
def test_a_program_given_as_a_path_is_recorded_once_and_replayed(monkeypatch, tmp_path):
    monkeypatch.setattr(replay, 'CACHE', tmp_path / 'cache')
    program = tmp_path / 'nod.ngc'
    program.write_text('G21 G90 G94\nG1 A3 B-2 F900\nG0 A0 B1\nM2\n')
    rec = replay.load(str(program))
    assert rec.name == 'nod' and rec.ends_in_rapid and rec.period_s == 0.001
    assert rec.config == REPO / 'config' / 'pm1.yaml'
    # the corner into the G0 is blended within the start-up code's G64 P0.001
    assert list(rec.values.max(axis=0)) == pytest.approx([0, 0, 0, 3, 1], abs=1e-3)
    assert list(rec.values[-1]) == pytest.approx([0, 0, 0, 0, 1], abs=1e-9)
    # the second time from the cache: LinuxCNC is not run again
    monkeypatch.setattr(replay.subprocess, 'run', None)
    again = replay.load(str(program), REPO / 'config' / 'pm1_xy.yaml')
    assert np.array_equal(again.values, rec.values)
    assert again.config == REPO / 'config' / 'pm1_xy.yaml'
    r = replay.replay(rec)
    assert held(r) and r.at_rest and r.final_error_m <= 1e-12


@pytest.mark.skipif(LINUXCNC_MISSING is not None, reason=str(LINUXCNC_MISSING))
def test_a_program_linuxcnc_refuses_is_an_error_with_its_words(monkeypatch, tmp_path):
    monkeypatch.setattr(replay, 'CACHE', tmp_path / 'cache')
    program = tmp_path / 'far.ngc'
    program.write_text('G21 G90\nG1 A45 F600\nM2\n')
    with pytest.raises(RuntimeError, match="(?s)far.ngc: LinuxCNC run failed.*A's positive limit"):
        replay.load(str(program))
    assert not list((tmp_path / 'cache').iterdir())  # nothing half-recorded kept
