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
- The damped law: three saturated proportional loops (the error's velocity from its position,
  its acceleration from that velocity, its jerk from that acceleration), each saturation on its
  own, the gains lowered for a long control period; errors beyond its range and a reference's
  jerk that leaves no room go to the plan.
- The moving-frame plan's way out where the reference's own jerk is the whole limit: a ruckig
  plan in the joints' frame, compared with one the test makes.
- The thresholds the limits set (kink jerk and acceleration, the fit's acceleration target).
- Which law ran: every cycle of a stream is counted once, by the law that made its command,
  and a stationary stream is approached by the plan, never by the linear law.
- With ``stream.delay_s``: the averaged stream's half-width and its jerk, capped, integrated over
  the cycle; a reference beyond the velocity limit.
- A reference that leaves a joint no room to catch up (accelerating at its limit or beyond):
  its motion matched, never backed away from, the lag within a tenth of the least possible.
- A new tracker: what it reports before any stream, its joints' default names.
"""

import math

from prs3_ros import tracking
from prs3_ros.datatypes import MotionLimits, SliderState, StreamSettings
from prs3_ros.tracking import (
    DAMPED_ACCEL_FRACTION,
    DAMPED_GAIN,
    DAMPED_GAIN_CYCLE,
    DAMPED_POSITION_RATIO,
    DAMPED_RANGE_S,
    DAMPED_VELOCITY_FRACTION,
    DAMPED_VELOCITY_RATIO,
    FEASIBLE_JERK_FRACTION,
    KINK_ACCEL_FACTOR,
    KINK_JERK_FRACTION,
    LINEAR_JERK_FRACTION,
    NOISE_JERK_FRACTION,
    StreamTracker,
)
from prs3_ros.trajectory import PlanError
import pytest
from ruckig import (
    ControlInterface,
    InputParameter,
    OutputParameter,
    Result,
    Ruckig,
    Synchronization,
)

LIMITS = MotionLimits(
    max_velocity=(0.1, 0.08, 0.12), max_acceleration=(1.0, 0.8, 1.2), max_jerk=(20.0, 16.0, 24.0)
)
BOUNDS = [(0.105, 0.195)] * 3
DT = 0.002


def tracker(bandwidth_hz: float = 30.0, limits: MotionLimits = LIMITS) -> StreamTracker:
    return StreamTracker(
        limits, BOUNDS, cycle_time_s=DT, settings=StreamSettings(bandwidth_hz=bandwidth_hz)
    )


def integrated(jerks, e, ev, ea, r1, rv1, ra1, dt):
    """Move the error at each joint's constant jerk for a cycle, onto the reference's end."""
    out = []
    for i, j in enumerate(jerks):
        e1 = e[i] + ev[i] * dt + ea[i] * dt**2 / 2.0 + j * dt**3 / 6.0
        ev1 = ev[i] + ea[i] * dt + j * dt**2 / 2.0
        out.append((r1[i] + e1, rv1[i] + ev1, ra1[i] + ea[i] + j * dt))
    return out


def assert_state(got, expected, r1):
    # the error is micrometres on a position of 0.15 m: compare the error itself
    for i, (p, v, a) in enumerate(expected):
        assert got.position[i] - r1[i] == pytest.approx(p - r1[i], rel=1e-9, abs=1e-18)
        assert got.velocity[i] == pytest.approx(v, rel=1e-12, abs=1e-15)
        assert got.acceleration[i] == pytest.approx(a, rel=1e-12, abs=1e-15)


def expected_linear(w, e, ev, ea, r1, rv1, ra1, dt=DT):
    """Write the law out: per joint (position, velocity, acceleration) at the cycle's end."""
    jerks = [-(w**3 * e[i] + 3.0 * w**2 * ev[i] + 3.0 * w * ea[i]) for i in range(3)]
    return integrated(jerks, e, ev, ea, r1, rv1, ra1, dt)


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
    assert_state(got, expected_linear(w, e, ev, ea, r1, rv1, ra1), r1)


def expected_damped(e, ev, ea, r1, rv1, ra1, j_ref, dt=DT, limits=LIMITS):
    """Write the damped law out: per joint (position, velocity, acceleration) at the end."""
    k_a = min(DAMPED_GAIN, DAMPED_GAIN_CYCLE / dt)
    k_v = DAMPED_VELOCITY_RATIO * k_a
    k_p = DAMPED_POSITION_RATIO * k_v
    jerks = []
    for i in range(3):
        v_cap = DAMPED_VELOCITY_FRACTION * limits.max_velocity[i]
        a_cap = DAMPED_ACCEL_FRACTION * limits.max_acceleration[i]
        room = limits.max_jerk[i] - abs(j_ref[i])
        v_t = min(v_cap, max(-v_cap, -k_p * e[i]))
        a_t = min(a_cap, max(-a_cap, k_v * (v_t - ev[i])))
        jerks.append(min(room, max(-room, k_a * (a_t - ea[i]))))
    return integrated(jerks, e, ev, ea, r1, rv1, ra1, dt)


@pytest.mark.parametrize(
    'e, ev, ea',
    [
        # every loop linear (the errors of a few micrometres a fit makes)
        ((2e-6, -1e-6, 5e-7), (-1e-5, 3e-5, 2e-5), (1e-3, -2e-3, 5e-4)),
        # the velocity loop saturated (-k_p e beyond 2 % of each joint's own limit), not the rest
        ((2e-4, -3e-4, 1.5e-4), (-2e-3, 1.5e-3, -2.5e-3), (0.1, -0.1, 0.1)),
        # the acceleration loop saturated (beyond 30 % of each joint's limit)
        ((1e-6, 1e-6, -1e-6), (3e-3, -3e-3, 4e-3), (-0.2, 0.2, -0.3)),
        # the jerk saturated: an acceleration step just taken (the limit less the reference's)
        ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (-0.3, 0.25, -0.4)),
    ],
)
def test_the_damped_law_is_three_saturated_loops_integrated_over_the_cycle(e, ev, ea):
    tr = tracker()
    r1, rv1, ra1 = (0.15, 0.16, 0.14), (0.02, -0.01, 0.005), (0.1, -0.2, 0.05)
    j_ref = (1.0, -2.0, 0.5)
    got = tr._damped(e, ev, ea, r1, rv1, ra1, DT, j_ref)
    assert got is not None
    assert_state(got, expected_damped(e, ev, ea, r1, rv1, ra1, j_ref), r1)


