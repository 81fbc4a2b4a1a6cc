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
The stream tracker's parts one by one, fast, each against a reference of the test's own.

- The delay's averaged reference (:meth:`StreamReference.evaluate_smoothed`) against Gauss-Legendre
  quadrature of the true stream, piece by piece: a stream of constant-acceleration pieces whose
  acceleration steps at sample instants, which the kinks make the reference hold exactly, so the
  average over any window (inside a piece, across one or several steps, before the first setpoint,
  past the newest) is the true stream's.
- The pieces kept for it: as many as the window needs, never more than the cap.
- A runtime change of the stream settings or the control period: the tracker then commands
  bit for bit what one built with them does, and each setting changes what it commands.
"""

import dataclasses
import math
import random

import numpy as np
from prs3_ros.config import build_settings, load_parameters
from prs3_ros.controller import SpindleHeadController
from prs3_ros.datatypes import StreamSettings
from prs3_ros.tracking import (
    _antiderivative,
    HISTORY_PIECES,
    KINK_MIN_SAMPLES,
    StreamReference,
)
import pytest
from ros_probe import REPO

GAP = 1.0 / 1024.0  # a sample period whose multiples are exact in binary
#: the true stream per joint: the acceleration (m/s^2) from each sample index on
STEPS = {
    0: (0.2, -0.1, 0.05),
    60: (-0.3, 0.25, 0.0),
    100: (0.1, 0.0, -0.2),
    150: (0.0, -0.05, 0.3),
}
Q0, V0 = (0.15, 0.16, 0.14), (0.01, -0.02, 0.0)
SAMPLES = 200


def true_pieces(steps=STEPS):
    """Return ``[(start, p, v, a)]``: each piece's start (s) and its state there (arrays)."""
    out, p, v = [], np.array(Q0), np.array(V0)
    keys = sorted(steps)
    for i, k in enumerate(keys):
        a = np.array(steps[k], dtype=float)
        out.append((k * GAP, p.copy(), v.copy(), a))
        if i + 1 < len(keys):
            d = (keys[i + 1] - k) * GAP
            p, v = p + v * d + 0.5 * a * d * d, v + a * d
    return out


def true_state(pieces, t):
    """Position, velocity, acceleration of the true stream at ``t`` (the first piece before it)."""
    start, p, v, a = pieces[0]
    for piece in pieces[1:]:
        if t >= piece[0]:
            start, p, v, a = piece
    u = t - start
    return p + v * u + 0.5 * a * u * u, v + a * u, a


def true_average(pieces, lo, hi):
    """Return the true position's mean over ``[lo, hi]``: Gauss-Legendre, exact per quadratic."""
    nodes, weights = np.polynomial.legendre.leggauss(3)
    cuts = [lo] + [s for s, *_ in pieces[1:] if lo < s < hi] + [hi]
    total = np.zeros(3)
    for a, b in zip(cuts, cuts[1:]):
        mid, half = 0.5 * (a + b), 0.5 * (b - a)
        for x, w in zip(nodes, weights):
            total += w * half * true_state(pieces, mid + half * x)[0]
    return total / (hi - lo)


def reference_of(pieces, samples=SAMPLES, *, history_s=10.0, bandwidth_hz=0.0):
    """Feed the true stream's samples to a reference that finds kinks (as the tracker's does)."""
    ref = StreamReference(3, window_s=0.03, max_window_s=0.1, bandwidth_hz=bandwidth_hz)
    ref.kink_jerk = [20.0] * 3
    ref.kink_accel = [2.0] * 3
    ref.history_s = history_s
    for k in range(samples):
        ref.add(k * GAP, tuple(true_state(pieces, k * GAP)[0]))
    return ref


def test_the_antiderivative_is_the_cubics_integral_from_zero():
    rng = random.Random(7)
    for _ in range(50):
        c0, c1, c2, j = (rng.uniform(-3.0, 3.0) for _ in range(4))
        u = rng.uniform(-0.1, 0.1)
        cubic = np.polynomial.Polynomial([c0, c1, c2 / 2.0, j / 6.0])
        assert _antiderivative(c0, c1, c2, j, u) == pytest.approx(
            cubic.integ()(u), rel=1e-13, abs=1e-18
        )


def test_the_reference_finds_each_acceleration_step_at_its_sample():
    """The premise of the averaging tests: every piece of the true stream is the reference's."""
    assert min(k for k in STEPS if k) > KINK_MIN_SAMPLES  # the noise is learnt before the first
    pieces = true_pieces()
    ref = reference_of(pieces)
    assert ref.kinks == len(STEPS) - 1
    assert [h[0] for h in ref._history] + [ref.piece_start] == [s for s, *_ in pieces]
    for k in range(SAMPLES - 40, SAMPLES + 20):
        p, v, a = ref.evaluate(k * GAP)
        tp, tv, ta = true_state(pieces, k * GAP)
        np.testing.assert_allclose(p, tp, rtol=0, atol=1e-15)
        np.testing.assert_allclose(v, tv, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a, ta, rtol=0, atol=1e-9)


