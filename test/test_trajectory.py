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
SliderTrajectory and the ruckig wrappers at their edges, each against ruckig called directly.

Written for what mutation testing (scripts/mutation.sh) found untested: the limits check, the
error mapping, the snap of a joint already at its target, the stroke tolerance, the step and
sample arithmetic.
"""

import math
import random

from prs3_ros import trajectory as trajectory_module
from prs3_ros.datatypes import MotionLimits
from prs3_ros.trajectory import (
    calculate,
    check_plannable,
    phase_starts,
    PlanError,
    position_extrema,
    SliderState,
    SliderTrajectory,
)
import pytest
from ruckig import ControlInterface, InputParameter, Result, Ruckig, Synchronization, Trajectory

LIMITS = MotionLimits((0.1,) * 3, (1.0,) * 3, (20.0,) * 3)
STROKE = (0.105, 0.195)
DT = 0.002


def ruckig_duration(v, distance, a=1.0, j=20.0):
    """Rest-to-rest duration of one joint, straight from ruckig."""
    otg, inp, traj = Ruckig(1), InputParameter(1), Trajectory(1)
    inp.current_position, inp.target_position = [0.0], [distance]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v], [a], [j]
    assert otg.calculate(inp, traj) == Result.Working
    return traj.duration


def new(bounds=STROKE, start=(0.15,) * 3, limits=LIMITS, **kw):
    return SliderTrajectory(limits, bounds, cycle_time_s=DT, start=start, **kw)


# ---------------------------------------------------------------- check_plannable and calculate
def test_usable_limits_are_plannable():
    check_plannable(LIMITS, [STROKE] * 3)


def test_a_full_stroke_move_over_an_hour_is_refused_and_one_under_is_not():
    """The one-hour bound, at the second: velocities found by bisection on ruckig itself."""
    span = STROKE[1] - STROKE[0]

    def velocity_for(duration):
        lo, hi = 1e-6, 1e-3  # the duration falls as the velocity grows
        for _ in range(100):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if ruckig_duration(mid, span) > duration else (lo, mid)
        return hi

    for duration, refused in ((3600.5, True), (3599.5, False)):
        v = velocity_for(duration)
        assert abs(ruckig_duration(v, span) - duration) < 0.01
        limits = MotionLimits((v,) * 3, (1.0,) * 3, (20.0,) * 3)
        if refused:
            with pytest.raises(ValueError, match=r'^a full-stroke move would take 3\.6e\+03 s: '):
                check_plannable(limits, [STROKE] * 3)
        else:
            check_plannable(limits, [STROKE] * 3)


def test_limits_ruckig_cannot_plan_with_say_so():
    # too slow for ruckig's duration range: a result code the binding's enum lacks (-101)
    with pytest.raises(ValueError) as err:
        check_plannable(MotionLimits((1e-7,) * 3, (1.0,) * 3, (20.0,) * 3), [STROKE] * 3)
    assert str(err.value).startswith(
        'ruckig cannot plan with these limits: ruckig could not plan (result -101'
    )
    # the full-stroke move plans, the stop from full velocity and acceleration does not
    slow_jerk = MotionLimits((1e-3,) * 3, (1e6,) * 3, (1e-6,) * 3)
    with pytest.raises(ValueError) as err:
        check_plannable(slow_jerk, [STROKE] * 3)
    assert 'ruckig refused the plan' in str(err.value)
    assert 'ControlInterface.Velocity' in str(err.value)


def test_calculate_maps_every_failure_to_a_ruckig_plan_error(monkeypatch):
    inp = InputParameter(3)  # three joints synchronised over 9e5 s: ruckig's result -101
    inp.current_position, inp.target_position = [0.105] * 3, [0.195] * 3
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [1e-7] * 3, [1.0] * 3, [20.0] * 3
    with pytest.raises(PlanError) as err:
        calculate(Ruckig(3), inp, 3)
    assert err.value.reason == 'ruckig' and err.value.limit == 'ruckig'
    assert str(err.value).startswith('ruckig could not plan (result -101')

    class Refusing:
        """A ruckig that answers every plan with an error code."""

        def calculate(self, inp, trajectory):
            return Result.ErrorSynchronizationCalculation

    with pytest.raises(PlanError) as err:
        calculate(Refusing(), inp, 3)
    assert err.value.reason == 'ruckig'
    assert str(err.value) == 'ruckig could not plan: ErrorSynchronizationCalculation'

    class Endless:
        duration = math.inf

        def __init__(self, dofs):
            pass

    class Finishing:
        """A ruckig that reports every plan finished."""

        def calculate(self, inp, trajectory):
            return Result.Finished

    monkeypatch.setattr(trajectory_module, 'Trajectory', Endless)
    with pytest.raises(PlanError) as err:
        calculate(Finishing(), inp, 3)
    assert err.value.reason == 'ruckig'
    assert str(err.value) == 'ruckig returned a plan of non-finite duration'


def test_a_move_on_the_border_of_two_ruckig_profiles_is_planned_within_the_limits():
    """
    0.15 m to 0.155 m at 0.1 m/s, 1 m/s^2, 20 m/s^3: the displacement is 2 a^3 / j^2.

    ruckig 0.19.4 alone fails on it in step 1 (and on about half of such moves); the retry with a
    jerk lower by 1e-9 plans it, and the plan keeps every limit, measured cycle by cycle.
    """
    import numpy as np
    from references import cycle_jerk
    from ruckig import RuckigError

    inp = InputParameter(1)
    inp.current_position, inp.target_position = [0.15], [0.155]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [0.1], [1.0], [20.0]
    try:
        Ruckig(1).calculate(inp, Trajectory(1))
        print('this ruckig plans the border move itself; the retry is not needed for it')
    except RuckigError:
        pass
    traj = new(start=(0.15, 0.15, 0.15))
    duration = traj.plan((0.155, 0.14, 0.15))
    assert duration == pytest.approx(ruckig_duration(0.1, 0.01), abs=1e-9)  # leg 2's 10 mm
    states = [traj.step() for _ in range(int(duration / DT) + 2)]
    np.testing.assert_allclose(states[-1].position, (0.155, 0.14, 0.15), rtol=0, atol=1e-15)
    assert not traj.moving
    acc = np.array([s.acceleration for s in states])
    vel = np.array([s.velocity for s in states])
    assert np.abs(acc).max() <= 1.0 + 1e-12 and np.abs(vel).max() <= 0.1 + 1e-12
    assert np.abs(cycle_jerk(acc, DT)).max() <= 20.0 * (1 + 1e-9)


def test_the_retry_lowers_the_jerk_by_a_part_in_a_billion_and_restores_the_input():
    seen = []

    class FailingOnce:
        """A ruckig that fails the first plan only."""

        def calculate(self, inp, trajectory):
            seen.append(list(inp.max_jerk))
            if len(seen) == 1:
                return Result.Error
            return Result.Finished

    inp = InputParameter(2)
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [0.1] * 2, [1.0] * 2, [20.0, 40.0]
    calculate(FailingOnce(), inp, 2)
    assert seen[0] == [20.0, 40.0] and list(inp.max_jerk) == [20.0, 40.0]
    for retried, jerk in zip(seen[1], (20.0, 40.0)):
        assert jerk * (1 - 2e-9) < retried < jerk
    seen.clear()

    class Failing:
        """A ruckig that fails every plan, each time with another code."""

        def calculate(self, inp, trajectory):
            seen.append(list(inp.max_jerk))
            if len(seen) == 1:
                return Result.ErrorInvalidInput
            return Result.ErrorSynchronizationCalculation

    with pytest.raises(PlanError, match=r'^ruckig could not plan: ErrorInvalidInput$'):
        calculate(Failing(), inp, 2)
    assert len(seen) == 3 and list(inp.max_jerk) == [20.0, 40.0]
    # in turn: a part in a billion lower, then a part in ten thousand
    for retried, jerk in zip(seen[2], (20.0, 40.0)):
        assert retried == pytest.approx(jerk * (1 - 1e-4), rel=1e-12)


def test_a_tool_plan_from_a_state_on_its_own_braking_curve_is_planned_within_the_limits():
    """
    A tool plan to the end of a LinuxCNC rapid, from a state braking at the plan's limits.

    ruckig 0.19 fails on it "in step 2" (also 1e-9 and 1e-5 lower in jerk, with phase and with
    time synchronization), so each such goal was refused and the head braked. A jerk 1e-4
    lower plans it (seen in point mode, tool interpolation, 1 kHz goals).
    """
    import numpy as np
    from ruckig import RuckigError, Synchronization

    inp = InputParameter(5)
    inp.synchronization = Synchronization.Phase
    inp.current_position = [0.00313578070624726, 0.0, 0.2232907219929512, 0.03311542961898491,
                            0.05519384464953198]
    inp.current_velocity = [0.0001221007403826202, 0.0, -0.0001221007403826199, 0.0012210074038262,
                            0.001221007263453343]
    inp.current_acceleration = [-0.04532330571175118, 0.0, 0.04532330571175115,
                                -0.4532330571175117, -0.4532330311036193]
    inp.target_position = [0.003136000000000002, 0.0, 0.2232905026990508, 0.0331176225565924,
                           0.05519603759432071]
    inp.max_velocity = [0.04719943738582452] * 3 + [0.4719943738582452] * 2
    inp.max_acceleration = [0.4455573779076738] * 3 + [4.455573779076738] * 2
    inp.max_jerk = [8.412023024138161] * 3 + [84.12023024138161] * 2
    try:
        Ruckig(5).calculate(inp, Trajectory(5))
        print('this ruckig plans the braking-curve move itself; the retry is not needed for it')
    except RuckigError:
        pass
    limits = [list(inp.max_velocity), list(inp.max_acceleration), list(inp.max_jerk)]
    plan = calculate(Ruckig(5), inp, 5)
    assert [inp.max_velocity, inp.max_acceleration, inp.max_jerk] == limits
    t = np.linspace(0.0, plan.duration, 2001)
    states = [plan.at_time(x) for x in t]
    end = states[-1][0]
    np.testing.assert_allclose(end, inp.target_position, rtol=0, atol=1e-10)  # ruckig's precision
    acc = np.array([s[2] for s in states])
    vel = np.array([s[1] for s in states])
    assert (np.abs(vel) <= np.array(inp.max_velocity) * (1 + 1e-12)).all()
    assert (np.abs(acc) <= np.array(inp.max_acceleration) * (1 + 1e-12)).all()
    jerk = np.diff(acc, axis=0) / np.diff(t)[:, None]
    assert (np.abs(jerk) <= np.array(inp.max_jerk) * (1 + 1e-6)).all()


# ---------------------------------------------------------------- state
def test_a_new_or_reset_or_adopted_trajectory_is_idle_at_its_state():
    traj = new()
    assert not traj.moving and traj.target is None and traj.sample(DT) == []
    assert traj.names == ('leg 1', 'leg 2', 'leg 3')
    traj.reset((0.14, 0.15, 0.16), velocity=(0.01, 0.0, -0.01), acceleration=(0.1, 0.2, 0.3))
    assert traj.state == SliderState((0.14, 0.15, 0.16), (0.01, 0.0, -0.01), (0.1, 0.2, 0.3))
    traj.plan((0.16,) * 3)
    traj.step()
    state = SliderState((0.15, 0.15, 0.15), (0.02, 0.0, 0.0), (0.0, 0.5, 0.0))
    traj.adopt(state)
    assert traj.state is state and not traj.moving and traj.target is None
    assert traj.step() is state


@pytest.mark.parametrize(
    'position, velocity',
    [((0.15, 0.15), None), ((0.15, 0.15, 0.15), (0.0, 0.0)), ((0.15, math.nan, 0.15), None)],
    ids=['short position', 'short velocity', 'nan'],
)
def test_a_state_of_the_wrong_length_or_not_finite_is_refused(position, velocity):
    traj = new()
    with pytest.raises(PlanError) as err:
        traj.reset(position, velocity=velocity)
    assert err.value.reason == 'non_finite'
    assert str(err.value).startswith('state must be 3 finite numbers each, got [')
    assert traj.state.position == (0.15,) * 3


@pytest.mark.parametrize('target', [(0.15, 0.15), (0.15, math.inf, 0.15)], ids=['short', 'inf'])
def test_a_target_of_the_wrong_length_or_not_finite_is_refused(target):
    traj = new()
    with pytest.raises(PlanError) as err:
        traj.plan(target)
    assert err.value.reason == 'non_finite'
    assert str(err.value).startswith('target must be 3 finite numbers, got (')
    assert not traj.moving


def test_limits_bounds_and_cycle_time_are_checked():
    traj = new()
    with pytest.raises(ValueError, match=r'^limits for 2 joints given to a 3-joint trajectory$'):
        traj.set_limits(MotionLimits((0.1,) * 2, (1.0,) * 2, (20.0,) * 2), STROKE)
    with pytest.raises(ValueError, match=r'^bounds must be one \(min, max\) pair or 3 of them$'):
        traj.set_limits(LIMITS, [STROKE] * 2)
    for bad in (0.0, -DT, math.inf, math.nan):
        with pytest.raises(ValueError, match=r'^cycle_time_s must be positive, got '):
            traj.set_cycle_time(bad)
    assert traj.cycle_time_s == DT


# ---------------------------------------------------------------- planning
def test_a_joint_at_its_target_to_the_snap_tolerance_is_put_there_without_motion():
    """1e-12 m (or m/s, m/s^2) is still 'there'; twice that is planned as a move."""
    traj = new(bounds=(-0.1, 0.1), start=(0.0,) * 3)
    assert traj.plan((1e-12,) * 3) == 0.0
    traj.reset((0.0,) * 3, velocity=(1e-12,) * 3)
    assert traj.plan((0.0,) * 3) == 0.0
    traj.reset((0.0,) * 3, acceleration=(1e-12,) * 3)
    assert traj.plan((0.0,) * 3) == 0.0
    traj.reset((0.0,) * 3)
    assert traj.plan((2e-12,) * 3) > 0.0


def test_the_stroke_tolerance_is_1e_12_inclusive_at_both_ends():
    # lo - 1e-12 and hi + 1e-12 are exactly 0.0 and 2e-12 here, and so is each plan's extremum
    traj = new(bounds=(1e-12, 0.1), start=(0.01,) * 3)
    assert min(e.lowest for e in position_extrema(traj.preview((0.0,) * 3))) == 0.0
    traj = new(bounds=(-0.1, 1e-12), start=(0.0,) * 3)
    assert max(e.highest for e in position_extrema(traj.preview((2e-12,) * 3))) == 2e-12
    with pytest.raises(PlanError) as err:
        traj.preview((4e-12, 0.0, 0.0))
    assert err.value.reason == 'stroke' and err.value.leg == 1


def test_stroke_refusals_use_the_given_joint_names_labels_and_units():
    traj = new(names=('X', 'Y', 'Z'), bound_labels=('x travel', 'y travel', 'z travel'))
    with pytest.raises(PlanError) as err:
        traj.plan((0.15, 0.2, 0.15))
    assert str(err.value).startswith('Y trajectory reaches 0.2 m above y travel max 0.195 m')
    assert err.value.leg == 2 and err.value.bound == 0.195
    traj = new(names=('a', 'b', 'tilt'), bound_labels=('s',) * 3, units=('m', 'm', 'rad'))
    with pytest.raises(PlanError) as err:
        traj.plan((0.15, 0.15, 0.1))
    assert str(err.value).startswith('tilt trajectory reaches 0.1 rad below s min 0.105 rad')


def test_hold_stops_on_the_plan_and_targets_where_it_ends():
    traj = new()
    traj.plan((0.19,) * 3)
    for _ in range(50):
        traj.step()
    t_stop = traj.hold()
    assert t_stop > 0.0
    target = traj.target
    while traj.moving:
        state = traj.step()
    assert state.position == target and state.velocity == (0.0,) * 3
    assert 0.15 < target[0] < 0.19


def test_hold_freezes_where_ruckig_cannot_even_plan_a_stop():
    traj = new(limits=MotionLimits((1e-3,) * 3, (1e6,) * 3, (1e-6,) * 3))
    traj.reset((0.15,) * 3, velocity=(1e-3,) * 3, acceleration=(1e6,) * 3)
    assert traj.hold() == 0.0
    assert traj.state == SliderState((0.15,) * 3, (0.0,) * 3, (0.0,) * 3) and not traj.moving


# ---------------------------------------------------------------- sampling
def test_step_advances_by_the_elapsed_time_and_ends_exactly_at_the_duration():
    traj = new()
    plan = traj.preview((0.16, 0.14, 0.15))
    traj.start(plan, (0.16, 0.14, 0.15))
    state = traj.step(0.0123)
    pos, vel, acc = plan.at_time(0.0123)
    assert state == SliderState(tuple(pos), tuple(vel), tuple(acc))
    state = traj.step(plan.duration - 0.0123)  # lands on the duration itself
    assert not traj.moving and state.velocity == (0.0,) * 3 and state.acceleration == (0.0,) * 3
    assert state.position == tuple(plan.at_time(plan.duration)[0])


def test_sample_covers_the_rest_of_the_plan_or_the_horizon():
    traj = new()
    duration = traj.plan((0.16, 0.14, 0.155))
    plan = traj._trajectory
    elapsed = 0.0
    for _ in range(10):
        traj.step()
        elapsed += DT  # the same sum step() makes
    rest = duration - elapsed
    samples = traj.sample(0.01)
    times = [t for t, _ in samples]
    assert times[0] == 0.01 and times[-1] == pytest.approx(rest, abs=1e-12)
    assert all(b > a for a, b in zip(times, times[1:]))
    for t, state in samples:
        pos, vel, acc = plan.at_time(elapsed + t)
        assert state == SliderState(tuple(pos), tuple(vel), tuple(acc))
    assert [t for t, _ in traj.sample(0.01, horizon_s=0.035)] == [0.01, 0.02, 0.03, 0.035]
    # less than a period left: one sample, at the end
    traj.step(rest - 0.004)
    assert [t for t, _ in traj.sample(0.01)] == [pytest.approx(0.004, abs=1e-12)]


# ---------------------------------------------------------------- position extrema
def every_plan_kind(test):
    """Run ``test`` for position and velocity plans under each synchronisation."""
    syncs = [Synchronization.Time, Synchronization.Phase, Synchronization.No]
    return pytest.mark.parametrize('interface', ['position', 'velocity'])(
        pytest.mark.parametrize('sync', syncs)(test)
    )


def random_plan(rng, interface, sync):
    """Return a 3-joint ruckig plan from a random moving state inside the stroke."""
    otg, inp = Ruckig(3), InputParameter(3)
    inp.synchronization = sync
    inp.current_position = [rng.uniform(*STROKE) for _ in range(3)]
    inp.current_velocity = [rng.uniform(-0.1, 0.1) for _ in range(3)]
    inp.current_acceleration = [rng.uniform(-1.0, 1.0) for _ in range(3)]
    if interface == 'velocity':
        inp.control_interface = ControlInterface.Velocity
        inp.target_velocity = [0.0] * 3
    else:
        inp.target_position = [rng.uniform(*STROKE) for _ in range(3)]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [0.1] * 3, [1.0] * 3, [20.0] * 3
    return calculate(otg, inp, 3)


@every_plan_kind
def test_position_extrema_hold_every_point_of_the_plan_and_are_reached(interface, sync):
    """Every sampled position lies in the range, and each end of the range is a real point."""
    rng = random.Random(17)
    for _ in range(60):
        traj = random_plan(rng, interface, sync)
        extrema = position_extrema(traj, velocity_interface=interface == 'velocity')
        samples = [traj.at_time(traj.duration * k / 400)[0] for k in range(401)]
        for i, ext in enumerate(extrema):
            assert ext.lowest <= min(p[i] for p in samples) + 1e-15
            assert ext.highest >= max(p[i] for p in samples) - 1e-15
            assert 0.0 <= ext.t_lowest <= traj.duration and 0.0 <= ext.t_highest <= traj.duration
            assert traj.at_time(ext.t_lowest)[0][i] == pytest.approx(ext.lowest, abs=1e-12)
            assert traj.at_time(ext.t_highest)[0][i] == pytest.approx(ext.highest, abs=1e-12)


@every_plan_kind
def test_phase_starts_leave_every_joints_jerk_constant_between_them(interface, sync):
    """No phase boundary is missed: between two starts each joint's acceleration is linear."""
    rng = random.Random(23)
    for _ in range(60):
        traj = random_plan(rng, interface, sync)
        starts = phase_starts(traj)
        assert starts[0] == 0.0 and starts == sorted(starts) and starts[-1] < traj.duration
        ends = starts[1:] + [traj.duration]
        for t0, t1 in zip(starts, ends):
            if t1 - t0 < 1e-6:
                continue
            lo, hi = t0 + 1e-9 * (t1 - t0), t1 - 1e-9 * (t1 - t0)
            a_lo, a_hi = traj.at_time(lo)[2], traj.at_time(hi)[2]
            for f in (0.1, 0.37, 0.5, 0.81):
                a = traj.at_time(lo + f * (hi - lo))[2]
                for i in range(3):
                    assert a[i] == pytest.approx(a_lo[i] + f * (a_hi[i] - a_lo[i]), abs=1e-9)