def test_the_damped_laws_saturations_act_one_at_a_time():
    """Each saturation on its own: the commanded jerk of each case, against the law written out."""
    tr = tracker()
    zero = (0.0,) * 3
    r = ((0.15,) * 3, zero, zero)
    k_a = DAMPED_GAIN
    k_v = DAMPED_VELOCITY_RATIO * k_a
    k_p = DAMPED_POSITION_RATIO * k_v

    def jerk(e, ev, ea, j_ref=zero):
        got = tr._damped(e, ev, ea, *r, DT, j_ref)
        return [(a - ea[i]) / DT for i, a in enumerate(got.acceleration)]

    v_cap = [DAMPED_VELOCITY_FRACTION * v for v in LIMITS.max_velocity]
    a_cap = [DAMPED_ACCEL_FRACTION * a for a in LIMITS.max_acceleration]
    # position only, within the velocity loop's linear range: k_a k_v k_p e
    e = (1e-6, -2e-6, 3e-6)
    assert jerk(e, zero, zero) == pytest.approx([-k_a * k_v * k_p * x for x in e], rel=1e-9)
    # far: the velocity target held at its cap, whatever the distance (the error's velocity
    # at that cap already: no acceleration asked, the jerk only takes the small one back)
    far = [2.0 * c / k_p for c in v_cap]
    farther = [4.0 * c / k_p for c in v_cap]
    at_cap = [-c for c in v_cap]
    small = (1e-3, -1e-3, 2e-3)
    assert jerk(far, at_cap, small) == jerk(farther, at_cap, small)
    assert jerk(far, at_cap, small) == pytest.approx([-k_a * a for a in small], rel=1e-9)
    # a velocity error beyond what the acceleration cap answers: the acceleration target held
    # at its cap, just above the error's acceleration (uncapped, the jerk would be the limit)
    ev = [-3.0 * c / k_v for c in a_cap]
    near_cap = [c * (1.0 - 1e-3) for c in a_cap]
    assert jerk(zero, ev, near_cap) == pytest.approx([k_a * c * 1e-3 for c in a_cap], rel=1e-6)
    # an acceleration error beyond the jerk limit's worth: the limit, less the reference's jerk
    ea = (-0.5, 0.5, -0.5)
    j_ref = (2.0, -3.0, 4.0)
    room = [(j_max - abs(j)) * (1.0 if a < 0 else -1.0) for j_max, j, a in zip(
        LIMITS.max_jerk, j_ref, ea
    )]
    assert jerk(zero, zero, ea, j_ref) == pytest.approx(room, rel=1e-12)