WINDOWS = {
    'inside the first piece': (30, 5),
    'centred on a step': (60, 8),
    'off centre across a step': (97, 6),
    'across two steps': (80, 25),
    'across three steps, into the future': (130, 90),
    'before the first setpoint': (2, 4),
    'past the newest setpoint': (205, 12),
    'ending exactly at the current piece': (140, 10),
    'starting exactly at a step': (106, 6),
}


@pytest.mark.parametrize('bandwidth_hz', [0.0, 2.0], ids=['no jerk estimate', 'jerk estimate'])
@pytest.mark.parametrize('name', list(WINDOWS))
def test_the_averaged_reference_is_the_true_streams_average(name, bandwidth_hz):
    """Position: the mean; velocity and acceleration: the mean of each (its ends' difference)."""
    centre, half = WINDOWS[name]
    pieces = true_pieces()
    ref = reference_of(pieces, bandwidth_hz=bandwidth_hz)
    t, h = centre * GAP, half * GAP
    pos, vel, acc = ref.evaluate_smoothed(t, h)
    lo, hi = t - h, t + h
    p0, v0, _ = true_state(pieces, lo)
    p1, v1, _ = true_state(pieces, hi)
    np.testing.assert_allclose(pos, true_average(pieces, lo, hi), rtol=0, atol=1e-15)
    np.testing.assert_allclose(vel, (p1 - p0) / (2.0 * h), rtol=0, atol=1e-12)
    np.testing.assert_allclose(acc, (v1 - v0) / (2.0 * h), rtol=0, atol=1e-9)


def test_a_constant_acceleration_average_lies_a_h2_over_6_off_the_path():
    """The docstring's figure, from the true stream alone: the cost of averaging a curve."""
    pieces = true_pieces()
    ref = reference_of(pieces)
    t, h = 30 * GAP, 16 * GAP
    pos, vel, acc = ref.evaluate_smoothed(t, h)
    p, v, a = true_state(pieces, t)
    np.testing.assert_allclose(np.array(pos) - p, a * h * h / 6.0, rtol=1e-9, atol=1e-17)
    np.testing.assert_allclose(vel, v, rtol=0, atol=1e-12)
    np.testing.assert_allclose(acc, a, rtol=0, atol=1e-9)


