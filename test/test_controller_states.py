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
The controller's states without ROS: hold and resume, in position, measured joints, tracking.

The node's services, diagnostics and joint_states handling are these methods; here each is
held to its exact result (mutation testing found them reached only through the node's tests).
"""

import math

from conftest import settle
import numpy as np
from prs3_ros.controller import (
    bounds_violation,
    GoalRejected,
    MeasurementRejected,
    SpindleHeadController,
)
from prs3_ros.datatypes import MotionLimits, StreamSettings
from prs3_ros.kinematics import pm1
import pytest

LIMITS = MotionLimits((0.1,) * 3, (1.0,) * 3, (20.0,) * 3)
DT = 0.002
MECH = pm1()


def controller(**kw):
    return SpindleHeadController(MECH, LIMITS, cycle_time_s=DT, **kw)


def circle(t):
    w = 2.0 * math.pi / 2.0
    return 0.1 * math.sin(w * t), 0.1 * (math.cos(w * t) - 1.0), MECH.home_z


def stream(ctl, t0, t1, rate_hz=100.0):
    """Stream stamped circle setpoints from t0 to t1 (s), stepping the controller in between."""
    k = 0
    period = 1.0 / rate_hz
    now = t0
    while now < t1 - 1e-12:
        stamp = t0 + k * period
        if stamp <= now + 1e-12:
            ctl.submit(*circle(stamp), stamp_s=stamp)
            k += 1
        out = ctl.step(now)
        now += DT
    return out, now, t0 + (k - 1) * period


# ---------------------------------------------------------------- tracking and its status
def test_stream_status_of_an_idle_controller():
    assert controller().stream_status() == {
        'tracking': 'stream',
        'stream_active': False,
        'stream_rate_hz': 0.0,
        'stream_extrapolation_age_s': 0.0,
        'stream_steps': 0,
        'stream_brakes': 0,
        'stream_brakes_limits': 0,
        'stream_brakes_stroke': 0,
        'stream_last_brake': '',
        'stream_ends': 0,
        'stream_fallbacks': 0,
        'stream_matched': 0,
    }
    assert controller(tracking='point').stream_status()['tracking'] == 'point'


def test_stream_status_follows_a_stream_and_its_end():
    ctl = controller()
    out, now, newest = stream(ctl, 0.0, 0.5)
    assert out.moving and ctl.tracker.active
    status = ctl.stream_status()
    assert status['tracking'] == 'stream' and status['stream_active'] is True
    assert status['stream_rate_hz'] == pytest.approx(100.0, rel=1e-9)
    clock = now - DT  # the last cycle's time
    assert status['stream_extrapolation_age_s'] == pytest.approx(clock - newest, abs=1e-12)
    assert ctl.stream_status(clock + 0.25)['stream_extrapolation_age_s'] == pytest.approx(
        clock + 0.25 - newest, abs=1e-12
    )
    counts = ('stream_steps', 'stream_brakes', 'stream_ends', 'stream_fallbacks', 'stream_matched')
    assert [status[k] for k in counts] == [0, 0, 0, 0, 0]
    # the setpoints stop: after the timeout the stream has ended, and the head rests on the last
    for _ in range(round(0.2 / DT)):
        ctl.step(now)
        now += DT
    status = ctl.stream_status()
    assert status['stream_active'] is False and status['stream_ends'] == 1
    settle(ctl)
    target = MECH.inverse_tuple(*circle(newest))
    assert max(abs(a - b) for a, b in zip(ctl.trajectory.state.position, target)) < 1e-12
    # a setpoint far off the stream's path is a step, counted
    _, now, _ = stream(ctl, now, now + 0.1)
    ctl.submit(0.2, 0.0, MECH.home_z, stamp_s=now)
    assert ctl.stream_status()['stream_steps'] == 1


def test_tracking_must_be_stream_or_point():
    ctl = controller()
    for bad in ('bogus', 'STREAM', 'Point'):
        with pytest.raises(ValueError) as err:
            ctl.set_tracking(bad, StreamSettings())
        assert str(err.value) == f"tracking must be 'stream' or 'point', got {bad!r}"
        with pytest.raises(ValueError) as err:
            controller(tracking=bad)
        assert str(err.value) == f"tracking must be 'stream' or 'point', got {bad!r}"
    assert ctl.tracking == 'stream'


def test_point_tracking_plans_every_stamped_goal_to_rest():
    ctl = controller(tracking='point')
    ctl.submit(*circle(0.0), stamp_s=0.0)
    ctl.step(0.0)
    ctl.submit(*circle(0.01), stamp_s=0.01)
    assert not ctl.tracker.active and ctl.trajectory.target == MECH.inverse_tuple(*circle(0.01))


def test_switching_to_point_ends_a_followed_stream_on_its_last_setpoint():
    ctl = controller()
    _, now, newest = stream(ctl, 0.0, 0.4)
    ctl.set_tracking('stream', StreamSettings(fit_window_s=0.05))  # no change of mode
    assert ctl.tracker.active and ctl.tracker.settings.fit_window_s == 0.05
    ctl.set_tracking('point', StreamSettings())
    assert ctl.tracking == 'point' and not ctl.tracker.active
    assert ctl.trajectory.target == MECH.inverse_tuple(*circle(newest))
    settle(ctl)
    assert (
        ctl.trajectory.state.position == ctl.trajectory.target
        or max(
            abs(a - b)
            for a, b in zip(ctl.trajectory.state.position, MECH.inverse_tuple(*circle(newest)))
        )
        < 1e-12
    )
    # switching an idle controller plans nothing
    ctl.set_tracking('stream', StreamSettings())
    ctl.set_tracking('point', StreamSettings())
    assert not ctl.moving


# ---------------------------------------------------------------- hold and resume
def test_hold_brakes_refuses_goals_until_resume():
    ctl = controller()
    goal = (0.2, 0.0, MECH.home_z)
    ctl.submit(*goal)
    for _ in range(40):
        ctl.step()
    ctl.hold()
    assert ctl.held and ctl.holds == 1 and ctl.last_hold_reason == 'hold requested'
    assert ctl.goal_target is None and not ctl.in_position(1e-3)
    with pytest.raises(GoalRejected) as err:
        ctl.submit(*goal)
    assert err.value.limit == 'held'
    assert str(err.value) == 'the head holds (hold requested): call resume first'
    assert ctl.goals_rejected == 1 and ctl.last_rejection is err.value
    out = settle(ctl)
    assert out.state.velocity == (0.0,) * 3
    assert 0.0 < out.psi < 0.19  # stopped on the way, not at the goal
    ctl.hold('operator')
    assert ctl.holds == 2 and ctl.last_hold_reason == 'operator'
    ctl.resume()
    assert not ctl.held
    assert ctl.submit(*goal) == MECH.inverse_tuple(*goal) and ctl.last_rejection is None
    settle(ctl)
    assert ctl.in_position(1e-12)


def test_hold_while_streaming_stops_the_stream():
    ctl = controller()
    _, now, _ = stream(ctl, 0.0, 0.4)
    ctl.hold('stream hold')
    assert not ctl.tracker.active and ctl.held
    for _ in range(round(1.0 / DT)):
        out = ctl.step(now)
        now += DT
    assert not out.moving and out.state.velocity == (0.0,) * 3


# ---------------------------------------------------------------- in position
def test_in_position_needs_the_goal_at_rest_within_the_tolerance():
    ctl = controller()
    assert not ctl.in_position(1.0)  # no goal yet
    target = ctl.submit(0.1, 0.05, MECH.home_z)
    ctl.step()
    assert not ctl.in_position(1.0)  # moving
    settle(ctl)
    assert ctl.in_position(1e-15) and not ctl.in_position(1e-18)  # ruckig ends within 3e-17 m
    tol = 1e-5
    for offset, inside in ((0.5 * tol, True), (2.0 * tol, False)):
        measured = (target[0], target[1] + offset, target[2])
        assert ctl.in_position(tol, measured) is inside, offset
        assert ctl.in_position(tol, (target[0] - offset, target[1], target[2])) is inside
    # the tolerance is inclusive, and the commanded joints must be inside it too
    measured = (target[0], target[1] + tol, target[2])
    exact = abs(measured[1] - target[1])
    assert ctl.in_position(exact, measured) and not ctl.in_position(0.999 * exact, measured)
    # commanded there, but with a velocity (e.g. an adopted state): not in position
    ctl.trajectory.reset(target, velocity=(0.0, 1e-9, 0.0))
    assert not ctl.in_position(1.0)
    ctl.trajectory.reset(target, velocity=(0.0, 0.0, 0.0))
    assert ctl.in_position(0.0)  # exactly there
    ctl.trajectory.reset(tuple(t + 2 * tol for t in target))
    assert not ctl.in_position(tol)


# ---------------------------------------------------------------- measured joints
def test_measured_joints_are_checked_exactly():
    ctl = controller()
    home = ctl.trajectory.state.position
    cases = [
        ((0.15, 0.15), 'size', 'measured 2 joints, expected 3'),
        ((0.15, math.nan, 0.15), 'non_finite', 'non-finite measured position (0.15, nan, 0.15)'),
        (
            (0.15, 0.2, 0.15),
            'stroke',
            'measured leg 2 at 0.2 m above stroke max 0.195 m',
        ),
        (
            (0.1, 0.15, 0.15),
            'stroke',
            'measured leg 1 at 0.1 m below stroke min 0.105 m',
        ),
    ]
    for n, (position, limit, message) in enumerate(cases, 1):
        with pytest.raises(MeasurementRejected) as err:
            ctl.check_measured(position)
        assert err.value.limit == limit and str(err.value) == message
        assert ctl.measurements_rejected == n
    err = pytest.raises(MeasurementRejected, ctl.check_measured, (0.15, 0.2, 0.15)).value
    assert (err.leg, err.value, err.bound) == (2, 0.2, 0.195)
    assert ctl.check_measured(home, solve=False) is None
    pose = ctl.check_measured(home)
    assert pose == pytest.approx((0.0, 0.0, MECH.home_z, 0.0, 0.0, 0.0), abs=1e-12)
    # inside the stroke, but the links cannot reach: no pose
    with pytest.raises(MeasurementRejected) as err:
        ctl.check_measured((0.105, 0.195, 0.195))
    assert err.value.limit == 'pose'
    assert str(err.value).startswith('no pose has the measured joints (0.105, 0.195, 0.195): ')
    assert ctl.trajectory.state.position == home


def test_bounds_violation_names_the_first_joint_outside():
    names, labels, bounds = ('a', 'b'), ('x travel', 'stroke'), [(0.0, 1.0), (0.1, 0.2)]
    assert bounds_violation(names, labels, bounds, (0.0, 0.2)) is None
    err = bounds_violation(names, labels, bounds, (1.5, 0.0))
    assert str(err) == 'a at 1.5 m above x travel max 1 m'
    assert (err.limit, err.leg, err.value, err.bound) == ('x travel', 1, 1.5, 1.0)
    err = bounds_violation(names, labels, bounds, (0.5, 0.05))
    assert (str(err), err.leg, err.bound) == ('b at 0.05 m below stroke min 0.1 m', 2, 0.1)


def test_start_at_a_measurement_only_at_rest_and_halt_stops_where_commanded():
    ctl = controller()
    ctl.submit(0.1, 0.0, MECH.home_z)
    ctl.step()
    with pytest.raises(MeasurementRejected) as err:
        ctl.start_at((0.15, 0.15, 0.15))
    assert err.value.limit == 'moving'
    assert str(err.value) == 'cannot restart at a measurement while moving'
    for _ in range(20):
        ctl.step()
    where = ctl.trajectory.state.position
    ctl.halt()
    assert not ctl.moving and ctl.goal_target is None
    assert ctl.trajectory.state.position == where and ctl.trajectory.state.velocity == (0.0,) * 3
    out = ctl.step()
    assert out.state.position == where
    assert out.psi == pytest.approx(MECH.forward_solve(where, None).psi, abs=1e-12)
    ctl.start_at((0.16, 0.15, 0.14))
    out = ctl.step()
    assert out.state.position == (0.16, 0.15, 0.14) and not out.moving
    expected = MECH.forward_solve((0.16, 0.15, 0.14), None)
    assert (out.psi, out.theta, out.z) == pytest.approx(
        (expected.psi, expected.theta, expected.z), abs=1e-12
    )


# ---------------------------------------------------------------- set-up and counters
def test_a_new_controller_starts_where_told_with_nothing_counted():
    ctl = controller(start=(0.16, 0.15, 0.14), stream=StreamSettings(fit_window_s=0.05))
    assert ctl.trajectory.state.position == (0.16, 0.15, 0.14)
    assert ctl.tracker.settings.fit_window_s == 0.05
    assert (ctl.goals_accepted, ctl.goals_rejected, ctl.fk_failures, ctl.holds) == (0, 0, 0, 0)
    assert ctl.last_rejection is None and ctl.last_hold_reason is None
    assert ctl.pending_reason is None and not ctl.held and ctl.goal_target is None


def test_goals_are_counted_and_refusals_keep_the_limit_error_text():
    ctl = controller()
    ctl.submit(0.1, 0.0, MECH.home_z)
    ctl.submit(0.0, 0.1, MECH.home_z)
    assert ctl.goals_accepted == 2
    err = ctl.reject('goal in frame map, expected prs3_base', limit='frame')
    assert isinstance(err, GoalRejected) and err.limit == 'frame'
    assert str(err) == 'goal in frame map, expected prs3_base'
    assert ctl.goals_rejected == 1 and ctl.last_rejection is err
    with pytest.raises(GoalRejected) as refused:
        ctl.submit(0.9, 0.0, MECH.home_z)
    try:
        MECH.inverse_tuple(0.9, 0.0, MECH.home_z)
    except Exception as exc:  # the kinematics' own words, without a prefix
        assert str(refused.value) == str(exc) and refused.value.limit == exc.limit
    assert ctl.goals_rejected == 2


def test_every_ruckig_failure_is_a_hold():
    from ruckig import RuckigError

    ctl = controller()
    real = ctl.trajectory._otg

    class Failing:
        """Fails every plan (and its retry), stops excepted."""

        def calculate(self, inp, trajectory):
            if list(inp.target_velocity) == [0.0] * 3 and inp.control_interface.name == 'Velocity':
                return real.calculate(inp, trajectory)
            raise RuckigError('[ruckig] injected')

    ctl.trajectory._otg = Failing()
    for psi in (0.1, 0.2):
        with pytest.raises(GoalRejected):
            ctl.submit(psi, 0.0, MECH.home_z)
    assert ctl.holds == 2 and 'injected' in ctl.last_hold_reason


# ---------------------------------------------------------------- time
def test_cycles_advance_by_their_own_time_up_to_the_late_cap():
    from prs3_ros.tracking import MAX_LATE_PERIODS

    for late in (3, 40):
        ctl, twin = controller(), controller()
        for c in (ctl, twin):
            c.submit(0.2, 0.0, MECH.home_z)
            c.step(10.0)
        out = ctl.step(10.0 + late * DT)
        for _ in range(int(min(late, MAX_LATE_PERIODS))):
            expected = twin.step()
        assert out.state.position == pytest.approx(expected.state.position, abs=1e-12), late
    # on time, with and without a clock, the same cycle
    ctl, twin = controller(), controller()
    for c in (ctl, twin):
        c.submit(0.2, 0.0, MECH.home_z)
    for k in range(1, 30):
        a, b = ctl.step(5.0 + k * DT), twin.step()
    assert a.state.position == pytest.approx(b.state.position, abs=1e-15)
    assert a.state.velocity == pytest.approx(b.state.velocity, abs=1e-12)


def test_cycles_less_than_a_nanosecond_apart_lose_no_time():
    """
    Cycles closer than the clock's resolution (1 ns) advance nothing, and their time is kept.

    Counted from the last such cycle, the next one's elapsed time had been short by what they
    spanned: the plan fell behind the clock by that much at every one.
    """
    ctl, twin = controller(), controller()
    for c in (ctl, twin):
        c.submit(0.2, 0.0, MECH.home_z)
    a = ctl.step(5.0)
    twin.step(5.0)
    for k in range(1, 200):
        t = 5.0 + k * DT
        if k % 3 == 0:
            assert ctl.step(t - DT + 0.6e-9).state.position == a.state.position
        a, b = ctl.step(t), twin.step(t)
        assert a.state.position == pytest.approx(b.state.position, abs=1e-15), k
        assert a.state.velocity == pytest.approx(b.state.velocity, abs=1e-13), k
    # the clock is that cycle's: the own clock counts on from it, and the status reads it
    ctl.step(t + 0.4e-9)
    a, b = ctl.step(), twin.step()
    assert a.state.position == pytest.approx(b.state.position, abs=1e-15)
    assert ctl._clock == t + 0.4e-9 + DT and ctl.stream_status()['tracking'] == 'stream'
    # a nanosecond is time: the bound itself is not below it
    fresh = controller()
    fresh.step(0.0)
    fresh.step(1e-9)
    assert fresh._elapsed_s == 1e-9 and fresh._clock_given == 1e-9


def test_a_clock_that_jitters_back_gains_no_time_and_one_that_restarts_counts_on():
    """
    A given time a little before the last advances nothing, and the next counts from the last.

    Counted from the earlier time, the next cycle advanced the plans by the step back as well:
    each jitter back gained that much. A clock that jumps back further than the late cap (a
    simulation restarting) is a new clock: the cycles count on from it.
    """
    from prs3_ros.tracking import MAX_LATE_PERIODS

    ctl, twin = controller(), controller()
    for c in (ctl, twin):
        c.submit(0.2, 0.0, MECH.home_z)
    a = ctl.step(5.0)
    twin.step(5.0)
    t = 5.0
    for k in range(1, 80):
        last, t = t, 5.0 + k * DT
        if k % 3 == 0:  # a cycle stamped 0.4 and then 2 periods before the last one
            held = ctl.step(last - (0.4 if k % 2 else 2.0) * DT)
            assert held.state.position == a.state.position, k
            assert ctl._clock == last
        a, b = ctl.step(t), twin.step(t)
        assert a.state.position == pytest.approx(b.state.position, abs=1e-15), k
        assert a.state.velocity == pytest.approx(b.state.velocity, abs=1e-13), k
    # back by a sub-nanosecond cycle's time only is back too: that cycle's time is kept
    ctl.step(t + 0.5e-9)
    ctl.step(t)
    assert ctl._clock == t + 0.5e-9 and ctl._elapsed_s == 0.0
    # within the cap jitter, beyond it a restart
    ctl.step(t - MAX_LATE_PERIODS * DT + 1e-6)
    assert ctl._clock == t + 0.5e-9 and ctl._elapsed_s == 0.0
    moving = ctl.step(t - MAX_LATE_PERIODS * DT - 1e-6)
    assert ctl._clock == t - MAX_LATE_PERIODS * DT - 1e-6 and ctl._elapsed_s == 0.0
    twin.step(t)  # the restart cycle advanced nothing: the twin's matching cycle is at t
    for k in range(1, 40):
        a = ctl.step(t - MAX_LATE_PERIODS * DT - 1e-6 + k * DT)
        b = twin.step(t + k * DT)
        assert a.state.position == pytest.approx(b.state.position, abs=1e-12), k
    assert a.state.position != moving.state.position


def test_a_cycle_on_the_own_clock_between_given_times_is_counted_once():
    """Given, own, given: the own cycle's period is not counted again by the next given time."""
    ctl, twin = controller(), controller()
    for c in (ctl, twin):
        c.submit(0.2, 0.0, MECH.home_z)
        c.step(5.0)
    for k in range(1, 60):
        if k % 4 == 0:
            a = ctl.step()  # a period after the last, as the twin's given time says
        else:
            a = ctl.step(5.0 + k * DT)
        b = twin.step(5.0 + k * DT)
        assert a.state.position == pytest.approx(b.state.position, abs=1e-15), k
    # and a late given time after an own cycle counts its whole time from that cycle
    t = 5.0 + 59 * DT
    ctl.step()
    twin.step(t + DT)
    a, b = ctl.step(t + 4 * DT), twin.step(t + 4 * DT)
    assert a.state.position == pytest.approx(b.state.position, abs=1e-15)


def test_the_own_clock_counts_periods_from_zero():
    """Without times given, the k-th cycle is at k periods: stamps on that clock are on time."""
    ctl = controller()
    for k in range(1, 200):
        stamp = k * DT
        if k % 5 == 0:
            ctl.submit(*circle(stamp), stamp_s=stamp)
            assert ctl.stream_status()['stream_extrapolation_age_s'] == pytest.approx(
                -DT, abs=1e-12
            )  # stamped for the cycle about to run
        ctl.step()
    assert ctl.tracker.active and ctl.stream_status()['stream_fallbacks'] == 0
    assert ctl.stream_status()['stream_extrapolation_age_s'] == pytest.approx(4 * DT, abs=1e-12)


def test_the_control_period_changes_for_plans_and_streams():
    ctl, twin = controller(), controller()
    ctl.set_cycle_time(DT / 2)
    assert ctl.trajectory.cycle_time_s == DT / 2 and ctl.tracker.cycle_time_s == DT / 2
    for c in (ctl, twin):
        c.submit(0.2, 0.0, MECH.home_z)
    half = [ctl.step() for _ in range(20)][-1]
    full = [twin.step() for _ in range(10)][-1]
    assert half.state.position == pytest.approx(full.state.position, abs=1e-12)
    assert ctl.sample(0.01) == ctl.trajectory.sample(0.01) and ctl.sample(0.01)[0][0] == 0.01


# ---------------------------------------------------------------- streams
def test_a_stream_is_followed_without_lag():
    """Point tracking lags a 100 Hz circle by ~50 ms; stream tracking stays on it."""
    ctl = controller()
    out, now, _ = stream(ctl, 0.0, 1.0)
    clock = now - DT
    reference = MECH.inverse_tuple(*circle(clock))
    assert max(abs(a - b) for a, b in zip(out.state.position, reference)) < 2e-5
    assert ctl.stream_status()['stream_steps'] == 0


def test_a_stream_end_that_cannot_be_planned_stops_first_then_goes_to_the_last_setpoint():
    """The plan to the last setpoint fails (ruckig, injected): brake, then plan from rest."""
    from ruckig import RuckigError

    ctl = controller()
    _, now, newest = stream(ctl, 0.0, 0.4)
    real = ctl.trajectory._otg

    class FailingMoves:
        """Fails the position plan (and its retry) from the moving state; stops plan."""

        calls = 0

        def calculate(self, inp, trajectory):
            if inp.control_interface.name == 'Position' and FailingMoves.calls < 2:
                FailingMoves.calls += 1
                raise RuckigError('[ruckig] injected')
            return real.calculate(inp, trajectory)

    ctl.trajectory._otg = FailingMoves()
    ctl.set_tracking('point', StreamSettings())
    assert ctl.moving and ctl.trajectory.target is not None
    stop = ctl.trajectory.target
    outs = []
    for _ in range(3000):
        outs.append(ctl.step(now))
        now += DT
        if not outs[-1].moving:
            break
    target = MECH.inverse_tuple(*circle(newest))
    assert min(max(abs(a - b) for a, b in zip(o.state.position, stop)) for o in outs) < 1e-12
    assert outs[-1].state.position == pytest.approx(target, abs=1e-12)


def test_a_start_at_a_measurement_has_no_goal_to_be_in_position_on():
    ctl = controller()
    ctl.submit(0.1, 0.0, MECH.home_z)
    settle(ctl)
    assert ctl.in_position(1e-9)
    ctl.start_at(ctl.trajectory.state.position)
    assert ctl.goal_target is None and not ctl.in_position(1.0)


# ---------------------------------------------------------------- forward kinematics
def test_one_seeded_solve_per_cycle_on_a_general_head(monkeypatch):
    """Tilted rails: the slider positions depend on z non-linearly, so the z seed counts too."""
    from conftest import skewed_mechanism, solves_on_a_tilt_circle

    head = skewed_mechanism()
    ctl = SpindleHeadController(head, LIMITS, cycle_time_s=0.001)
    calls, iterations = solves_on_a_tilt_circle(
        monkeypatch, ctl, lambda c, psi, theta, t: c.submit(psi, theta, head.home_z, stamp_s=t)
    )
    steady = iterations[300:]
    assert calls == len(iterations)  # one a cycle
    assert max(steady) <= 2 and sum(i == 1 for i in steady) > 0.25 * len(steady)


def test_a_failed_extrapolated_seed_falls_back_and_a_failed_cycle_repeats(monkeypatch):
    from prs3_ros.kinematics import ConvergenceError, Mechanism

    ctl = controller()
    ctl.submit(0.2, 0.0, MECH.home_z)
    outs = [ctl.step() for _ in range(20)]
    real = Mechanism.forward_solve
    calls = []

    def first_fails(self, d, guess=None, **kw):
        calls.append(guess)
        if len(calls) % 2 == 1:
            raise ConvergenceError('injected', reason='diverged', iterations=3, residual=1.0)
        return real(self, d, guess, **kw)

    monkeypatch.setattr(Mechanism, 'forward_solve', first_fails)
    out = ctl.step()
    assert len(calls) == 2 and calls[1] == (outs[-1].psi, outs[-1].theta, outs[-1].z)
    ref = real(MECH, out.state.position, None)
    assert (out.psi, out.theta, out.z) == pytest.approx((ref.psi, ref.theta, ref.z), abs=1e-10)
    assert isinstance(out.fk_iterations, int) and out.fk_iterations >= 0
    assert ctl.fk_failures == 0
    np.testing.assert_allclose(ctl.last_jacobian, ref.jacobian, atol=1e-6)

    def failing(self, d, guess=None, **kw):
        raise ConvergenceError('injected', reason='diverged', iterations=3, residual=1.0)

    monkeypatch.setattr(Mechanism, 'forward_solve', failing)
    failed = [ctl.step() for _ in range(2)]
    assert ctl.fk_failures == 2 and all(o.fk_iterations == -1 for o in failed)
    assert all(
        (o.psi, o.theta, o.z, o.x, o.y, o.phi)
        == (out.psi, out.theta, out.z, out.x, out.y, out.phi)
        for o in failed
    )
    monkeypatch.setattr(Mechanism, 'forward_solve', real)
    assert ctl.step().fk_iterations >= 0


# ---------------------------------------------------------------- configuration
def test_a_new_mechanism_waits_for_rest_then_for_the_sliders_inside_its_stroke():
    ctl = controller()
    target = ctl.submit(0.0, 0.0, MECH.home_z + 0.03)
    ctl.step()
    short = pm1(stroke=(0.105, 0.17))
    assert ctl.configure(short, LIMITS) is False
    assert ctl.pending_configuration
    assert ctl.pending_reason == 'waiting for the head to come to rest'
    settle(ctl)
    ctl.step()
    assert ctl.mechanism is MECH and ctl.pending_configuration
    assert ctl.pending_reason == (
        f'the new stroke excludes the sliders now: leg 1 at {target[0]:.9g} m above stroke max '
        '0.17 m; move inside it first'
    )
    ctl.submit(*MECH.home)
    settle(ctl)
    out = ctl.step()
    assert not ctl.pending_configuration and ctl.pending_reason is None
    assert ctl.mechanism is short and ctl.trajectory.bounds[0] == (0.105, 0.17)
    assert out.z == pytest.approx(short.forward_solve(out.state.position, None).z, abs=1e-12)
    assert ctl.configure(MECH, LIMITS) is True  # at rest and inside: at once


def test_the_end_of_the_running_move_must_fit_the_new_stroke():
    ctl = controller()
    target = ctl.submit(0.0, 0.0, MECH.home_z + 0.03)
    ctl.step()
    short = pm1(stroke=(0.105, 0.17))
    assert ctl.trajectory.state.position[0] < 0.17 < target[0]
    assert ctl.configuration_problem(short, LIMITS) == (
        'the new stroke excludes the sliders at the end of the running move: leg 1 at '
        f'{target[0]:.9g} m above stroke max 0.17 m; move inside it first'
    )


def test_a_new_mechanism_with_no_pose_at_the_sliders_says_so():
    ctl = controller()
    other = pm1(R=0.5)
    problem = ctl.configuration_problem(other, LIMITS)
    assert problem.startswith('the sliders now are no pose of the new mechanism: ')
    assert ctl.configure(other, LIMITS) is False and ctl.pending_reason == problem


# ---------------------------------------------------------------- near-limit notes
def test_near_limit_notes_at_their_exact_margins():
    from prs3_ros.controller import NEAR_LIMIT_FRACTION, near_limit_notes
    from prs3_ros.trajectory import SliderTrajectory

    assert NEAR_LIMIT_FRACTION == 0.02
    traj = SliderTrajectory(LIMITS, (1.0, 2.0), cycle_time_s=DT, start=(1.5,) * 3)
    mech = pm1(tilt_max=(0.25, 0.5))
    # exactly 0.02 m from an end is not 'within' 0.02 m (0.02 - 0 and 0 - -0.02 are exact)
    exact = SliderTrajectory(
        LIMITS, [(0.0, 1.0), (0.0, 1.0), (-1.0, 0.0)], cycle_time_s=DT, start=(0.5, 0.5, -0.5)
    )
    assert near_limit_notes(exact, (0.02, 0.5, -0.02), mech, 0.0, 0.0) == []
    assert len(near_limit_notes(exact, (0.0199, 0.5, -0.0199), mech, 0.0, 0.0)) == 2
    # a hair closer than the margin is
    notes = near_limit_notes(traj, (1.0199, 1.5, 1.9801), mech, 0.0, 0.0)
    assert notes == [
        'leg 1 at 1.0199 m within 0.02 m of stroke min 1 m',
        'leg 3 at 1.9801 m within 0.02 m of stroke max 2 m',
    ]
    # the tilts against their own limits: psi 0.25 rad, theta 0.5 rad, 98 % exactly is not near
    assert near_limit_notes(traj, (1.5,) * 3, mech, 0.98 * 0.25, 0.98 * 0.5) == []
    assert near_limit_notes(traj, (1.5,) * 3, mech, -0.246, 0.491) == [
        'tilt psi -0.246 rad near limit 0.25 rad',
        'tilt theta 0.491 rad near limit 0.5 rad',
    ]


def test_a_stream_that_runs_into_the_stroke_brakes_once_and_stays_inside():
    """A ramp at 80 mm/s that stops 0.1 mm under the top: one brake, then the setpoint."""
    ctl = controller()
    lo, hi = MECH.stroke
    offset = MECH.home_z - MECH.inverse_tuple(*MECH.home)[0]
    top = hi - 1e-4 + offset
    now, t = 0.0, 0.0
    positions = []
    while t < 1.0:
        ctl.submit(0.0, 0.0, min(top, top - 0.04 + 0.08 * t), stamp_s=t)
        for _ in range(5):
            positions.append(max(ctl.step(now).state.position))
            now += DT
        t += 0.01
    assert max(positions) <= hi
    status = ctl.stream_status()
    assert status['stream_brakes'] == 1 and status['stream_brakes_stroke'] == 1
    cause, why = ctl.tracker.last_brake
    # the fastest stop from the candidate would have passed the top of the stroke
    assert cause == 'stroke' and why.startswith('leg ') and 'would stop at 0.195' in why, why
    assert why.endswith(f'outside [{MECH.stroke[0]:.6g}, {hi:.6g}]')
    out = settle(ctl)
    assert out.state.position == pytest.approx((hi - 1e-4,) * 3, abs=1e-12)


def test_a_step_in_a_stream_is_planned_to_rest():
    ctl = controller()
    _, now, _ = stream(ctl, 0.0, 0.3)
    target = ctl.submit(0.2, 0.0, MECH.home_z, stamp_s=now)
    assert not ctl.tracker.active and ctl.trajectory.target == target
    for _ in range(3000):
        out = ctl.step(now)
        now += DT
        if not out.moving:
            break
    assert out.state.position == pytest.approx(target, abs=1e-12)


def test_a_stream_that_stalls_right_after_it_is_engaged_ends_from_the_commanded_state():
    """Engaged while the first goal's plan moves the head; the next cycle comes 0.2 s later."""
    from prs3_ros.trajectory import SliderTrajectory

    ctl = controller()
    ctl.submit(*circle(0.3), stamp_s=0.0)  # the first setpoint, off home: planned to rest
    now = 0.0
    for _ in range(5):
        ctl.step(now)
        now += DT
    engaged = ctl.trajectory.state  # the commanded state of the last cycle
    assert max(map(abs, engaged.velocity)) > 1e-4 and max(map(abs, engaged.acceleration)) > 1e-4
    ctl.submit(*circle(0.31), stamp_s=0.01)  # the second: tracking engages from that state
    assert ctl.tracker.active
    out = ctl.step(now + 0.2)  # the stream has ended: plan to its last setpoint from there
    reference = SliderTrajectory(LIMITS, MECH.stroke, cycle_time_s=DT, start=engaged.position)
    reference.reset(engaged.position, engaged.velocity, engaged.acceleration)
    reference.plan(MECH.inverse_tuple(*circle(0.31)))
    expected = reference.step(25 * DT)  # a late cycle advances at most 25 periods
    assert out.state.position == pytest.approx(expected.position, abs=1e-12)
    assert out.state.velocity == pytest.approx(expected.velocity, abs=1e-12)


def test_the_first_tracked_cycle_advances_by_its_own_time():
    """Engaged at the cycle of time t; the next cycle comes 3 periods later and moves 3 periods."""
    results = []
    for late in (1, 3):
        ctl = controller()
        ctl.submit(*circle(0.0), stamp_s=0.0)
        now = 0.0
        for _ in range(5):
            ctl.step(now)
            now += DT
        ctl.submit(*circle(0.01), stamp_s=0.01)
        ctl.submit(*circle(0.02), stamp_s=0.02)
        engaged = ctl.trajectory.state
        out = ctl.step(now - DT + late * DT)
        results.append((engaged, out))
    (e1, o1), (e3, o3) = results
    moved1 = max(abs(a - b) for a, b in zip(o1.state.position, e1.position))
    moved3 = max(abs(a - b) for a, b in zip(o3.state.position, e3.position))
    assert moved3 > 2.0 * moved1


def test_a_five_axis_stream_ends_in_joint_space_smoothly_in_tool_interpolation():
    from prs3_ros.five_axis import FiveAxisController
    from test_five_axis import JOINT, TOOL
    from test_five_axis import machine as five_machine
    from test_five_axis_states import tip_stream

    for hold in (False, True):
        ctl = FiveAxisController(
            five_machine(), JOINT, TOOL, cycle_time_s=DT, interpolation='tool'
        )
        outs = tip_stream(ctl, 300, lambda t: (0.1 * math.sin(2 * math.pi * t), 0.0))
        if hold:
            ctl.hold('stream hold')
        t = 300 * DT
        for _ in range(2000):
            outs.append(ctl.step(t))
            t += DT
            if not outs[-1].moving and not ctl.tracker.active:
                break
        vel = np.array([o.state.velocity for o in outs])
        acc = np.abs(np.diff(vel, axis=0)) / DT
        assert (acc <= np.array(JOINT.max_acceleration) * (1 + 1e-6)).all(), (hold, acc.max(0))
        assert outs[-1].state.velocity == (0.0,) * 5