def test_the_damped_law_leaves_large_errors_and_a_reference_at_the_jerk_limit_to_the_plan():
    tr = tracker()
    zero = (0.0,) * 3
    r = ((0.15,) * 3, zero, zero)
    edge = DAMPED_RANGE_S * DAMPED_VELOCITY_FRACTION * LIMITS.max_velocity[1]
    assert tr._damped((0.0, edge, 0.0), zero, zero, *r, DT, zero) is not None
    assert tr._damped((0.0, edge * 1.000001, 0.0), zero, zero, *r, DT, zero) is None
    assert tr._damped((0.0, -edge * 1.000001, 0.0), zero, zero, *r, DT, zero) is None
    # a reference whose own jerk is the whole limit of one joint leaves it no correction
    assert tr._damped(zero, zero, zero, *r, DT, (0.0, 0.0, LIMITS.max_jerk[2])) is None
    assert tr._damped(zero, zero, zero, *r, DT, (0.0, -LIMITS.max_jerk[1], 0.0)) is None
    assert tr._damped(zero, zero, zero, *r, DT, (0.0, 0.0, 0.999 * LIMITS.max_jerk[2])) is not None


def test_the_damped_law_is_off_without_a_bandwidth_and_refuses_an_error_that_is_no_number():
    zero = (0.0,) * 3
    r = ((0.15,) * 3, zero, zero)
    small = ((1e-5, 0.0, 0.0), zero, zero)
    assert tracker()._damped(*small, *r, DT, zero) is not None
    assert tracker(0.0)._damped(*small, *r, DT, zero) is None  # 0: every large error the plan's
    assert tracker(0.1)._damped(*small, *r, DT, zero) is not None  # a low one is a bandwidth
    # min/max would hide a NaN: the command's position would be NaN, its velocity finite
    assert tracker()._damped((math.nan, 0.0, 0.0), zero, zero, *r, DT, zero) is None
    assert tracker()._damped(zero, (math.nan, 0.0, 0.0), zero, *r, DT, zero) is None
    assert tracker()._damped(zero, zero, (0.0, math.nan, 0.0), *r, DT, zero) is None


def test_the_damped_law_keeps_the_velocity_limit_and_its_gain_falls_with_a_long_period():
    tr = tracker()
    zero = (0.0,) * 3
    # the reference at the velocity limit, the error's velocity pushing past it: refused
    at_limit = ((0.15,) * 3, tuple(LIMITS.max_velocity), zero)
    assert tr._damped(zero, (1e-4, 0.0, 0.0), zero, *at_limit, DT, zero) is None
    assert tr._damped(zero, (-1e-4, 0.0, 0.0), zero, *at_limit, DT, zero) is not None
    # 4 ms cycles: the inner gain at DAMPED_GAIN_CYCLE / dt (200 /s), the others in proportion
    dt = 0.004
    e, ev, ea = (1e-6, -1e-6, 2e-6), (1e-5, 0.0, -1e-5), (1e-3, 2e-3, 0.0)
    r1, rv1, ra1 = (0.15,) * 3, zero, zero
    got = tr._damped(e, ev, ea, r1, rv1, ra1, dt, zero)
    assert DAMPED_GAIN_CYCLE / dt < DAMPED_GAIN
    assert_state(got, expected_damped(e, ev, ea, r1, rv1, ra1, zero, dt=dt), r1)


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
    """Run a stamped 1 kHz ramp that stops: per cycle (linear, damped, ruckig, stationary)."""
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
            before = (tr.linear_cycles, tr.damped_cycles, tr.ruckig_cycles)
            tr.step(t)
            ran = (
                tr.linear_cycles - before[0],
                tr.damped_cycles - before[1],
                tr.ruckig_cycles - before[2],
            )
            laws.append((*ran, tr.reference.stationary))
    return laws