def test_the_pieces_kept_cover_history_s_and_no_more():
    """Every window within ``history_s`` of the newest setpoint is exact; older pieces go."""
    steps = {0: (0.2, -0.1, 0.05)}
    steps.update({k: (0.3 * (-1) ** (k // 20), 0.1, -0.1) for k in range(40, 400, 20)})
    pieces = true_pieces(steps)
    history_s = 0.05
    ref = reference_of(pieces, 400, history_s=history_s)
    newest = 399 * GAP
    kept = list(ref._history)
    # the oldest kept covers the start; the next one did not when the newest piece began (the
    # setpoint after its start), which is when the old ones were let go
    assert kept[0][0] <= newest - history_s
    assert kept[1][0] >= ref.piece_start + GAP - history_s > kept[0][0]
    h = 0.5 * history_s
    pos, vel, acc = ref.evaluate_smoothed(newest - h, h)
    lo, hi = newest - history_s, newest
    p0, v0, _ = true_state(pieces, lo)
    p1, v1, _ = true_state(pieces, hi)
    np.testing.assert_allclose(pos, true_average(pieces, lo, hi), rtol=0, atol=1e-14)
    np.testing.assert_allclose(vel, (p1 - p0) / history_s, rtol=0, atol=1e-11)
    np.testing.assert_allclose(acc, (v1 - v0) / history_s, rtol=0, atol=1e-8)


def test_no_more_pieces_are_kept_than_the_cap_however_long_the_history():
    steps = {0: (0.2, -0.1, 0.05)}
    steps.update({k: (0.3 * (-1) ** (k // 12), 0.1, -0.1) for k in range(12, 600, 12)})
    pieces = true_pieces(steps)
    ref = reference_of(pieces, 600, history_s=100.0)
    assert ref.kinks == len(steps) - 1 > HISTORY_PIECES
    assert len(ref._history) == HISTORY_PIECES
    # the newest of them, as the true stream's starts
    assert [h[0] for h in ref._history] == [s for s, *_ in pieces[-HISTORY_PIECES - 1:-1]]


def test_without_history_the_current_piece_alone_is_averaged():
    pieces = true_pieces()
    ref = reference_of(pieces, history_s=0.0)
    assert not ref._history
    t, h = 140 * GAP, 20 * GAP  # reaches back into the piece before the current one
    _, p, v, a = pieces[-1]
    start = pieces[-1][0]
    lo, hi = t - h - start, t + h - start
    mean = p + v * (lo + hi) / 2.0 + a * (hi**3 - lo**3) / (6.0 * (hi - lo))
    np.testing.assert_allclose(ref.evaluate_smoothed(t, h)[0], mean, rtol=0, atol=1e-15)


# ---------------------------------------------------------------- runtime changes
HEAD = build_settings(load_parameters(REPO / 'config' / 'pm1.yaml'))
MECH, LIMITS = HEAD.mechanism, HEAD.limits
BASE = StreamSettings()
#: one value per setting, each unlike the default, each shown by the scenario
CHANGES = {
    'fit_window_s': 0.012,
    'max_fit_window_s': 0.4,
    'delay_s': 0.01,
    'timeout_s': 0.05,
    'step_threshold_m': 6e-4,
    'bandwidth_hz': 12.0,
    'jerk_bandwidth_hz': 8.0,
}


def scenario_goals():
    """
    ``[(stamp, psi, theta, z)]`` at 1 kHz: what every stream setting acts on.

    A noisy tilt loop (the window grows), a 0.8 mm jump in z (a step at 0.6 mm, not at 1 mm), a
    70 ms hole (an end at 50 ms, bridged at 100 ms), then a rise that stops dead 0.2 mm below
    the stroke's top (the extrapolation would leave it: a brake).
    """
    rng = random.Random(11)
    z0 = MECH.home_z
    top = MECH.stroke[1] - 2e-4 - MECH.inverse_tuple(0.0, 0.0, z0)[0]  # sliders move as z
    out = []
    for k in range(1400):
        t = k * 1e-3
        if 400 <= k < 470:
            continue  # the hole
        if t < 0.6:
            w = 2.0 * math.pi * t / 0.6
            psi = 0.05 * math.sin(w) + rng.gauss(0.0, 3e-6)
            theta = 0.03 * (1.0 - math.cos(w)) + rng.gauss(0.0, 3e-6)
            z = z0 + (8e-4 if t >= 0.3 else 0.0)
        else:
            psi = theta = 0.0
            z = z0 + 8e-4 + min(top - 8e-4, 0.05 * (t - 0.6))
        out.append((t, psi, theta, z))
    return out


GOALS = scenario_goals()


def run(ctl, period):
    ctl.start_at(MECH.inverse_tuple(*GOALS[0][1:]))
    pending = iter(GOALS)
    g = next(pending)
    rows = []
    for k in range(1, round(1.8 / period) + 1):
        now = k * period
        while g is not None and g[0] <= now:
            ctl.submit(*g[1:], stamp_s=g[0])
            g = next(pending, None)
        s = ctl.step(now_s=now).state
        rows.append(s.position + s.velocity + s.acceleration)
    tr = ctl.tracker
    counts = (tr.steps, tr.brakes, tr.stream_ends, tr.settles, tr.reference.kinks)
    return np.array(rows), counts


def controller(stream, period):
    return SpindleHeadController(MECH, LIMITS, cycle_time_s=period, stream=stream)


@pytest.fixture(scope='module')
def run_built():
    """
    Run the scenario by a controller built with ``stream`` and ``period``, cycled every ``at``.

    Each run once per module (a fixture, not a module-level cache: a mutation run's sessions
    each build their own).
    """
    done = {}

    def runner(stream, period, at_period):
        key = (stream, period, at_period)
        if key not in done:
            done[key] = run(controller(stream, period), at_period)
        return done[key]

    return runner


def test_the_scenario_shows_a_step_an_end_and_a_brake(run_built):
    _, (steps, brakes, ends, settles, kinks) = run_built(BASE, 0.002, 0.002)
    assert brakes >= 1 and ends >= 1 and kinks >= 1
    lower = dataclasses.replace(BASE, step_threshold_m=6e-4)
    _, (steps_low, *_) = run_built(lower, 0.002, 0.002)
    assert steps_low == steps + 1


@pytest.mark.parametrize('name', list(CHANGES))
def test_a_stream_setting_changed_at_run_time_acts_as_if_built_with_it(name, run_built):
    changed = dataclasses.replace(BASE, **{name: CHANGES[name]})
    runtime = controller(BASE, 0.002)
    runtime.set_tracking('stream', changed)
    got = run(runtime, 0.002)
    built = run_built(changed, 0.002, 0.002)
    unchanged = run_built(BASE, 0.002, 0.002)
    assert got[1] == built[1]
    np.testing.assert_array_equal(got[0], built[0])
    assert not np.array_equal(got[0], unchanged[0])  # the setting is seen in the commands


def test_a_control_period_changed_at_run_time_acts_as_if_built_with_it(run_built):
    runtime = controller(BASE, 0.001)
    runtime.set_cycle_time(0.002)
    got = run(runtime, 0.002)
    built = run_built(BASE, 0.002, 0.002)
    assert got[1] == built[1]
    np.testing.assert_array_equal(got[0], built[0])
    slow = run_built(BASE, 0.001, 0.002)  # the old period at the new cycles: not alike
    assert not np.array_equal(got[0], slow[0])
