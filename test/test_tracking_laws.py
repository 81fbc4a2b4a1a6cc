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
The stream tracker's control laws one cycle at a time, each against the test's own arithmetic.

- The small-signal law: the jerk of three poles at ``-w`` on the error, the error integrated
  over the cycle at constant jerk, the reference's own state added; refused where the correction
  needs more than its share of the jerk limit, where the joint's jerk would exceed the limit,
  and where the velocity peaks inside the cycle above the limit (both ends within it).
- The moving-frame plan's way out where the reference's own jerk is the whole limit: a ruckig
  plan in the joints' frame, compared with one the test makes.
- The thresholds the limits set (kink jerk and acceleration, the fit's acceleration target).
- Which law ran: every cycle of a stream is counted once, by the law that made its command,
  and a stationary stream is approached by the plan, never by the linear law.
- With ``stream.delay_s``: the averaged stream's half-width and its jerk, capped, integrated over
  the cycle; a reference beyond the velocity limit.
- A new tracker: what it reports before any stream, its joints' default names.
"""

import math

from prs3_ros.datatypes import MotionLimits, SliderState, StreamSettings
from prs3_ros.tracking import (
    FEASIBLE_JERK_FRACTION,
    KINK_ACCEL_FACTOR,
    KINK_JERK_FRACTION,
    LINEAR_JERK_FRACTION,
    NOISE_JERK_FRACTION,
    StreamTracker,
)
import pytest
from ruckig import InputParameter, OutputParameter, Result, Ruckig, Synchronization

LIMITS = MotionLimits(
    max_velocity=(0.1, 0.08, 0.12), max_acceleration=(1.0, 0.8, 1.2), max_jerk=(20.0, 16.0, 24.0)
)
BOUNDS = [(0.105, 0.195)] * 3
DT = 0.002


def tracker(bandwidth_hz: float = 30.0, limits: MotionLimits = LIMITS) -> StreamTracker:
    return StreamTracker(
        limits, BOUNDS, cycle_time_s=DT, settings=StreamSettings(bandwidth_hz=bandwidth_hz)
    )


def expected_linear(w, e, ev, ea, r1, rv1, ra1, dt=DT):
    """Write the law out: per joint (position, velocity, acceleration) at the cycle's end."""
    out = []
    for i in range(3):
        j = -(w**3 * e[i] + 3.0 * w**2 * ev[i] + 3.0 * w * ea[i])
        e1 = e[i] + ev[i] * dt + ea[i] * dt**2 / 2.0 + j * dt**3 / 6.0
        ev1 = ev[i] + ea[i] * dt + j * dt**2 / 2.0
        out.append((r1[i] + e1, rv1[i] + ev1, ra1[i] + ea[i] + j * dt))
    return out


def test_the_linear_law_is_three_poles_on_the_error_integrated_over_the_cycle():
    tr = tracker()
    w = 2.0 * math.pi * 30.0
    e = (2e-7, -1.5e-7, 1e-7)
    ev = (-1e-5, 2e-5, 5e-6)
    ea = (3e-4, -2e-4, 4e-4)
    r1, rv1, ra1 = (0.15, 0.16, 0.14), (0.02, -0.01, 0.005), (0.1, -0.2, 0.05)
    j_ref = (1.0, -2.0, 0.5)
    got = tr._linear(e, ev, ea, r1, rv1, ra1, DT, j_ref)
    assert got is not None
    for i, (p, v, a) in enumerate(expected_linear(w, e, ev, ea, r1, rv1, ra1)):
        # the error is micrometres on a position of 0.15 m: compare the error itself
        assert got.position[i] - r1[i] == pytest.approx(p - r1[i], rel=1e-9, abs=1e-18)
        assert got.velocity[i] == pytest.approx(v, rel=1e-12, abs=1e-15)
        assert got.acceleration[i] == pytest.approx(a, rel=1e-12, abs=1e-15)


def test_the_linear_law_is_off_without_a_bandwidth_and_on_with_a_low_one():
    args = ((1e-7,) * 3, (0.0,) * 3, (0.0,) * 3, (0.15,) * 3, (0.0,) * 3, (0.0,) * 3, DT)
    assert tracker(0.0)._linear(*args, (0.0,) * 3) is None
    w = 2.0 * math.pi * 0.1  # below 1 rad/s, still a bandwidth
    got = tracker(0.1)._linear(*args, (0.0,) * 3)
    assert got is not None
    for i, (p, v, a) in enumerate(expected_linear(w, *args[:-1])):
        assert (got.position[i], got.velocity[i], got.acceleration[i]) == pytest.approx((p, v, a))


def test_the_linear_law_leaves_large_corrections_and_the_jerk_limit_to_the_plan():
    tr = tracker()
    w = 2.0 * math.pi * 30.0
    zero = (0.0,) * 3
    r = ((0.15,) * 3, zero, zero)
    # an acceleration error whose correction needs just over / under its share of the limit
    share = LINEAR_JERK_FRACTION * LIMITS.max_jerk[0]
    over = (share / (3.0 * w) * 1.001, 0.0, 0.0)
    under = (share / (3.0 * w) * 0.999, 0.0, 0.0)
    assert tr._linear(zero, zero, over, *r, DT, zero) is None
    assert tr._linear(zero, zero, under, *r, DT, zero) is not None
    # the correction within its share, but with the reference's own jerk beyond the limit: the
    # reference jerk opposes the correction (j - j_ref would be within the limit, j + j_ref not)
    j = -3.0 * w * under[0]
    j_ref = (-(LIMITS.max_jerk[0] - abs(j)) * 1.01, 0.0, 0.0)
    assert abs(j - j_ref[0]) <= LIMITS.max_jerk[0] < abs(j + j_ref[0])
    assert tr._linear(zero, zero, under, *r, DT, j_ref) is None
    j_ref = (-(LIMITS.max_jerk[0] - abs(j)) * 0.99, 0.0, 0.0)
    assert tr._linear(zero, zero, under, *r, DT, j_ref) is not None


@pytest.mark.parametrize('margin, refused', [(-1e-6, True), (5e-6, False)])
def test_a_velocity_peak_inside_the_cycle_is_held_to_the_limit(margin, refused):
    """
    The reference alone (no error): its acceleration crosses zero inside the cycle.

    Starting at ``v0`` with acceleration ``a0 = 0.01`` and jerk ``-15``, the velocity peaks at
    ``v0 + a0^2 / 30`` after ``a0 / 15`` s (inside the 2 ms cycle) and ends below ``v0``: both
    ends within the limit, the peak 1e-6 m/s over it (refused) or 5e-6 m/s under it (taken).
    """
    tr = tracker()
    v_max = LIMITS.max_velocity[0]
    jc, a0 = -15.0, 0.01
    peak_rise = a0 * a0 / (2.0 * -jc)
    v0 = v_max - peak_rise - margin  # margin < 0: the peak is |margin| over the limit
    v1 = v0 + DT * (a0 + 0.5 * DT * jc)
    a1 = a0 + DT * jc
    assert v1 < v0 < v_max and 0.0 < a0 / -jc < DT  # the ends inside, the peak in the cycle
    zero = (0.0,) * 3
    got = tr._linear(
        zero, zero, zero, (0.15,) * 3, (v1, 0.0, 0.0), (a1, 0.0, 0.0), DT, (jc, 0.0, 0.0)
    )
    if refused:
        assert got is None
    else:
        assert got is not None
        assert got.velocity[0] == pytest.approx(v1, abs=1e-15)
        assert got.acceleration[0] == pytest.approx(a1, abs=1e-15)


def test_where_the_reference_jerk_is_the_whole_limit_the_joints_own_plan_follows():
    """The moving frame keeps no jerk for a correction: ruckig plans in the joints' frame."""
    for factor in (1.0, 1.2):  # exactly the limit, and beyond it
        tr = tracker()
        s = SliderState((0.15, 0.16, 0.14), (0.01, -0.005, 0.0), (0.1, 0.0, -0.05))
        r0 = ((0.1501, 0.1599, 0.14), (0.012, -0.004, 0.0), (0.15, 0.02, 0.0))
        r1 = ((0.15013, 0.15989, 0.14), (0.0123, -0.00396, 0.0), (0.19, 0.02, 0.0))
        j_ref = (factor * LIMITS.max_jerk[0], 0.0, 0.0)
        e = [a - b for a, b in zip(s.position, r0[0])]
        ev = [a - b for a, b in zip(s.velocity, r0[1])]
        ea = [a - b for a, b in zip(s.acceleration, r0[2])]
        got = tr._ruckig(s, e, ev, ea, r0, r1, DT, j_ref)
        assert got is not None and tr.fallbacks == 1
        otg, inp, out = Ruckig(3, DT), InputParameter(3), OutputParameter(3)
        inp.current_position = list(s.position)
        inp.current_velocity = list(s.velocity)
        inp.current_acceleration = list(s.acceleration)
        inp.target_position = list(r1[0])
        inp.target_velocity = list(r1[1])
        inp.max_velocity = list(LIMITS.max_velocity)
        inp.max_acceleration = list(LIMITS.max_acceleration)
        inp.max_jerk = list(LIMITS.max_jerk)
        assert otg.update(inp, out) in (Result.Working, Result.Finished)
        assert got.position == pytest.approx(out.new_position, abs=1e-12)
        assert got.velocity == pytest.approx(out.new_velocity, abs=1e-12)
        assert got.acceleration == pytest.approx(out.new_acceleration, abs=1e-12)


@pytest.mark.parametrize('bandwidth_hz', [30.0, 0.5])
def test_the_limits_set_the_kink_thresholds_and_the_fits_acceleration_target(bandwidth_hz):
    tr = tracker(bandwidth_hz)
    slower = MotionLimits(
        max_velocity=(0.05,) * 3, max_acceleration=(0.5, 0.6, 0.7), max_jerk=(8.0, 9.0, 10.0)
    )
    for limits in (LIMITS, slower):
        tr.set_limits(limits, BOUNDS)
        ref = tr.reference
        w = 2.0 * math.pi * bandwidth_hz
        for i in range(3):
            j, a = limits.max_jerk[i], limits.max_acceleration[i]
            assert ref.kink_jerk[i] == pytest.approx(KINK_JERK_FRACTION * j)
            assert ref.kink_accel[i] == pytest.approx(KINK_ACCEL_FACTOR * a)
            # one standard error of the fit's acceleration costs the full-bandwidth loop (3 w se)
            # its share of the jerk limit
            assert 3.0 * w * ref.acceleration_target[i] == pytest.approx(NOISE_JERK_FRACTION * j)


def _stream_then_stop(tr: StreamTracker):
    """Run a stamped 1 kHz ramp that stops: per cycle (linear, ruckig, stationary)."""
    t, q = 0.0, 0.15
    laws = []
    tr.offer(t, (q,) * 3)
    for k in range(1, 400):
        t = k * 0.001
        if k < 200:
            q = 0.15 + 0.5 * 0.2 * t * t if t < 0.05 else q + 0.01 * 0.001  # accelerate, cruise
        tr.offer(t, (q,) * 3)
        if k == 1:
            tr.engage(SliderState((0.15,) * 3, (0.0,) * 3, (0.0,) * 3), t)
        if k % 2 == 0 and tr.active:
            before = (tr.linear_cycles, tr.ruckig_cycles)
            tr.step(t)
            ran = (tr.linear_cycles - before[0], tr.ruckig_cycles - before[1])
            laws.append((*ran, tr.reference.stationary))
    return laws


def test_each_cycle_counts_once_by_its_law_and_a_stopped_stream_is_planned_to():
    laws = _stream_then_stop(tracker())
    assert all(lin + rk == 1 for lin, rk, _ in laws)  # every cycle, once
    moving = [lin for lin, _, still in laws if not still]
    still = [(lin, rk) for lin, rk, s in laws if s]
    assert sum(moving) > 0.3 * len(moving)  # small errors while it moves: the linear law
    assert still and all(rk == 1 and lin == 0 for lin, rk in still)


def moving_frame_plan(e, ev, ea, at0, at1, j_ref, limits=LIMITS):
    """Plan the error to zero with the limits shifted by the reference: its first cycle."""
    (_, rv0, ra0), (r1, rv1, ra1) = at0, at1
    otg, inp, out = Ruckig(3, DT), InputParameter(3), OutputParameter(3)
    inp.synchronization = Synchronization.No
    inp.current_position, inp.current_velocity, inp.current_acceleration = e, ev, ea
    inp.target_position = inp.target_velocity = inp.target_acceleration = [0.0] * 3
    eps = 1e-9
    inp.max_velocity = [max(v - max(a, b), eps) for v, a, b in zip(limits.max_velocity, rv0, rv1)]
    inp.min_velocity = [
        min(-v - min(a, b), -eps) for v, a, b in zip(limits.max_velocity, rv0, rv1)
    ]
    inp.max_acceleration = [
        max(m - max(a, b), eps) for m, a, b in zip(limits.max_acceleration, ra0, ra1)
    ]
    inp.min_acceleration = [
        min(-m - min(a, b), -eps) for m, a, b in zip(limits.max_acceleration, ra0, ra1)
    ]
    inp.max_jerk = [j - abs(r) for j, r in zip(limits.max_jerk, j_ref)]
    assert otg.update(inp, out) in (Result.Working, Result.Finished)
    return (
        [r + p for r, p in zip(r1, out.new_position)],
        [r + v for r, v in zip(rv1, out.new_velocity)],
        [r + a for r, a in zip(ra1, out.new_acceleration)],
    )


@pytest.mark.parametrize(
    'rv, pos_err, vel',
    [
        # behind at speed: the catch-up meets the velocity limit, ruckig's upper bound binds
        ((0.095, 0.05, 0.0), -1e-3, 0.0999999),
        # ahead, backwards: the same, downwards
        ((-0.095, 0.0, 0.05), 1e-3, -0.0999999),
        # the reference beyond the velocity limit (joint 1, downwards): the error may not go
        # further down (that bound is rounding only, -1e-9); the joint, behind, catches up from
        # the other side
        ((-0.1005, 0.0, 0.0), -1e-3, -0.1),
    ],
)
def test_a_large_error_is_planned_away_in_the_frame_moving_with_the_reference(rv, pos_err, vel):
    tr = tracker()
    ra = (0.0, 0.0, 0.0)
    q0 = (0.15, 0.16, 0.14)
    at0 = (q0, rv, ra)
    at1 = (tuple(q + v * DT for q, v in zip(q0, rv)), rv, ra)
    s = SliderState((q0[0] + pos_err, q0[1], q0[2]), (vel, rv[1], rv[2]), (0.0,) * 3)
    e = [a - b for a, b in zip(s.position, q0)]
    ev = [a - b for a, b in zip(s.velocity, rv)]
    ea = [a - b for a, b in zip(s.acceleration, ra)]
    got = tr._ruckig(s, e, ev, ea, at0, at1, DT, (0.0,) * 3)
    want = moving_frame_plan(e, ev, ea, at0, at1, (0.0,) * 3)
    assert got is not None and tr.fallbacks == 0
    assert got.position == pytest.approx(want[0], abs=1e-12)
    assert got.velocity == pytest.approx(want[1], abs=1e-12)
    assert got.acceleration == pytest.approx(want[2], abs=1e-12)


@pytest.mark.parametrize(
    'latency_s, step_accel',
    [
        (0.0, 0.2),  # the half-width is half the delay; the ramp's jerk within the cap
        (0.015, 0.12),  # a latency over half the delay narrows it to delay - latency
        (0.003, 0.6),  # the ramp steeper than the cap: the cycle runs at the capped jerk
    ],
)
def test_with_a_delay_a_cycle_integrates_the_averaged_streams_jerk_from_its_start(
    latency_s, step_accel
):
    """
    On the averaged stream exactly, the command is the constant-jerk integration of one cycle.

    The half-width is ``min(delay - latency, delay / 2)``, at least a quarter of the delay (the
    README's rule); the jerk is the averaged acceleration's change over the cycle, capped at
    ``FEASIBLE_JERK_FRACTION`` of the limit. The error is zero, so the law adds nothing.
    """
    delay, gap, t_step = 0.02, 1.0 / 1024.0, 0.1
    tr = StreamTracker(
        LIMITS, BOUNDS, cycle_time_s=DT, settings=StreamSettings(delay_s=delay, bandwidth_hz=30.0)
    )
    q0 = (0.15, 0.16, 0.14)
    accel = (0.1, -0.1, 0.05)
    pos, vel = list(q0), [0.0, 0.0, 0.0]
    for k in range(round((t_step + delay) / gap) + 1):  # joint 1's acceleration steps
        t = k * gap
        tr.offer(t, tuple(pos))
        a = [accel[0] + (step_accel if t >= t_step else 0.0), accel[1], accel[2]]
        pos = [p + v * gap + 0.5 * ai * gap * gap for p, v, ai in zip(pos, vel, a)]
        vel = [v + ai * gap for v, ai in zip(vel, a)]
    tr.latency_s = latency_s
    half = max(0.25 * delay, min(0.5 * delay, delay - latency_s))
    cap = FEASIBLE_JERK_FRACTION * LIMITS.max_jerk[0]
    ramp_jerk = step_accel / (2.0 * half)
    assert (ramp_jerk > cap) == (step_accel > 0.5)  # the cases are what they say
    for t0 in (t_step - 0.3 * half, t_step + 0.1 * half, t_step + 0.7 * half):
        r0, rv0, ra0 = tr.reference.evaluate_smoothed(t0, half)
        _, _, ra1 = tr.reference.evaluate_smoothed(t0 + DT, half)
        jerk = [max(-c, min(c, (b - a) / DT)) for a, b, c in zip(ra0, ra1, [cap] * 3)]
        assert abs(jerk[0]) == pytest.approx(min(ramp_jerk, cap), rel=1e-6)  # in the ramp
        s = SliderState(tuple(r0), tuple(rv0), tuple(ra0))
        got = tr._track(t0, s, DT)
        assert got is not None
        for i in range(3):
            p = r0[i] + DT * rv0[i] + DT**2 / 2.0 * ra0[i] + DT**3 / 6.0 * jerk[i]
            v = rv0[i] + DT * ra0[i] + DT**2 / 2.0 * jerk[i]
            a = ra0[i] + DT * jerk[i]
            assert got.position[i] - r0[i] == pytest.approx(p - r0[i], rel=1e-9, abs=1e-17)
            assert got.velocity[i] == pytest.approx(v, rel=1e-9, abs=1e-15)
            assert got.acceleration[i] == pytest.approx(a, rel=1e-9, abs=1e-13)


def test_a_new_tracker_follows_nothing_and_names_its_joints_from_one():
    """What a tracker says before any stream: diagnostics and brake messages read these."""
    tr = StreamTracker(LIMITS, BOUNDS, cycle_time_s=DT)
    assert tr.names == ('joint 1', 'joint 2', 'joint 3')
    assert tr.active is False and tr.braking is False
    assert (tr.steps, tr.last_step_m, tr.brakes, tr.last_brake) == (0, 0.0, 0, None)
    assert (tr.linear_cycles, tr.ruckig_cycles, tr.fallbacks) == (0, 0, 0)
    named = StreamTracker(LIMITS, BOUNDS, cycle_time_s=DT, names=('a', 'b', 'c'))
    assert named.names == ('a', 'b', 'c')
    # a stop planned from beyond a bound names the joint
    s = SliderState((0.15, 0.194, 0.15), (0.0, 0.1, 0.0), (0.0, 1.0, 0.0))
    assert not tr.stoppable(s) and 'joint 2' in tr._why