def test_each_cycle_counts_once_by_its_law_and_a_stopped_stream_is_planned_to():
    laws = _stream_then_stop(tracker())
    assert all(lin + damped + rk == 1 for lin, damped, rk, _ in laws)  # every cycle, once
    moving = [(lin, damped) for lin, damped, _, still in laws if not still]
    still = [(lin, damped, rk) for lin, damped, rk, s in laws if s]
    assert sum(lin for lin, _ in moving) > 0.3 * len(moving)  # small errors: the linear law
    # the start's acceleration step: the damped law, the error never so large that the plan
    # of the error to zero took it
    assert sum(damped for _, damped in moving) > 0
    assert all(lin + damped == 1 for lin, damped in moving)
    assert still and all(rk == 1 and lin == damped == 0 for lin, damped, rk in still)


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


def ideal_peak_lag(a_ref: float, v_cruise: float, a_max: float, j_max: float) -> float:
    """
    Return the least peak lag behind a stream from rest at ``a_ref`` up to ``v_cruise``.

    The follower learns of the stream when it starts: its acceleration rises at the jerk limit
    to the acceleration limit (or the stream's, the lower) and stays there; its lag grows until
    its velocity has caught up the stream's (integrated finely, by the test).
    """
    dt = 1e-6
    t = p_r = v_r = p_f = v_f = a_f = 0.0
    while True:
        t += dt
        v_r_new = min(v_cruise, a_ref * t)
        p_r += 0.5 * (v_r + v_r_new) * dt
        v_r = v_r_new
        a_f = min(a_max, j_max * t)
        v_new = v_f + a_f * dt
        p_f += 0.5 * (v_f + v_new) * dt
        v_f = v_new
        if v_f >= v_r and t > 1e-3:
            return p_r - p_f


@pytest.mark.parametrize('ratio', [0.97, 1.0, 1.2])
def test_a_stream_accelerating_at_the_limit_is_matched_never_backed_away_from(ratio):
    """
    From rest at (nearly) each joint's whole acceleration, or beyond it, then cruising.

    While it accelerates at the limit no command within it catches up, so its motion is matched
    (``matched`` counts those cycles): the head moves the stream's way from its first cycle,
    lags within a tenth of the least peak lag a jerk-limited follower has
    (:func:`ideal_peak_lag`; 0.96-1.03 of it), keeps every limit and is back on the stream once
    it cruises.
    Regression: each cycle planned to the stream's state of that cycle, a target only just
    ahead, and backed away from it to reach it at speed: at 1 m/s^2 the head ran 25 mm/s the
    wrong way and fell 15 mm behind.
    """
    tr = tracker()
    start = 0.11
    a_ref = [ratio * a for a in LIMITS.max_acceleration]
    v_cruise = [0.5 * v for v in LIMITS.max_velocity]

    def setpoint(t):
        out = []
        for a, vc in zip(a_ref, v_cruise):
            t1 = vc / a
            s = 0.5 * a * t * t if t < t1 else 0.5 * a * t1 * t1 + vc * (t - t1)
            out.append(start + (s if t > 0.0 else 0.0))
        return tuple(out)

    state = SliderState((start,) * 3, (0.0,) * 3, (0.0,) * 3)
    tr.offer(-0.002, setpoint(-0.002))
    tr.offer(-0.001, setpoint(-0.001))
    states, lags = [], []
    for k in range(0, 600):  # 1 kHz setpoints, 500 Hz cycles
        t = k * 0.001
        took = tr.offer(t, setpoint(t))
        if took and not tr.active:
            tr.engage(state, t - DT)
        if k % 2 == 0 and tr.active:
            state = tr.step(t)
            states.append(state)
            lags.append([r - p for r, p in zip(setpoint(t), state.position)])
    # at 0.97 the plan of the error to zero still has room enough: matched from the limit on
    assert (tr.matched > 0) == (ratio >= 1.0) and tr.steps == 0 and tr.brakes == 0
    assert all(min(s.velocity) >= 0.0 for s in states)  # never the wrong way
    for i in range(3):
        v_max, a_max = LIMITS.max_velocity[i], LIMITS.max_acceleration[i]
        j_max = LIMITS.max_jerk[i]
        assert max(s.velocity[i] for s in states) <= v_max * (1.0 + 1e-12)
        acc = [s.acceleration[i] for s in states]
        assert max(map(abs, acc)) <= a_max * (1.0 + 1e-12)
        assert max(abs(b - a) for a, b in zip(acc, acc[1:])) <= j_max * DT * (1.0 + 1e-9)
        worst = max(lag[i] for lag in lags)
        assert worst <= 1.1 * ideal_peak_lag(a_ref[i], v_cruise[i], a_max, j_max)
        assert abs(lags[-1][i]) < 1e-9  # back on the stream