def test_ruckigs_own_extrema_are_wrong_where_ours_are_exact():
    """Why the stroke checks do not use Trajectory.position_extrema (pantor/ruckig #215)."""
    otg, inp = Ruckig(3), InputParameter(3)
    inp.current_position = [0.173, 0.174, 0.189]
    inp.current_velocity = [0.02, 0.07, 0.1]
    inp.target_position = [0.150, 0.144, 0.148]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [0.1] * 3, [1.0] * 3, [20.0] * 3
    traj = calculate(otg, inp, 3)
    peak = max(traj.at_time(traj.duration * k / 20000)[0][2] for k in range(20001))
    assert traj.position_extrema[2].max < 0.1936  # ruckig's: inside a 0.195 m stroke
    assert peak > 0.1963  # the plan: 1.4 mm beyond it
    assert position_extrema(traj)[2].highest == pytest.approx(peak, abs=1e-9)
    # a velocity-controlled stop from 0.15 m: ruckig says its minimum is 0
    stop, trajectory = InputParameter(1), Trajectory(1)
    stop.control_interface = ControlInterface.Velocity
    stop.current_position, stop.current_velocity = [0.15], [0.05]
    stop.target_velocity = [0.0]
    stop.max_velocity, stop.max_acceleration, stop.max_jerk = [0.1], [1.0], [20.0]
    assert Ruckig(1).calculate(stop, trajectory) == Result.Working
    assert trajectory.position_extrema[0].min == 0.0
    assert position_extrema(trajectory, velocity_interface=True)[0].lowest == 0.15


def test_a_plan_ruckig_calls_inside_the_stroke_but_that_overshoots_it_is_refused():
    traj = new(start=(0.173, 0.174, 0.189))
    traj.reset((0.173, 0.174, 0.189), velocity=(0.02, 0.07, 0.1))
    with pytest.raises(PlanError) as err:
        traj.plan((0.150, 0.144, 0.148))
    assert err.value.reason == 'stroke' and err.value.leg == 3
    assert err.value.value == pytest.approx(0.1963958, abs=1e-6)
    assert not traj.moving  # nothing started
