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

from prs3_ros.config import MotionLimits
from prs3_ros.controller import (
    bounds_violation,
    GoalRejected,
    MeasurementRejected,
    SpindleHeadController,
)
from prs3_ros.kinematics import pm1
from prs3_ros.tracking import StreamSettings
import pytest

LIMITS = MotionLimits((0.1,) * 3, (1.0,) * 3, (20.0,) * 3)
DT = 0.002
MECH = pm1()


def controller(**kw):
    return SpindleHeadController(MECH, LIMITS, cycle_time_s=DT, **kw)


def settle(ctl, cycles=2000):
    for _ in range(cycles):
        out = ctl.step()
        if not out.moving:
            return out
    raise AssertionError('the head did not come to rest')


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
        'stream_ends': 0,
        'stream_fallbacks': 0,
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
    counts = ('stream_steps', 'stream_brakes', 'stream_ends', 'stream_fallbacks')
    assert [status[k] for k in counts] == [0, 0, 0, 0]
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
        with pytest.raises(ValueError):
            controller(tracking=bad)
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