def own_frame_plan(s, r1, target_velocity, *, velocity_interface=False):
    """Return the first cycle of the test's own ruckig plan in the joints' frame."""
    otg, inp, out = Ruckig(3, DT), InputParameter(3), OutputParameter(3)
    inp.current_position = list(s.position)
    inp.current_velocity = list(s.velocity)
    inp.current_acceleration = list(s.acceleration)
    if velocity_interface:
        inp.control_interface = ControlInterface.Velocity
    else:
        inp.target_position = list(r1)
    inp.target_velocity = list(target_velocity)
    inp.target_acceleration = [0.0] * 3
    inp.max_velocity = list(LIMITS.max_velocity)
    inp.max_acceleration = list(LIMITS.max_acceleration)
    inp.max_jerk = list(LIMITS.max_jerk)
    assert otg.update(inp, out) in (Result.Working, Result.Finished)
    return out.new_position, out.new_velocity, out.new_acceleration


# the state the fallback starts from and the reference at the cycle's end: joint 0 beyond its
# velocity limit upwards, joint 1 beyond it downwards, joint 2 within it
FALLBACK_STATE = SliderState((0.15, 0.16, 0.14), (0.09, -0.07, 0.01), (0.1, 0.0, -0.05))
FALLBACK_R1 = (0.1504, 0.1596, 0.14003)
FALLBACK_RV1 = (0.105, -0.085, 0.012)


@pytest.mark.parametrize('fraction', [0.0, 0.5, 0.9, 0.95])
def test_the_fallback_plans_to_the_reference_at_most_99_percent_of_the_velocity_limit(fraction):
    """Below 95 % of every acceleration limit (exactly 95 % too): the plan to the reference."""
    tr = tracker()
    ra1 = (fraction * 1.0, -fraction * 0.8, fraction * 1.2)  # of LIMITS' accelerations
    e = [0.0] * 3
    got = tr._fallback(FALLBACK_STATE, e, (FALLBACK_R1, FALLBACK_RV1, ra1), DT)
    assert (tr.fallbacks, tr.matched) == (1, 0)
    want = own_frame_plan(FALLBACK_STATE, FALLBACK_R1, (0.099, -0.0792, 0.012))
    assert got.position == pytest.approx(want[0], abs=1e-12)
    assert got.velocity == pytest.approx(want[1], abs=1e-12)
    assert got.acceleration == pytest.approx(want[2], abs=1e-12)


@pytest.mark.parametrize('joint, sign', [(0, 1.0), (1, -1.0), (2, 1.0), (2, -1.0)])
def test_a_reference_at_an_acceleration_limit_has_its_motion_matched(joint, sign):
    """
    Above 95 % of one joint's acceleration limit the fallback matches the reference's motion.

    Against the test's own ruckig velocity-interface plan: per joint towards the reference's
    velocity less the error over ``2 a_max / j``, held at the velocity limit, at acceleration 0.
    """
    tr = tracker()
    ra1 = [0.0, 0.0, 0.0]
    ra1[joint] = sign * 0.951 * LIMITS.max_acceleration[joint]
    e = (-2e-3, 1e-4, 3e-4)  # joint 0 far behind (its target clips at the limit)
    got = tr._fallback(FALLBACK_STATE, e, (FALLBACK_R1, FALLBACK_RV1, tuple(ra1)), DT)
    assert (tr.fallbacks, tr.matched) == (1, 1)
    target = []
    for i in range(3):
        v_max, a_max, j_max = (
            LIMITS.max_velocity[i], LIMITS.max_acceleration[i], LIMITS.max_jerk[i]
        )
        w = FALLBACK_RV1[i] - e[i] * j_max / (2.0 * a_max)
        target.append(min(v_max, max(-v_max, w)))
    assert target[0] == LIMITS.max_velocity[0] and target[1] == -LIMITS.max_velocity[1]
    want = own_frame_plan(FALLBACK_STATE, None, target, velocity_interface=True)
    assert got.position == pytest.approx(want[0], abs=1e-12)
    assert got.velocity == pytest.approx(want[1], abs=1e-12)
    assert got.acceleration == pytest.approx(want[2], abs=1e-12)
    tr._fallback(FALLBACK_STATE, e, (FALLBACK_R1, FALLBACK_RV1, tuple(ra1)), DT)
    assert (tr.fallbacks, tr.matched) == (2, 2)  # one each per cycle


def test_the_error_term_of_a_matched_motion_takes_the_error_back_either_way():
    """Behind: a target above the reference's velocity; ahead: below it (joint 2: 3e-4 m)."""
    tr = tracker()
    ra1 = (1.0, 0.0, 0.0)  # joint 0 at its limit: matched
    for err, above in ((-3e-4, True), (3e-4, False)):
        e = (0.0, 0.0, err)
        got = tr._fallback(FALLBACK_STATE, e, (FALLBACK_R1, FALLBACK_RV1, ra1), DT)
        target = FALLBACK_RV1[2] - err * LIMITS.max_jerk[2] / (2.0 * LIMITS.max_acceleration[2])
        assert (target > FALLBACK_RV1[2]) == above
        want = own_frame_plan(
            FALLBACK_STATE, None, (0.1, -0.08, target), velocity_interface=True
        )
        assert got.velocity[2] == pytest.approx(want[1][2], abs=1e-12)


def test_a_matched_motion_ruckig_refuses_says_so(monkeypatch):
    def calculate(otg, inp, dofs):
        raise PlanError('refused by the test', reason='ruckig')

    monkeypatch.setattr(tracking, 'calculate', calculate)
    tr = tracker()
    got = tr._fallback(FALLBACK_STATE, (0.0,) * 3, (FALLBACK_R1, FALLBACK_RV1, (1.0, 0, 0)), DT)
    assert got is None and tr.matched == 1
    assert tr._why == 'no plan matching the stream: refused by the test'


def test_a_reference_jerking_beyond_the_limit_at_the_acceleration_limit_is_matched():
    """No moving frame keeps the jerk limit, and the reference leaves no acceleration: matched."""
    tr = tracker()
    s = FALLBACK_STATE
    r0 = ((0.1501, 0.1599, 0.14), (0.1, -0.07, 0.01), (0.97, 0.0, 0.0))
    r1 = (FALLBACK_R1, FALLBACK_RV1, (1.0, 0.0, 0.0))
    e = [a - b for a, b in zip(s.position, r0[0])]
    ev = [a - b for a, b in zip(s.velocity, r0[1])]
    ea = [a - b for a, b in zip(s.acceleration, r0[2])]
    got = tr._ruckig(s, e, ev, ea, r0, r1, DT, (1.2 * LIMITS.max_jerk[0], 0.0, 0.0))
    assert (tr.fallbacks, tr.matched) == (1, 1)
    target = [
        min(v, max(-v, w - err * j / (2.0 * a)))
        for v, w, err, j, a in zip(
            LIMITS.max_velocity, FALLBACK_RV1, e, LIMITS.max_jerk, LIMITS.max_acceleration
        )
    ]
    want = own_frame_plan(s, None, target, velocity_interface=True)
    assert got.velocity == pytest.approx(want[1], abs=1e-12)
    assert got.position == pytest.approx(want[0], abs=1e-12)
