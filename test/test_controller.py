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

"""Trajectory and controller layers without ROS: limits respected, targets reached, never NaN."""

import math

import numpy as np
from prs3_ros.controller import GoalRejected, MeasurementRejected, SpindleHeadController
from prs3_ros.datatypes import MotionLimits
from prs3_ros.kinematics import pm1, pm2
from prs3_ros.trajectory import _JERK_RETRIES, PlanError, SliderTrajectory
import pytest
from references import cycle_jerk, platform_rotation
from ruckig import RuckigError

LIMITS = MotionLimits(
    max_velocity=(0.1, 0.08, 0.12), max_acceleration=(1.0, 0.8, 1.2), max_jerk=(20.0, 15.0, 25.0)
)
DT = 0.002


def run(ctl, cycles):
    outs = [ctl.step() for _ in range(cycles)]
    return outs


def assert_within_limits(outs, limits, dt):
    pos = np.array([o.state.position for o in outs])
    vel = np.array([o.state.velocity for o in outs])
    acc = np.array([o.state.acceleration for o in outs])
    assert np.isfinite(pos).all() and np.isfinite(vel).all()
    assert (np.abs(vel) <= np.array(limits.max_velocity) + 1e-9).all()
    assert (np.abs(acc) <= np.array(limits.max_acceleration) + 1e-9).all()
    fd_acc = np.diff(vel, axis=0) / dt
    assert (np.abs(fd_acc) <= np.array(limits.max_acceleration) + 1e-6).all()
    fd_vel = np.diff(pos, axis=0) / dt
    assert (np.abs(fd_vel) <= np.array(limits.max_velocity) + 1e-6).all()
    # jerk, measured from the commanded accelerations of consecutive cycles
    jerk = np.abs(cycle_jerk(acc, dt))
    assert (jerk <= np.array(limits.max_jerk) * (1 + 1e-6)).all(), jerk.max(axis=0)
    return jerk


@pytest.mark.parametrize('mech', [pm1(), pm2()], ids=['pm1', 'pm2'])
def test_step_goal_settles_on_inverse(mech):
    ctl = SpindleHeadController(mech, LIMITS, cycle_time_s=DT)
    goal = (0.2, -0.15, mech.home_z + 0.005)
    target = ctl.submit(*goal)
    outs = run(ctl, 1500)
    assert not outs[-1].moving
    np.testing.assert_allclose(outs[-1].state.position, mech.inverse(*goal), atol=1e-9)
    np.testing.assert_allclose(target, mech.inverse(*goal), atol=1e-15)
    # and that target is the goal pose by the legs' own geometry (not the inverse again): each
    # spherical joint at its link's length from its slider and in its leg plane
    x, y, phi = mech.parasitic(goal[0], goal[1])
    rot = platform_rotation(goal[0], goal[1], phi)
    p = np.array([x, y, goal[2]])
    for leg, d in zip(mech.legs, outs[-1].state.position):
        joint = p + rot @ np.asarray(leg.attach)
        slider = np.asarray(leg.base) + d * np.asarray(leg.rail)
        assert np.linalg.norm(joint - slider) == pytest.approx(leg.length, abs=1e-12)
        assert abs(np.dot(joint - np.asarray(leg.base), leg.normal)) < 1e-12
    jerk = assert_within_limits(outs, LIMITS, DT)
    assert (jerk.max(axis=0) > 0.9 * np.array(LIMITS.max_jerk)).all()  # the limit is used
    # parasitic offset once settled equals the closed form at the goal
    np.testing.assert_allclose(
        (outs[-1].x, outs[-1].y, outs[-1].phi), mech.parasitic(*goal[:2]), atol=1e-10
    )
    np.testing.assert_allclose((outs[-1].psi, outs[-1].theta, outs[-1].z), goal, atol=1e-10)
    # during motion it is the forward kinematics of the commanded sliders
    for out in outs[::37]:
        np.testing.assert_allclose(
            mech.inverse(out.psi, out.theta, out.z), out.state.position, atol=1e-10
        )
        np.testing.assert_allclose(
            (out.x, out.y, out.phi), mech.parasitic(out.psi, out.theta), atol=1e-12
        )
        assert 0 <= out.fk_iterations <= 3


def test_circle_stream_is_followed_without_stopping():
    mech = pm1()
    ctl = SpindleHeadController(mech, LIMITS, cycle_time_s=DT)
    outs = []
    # 200 goals/s, 500 Hz control: a goal every 2.5 cycles
    for k in range(2500):
        t = k * DT
        if k % 5 in (0, 2):
            psi, theta = (
                0.15 * math.sin(2 * math.pi * t / 4.0),
                0.15 * math.cos(2 * math.pi * t / 4.0),
            )
            ctl.submit(psi, theta, mech.home_z)
        outs.append(ctl.step())
    assert_within_limits(outs, LIMITS, DT)
    speed = np.linalg.norm([o.state.velocity for o in outs[500:]], axis=1)
    assert speed.min() > 1e-3, 'the head stopped between goals'
    # it tracks: after the start the commanded tilt stays near the goal circle
    radius = np.hypot([o.psi for o in outs[1000:]], [o.theta for o in outs[1000:]])
    assert np.abs(radius - 0.15).max() < 0.02


def test_rejected_goal_leaves_motion_untouched():
    mech = pm1()
    ctl = SpindleHeadController(mech, LIMITS, cycle_time_s=DT)
    ctl.submit(0.1, 0.1, mech.home_z)
    run(ctl, 20)
    before = ctl.trajectory.target
    for bad, limit in [
        ((math.nan, 0.0, mech.home_z), 'non_finite'),
        ((1.2, 0.0, mech.home_z), 'tilt'),
        ((0.0, 0.0, mech.home_z + 1.0), 'stroke'),
    ]:
        with pytest.raises(GoalRejected) as err:
            ctl.submit(*bad)
        assert err.value.limit == limit
        assert ctl.trajectory.target == before
    assert ctl.goals_rejected == 3 and ctl.goals_accepted == 1
    outs = run(ctl, 1000)
    np.testing.assert_allclose(
        outs[-1].state.position, mech.inverse(0.1, 0.1, mech.home_z), atol=1e-9
    )


def test_overshoot_beyond_stroke_is_refused_before_it_starts():
    mech = pm1()
    ctl = SpindleHeadController(mech, LIMITS, cycle_time_s=DT)
    lo, hi = mech.stroke
    # sliders near the top of the stroke, still moving up fast (e.g. a hand-over from another
    # planner)
    ctl.trajectory.reset((0.19, 0.19, 0.19), velocity=(0.1, 0.08, 0.1))
    with pytest.raises(GoalRejected) as err:
        ctl.submit(
            0.0, 0.0, mech.home_z + 0.04
        )  # its sliders at 0.19 m are inside the stroke; braking is not
    assert err.value.limit == 'trajectory_stroke' and err.value.value > hi and err.value.leg == 1
    assert 'above stroke max' in str(err.value)
    assert not ctl.trajectory.moving and ctl.trajectory.state.velocity == (0.1, 0.08, 0.1)
    # from a state that can still brake inside the stroke, a goal is accepted and the motion stays
    # inside
    ctl.trajectory.reset((0.185, 0.185, 0.185), velocity=(0.05, 0.05, 0.05))
    ctl.submit(0.0, 0.0, mech.home_z)
    outs = run(ctl, 1500)
    assert max(max(o.state.position) for o in outs) <= hi
    np.testing.assert_allclose(outs[-1].state.position, mech.inverse(*mech.home), atol=1e-9)


@pytest.mark.parametrize('side', [1.0, -1.0], ids=['max', 'min'])
def test_an_overshoot_of_micrometres_is_refused(side):
    """The stroke check has no slack: some um past the stroke is refused, short of it not."""
    from ruckig import ControlInterface, InputParameter, Result, Ruckig, Trajectory

    mech = pm1()
    lo, hi = mech.stroke
    end = hi if side > 0 else lo
    v = 0.05 * side

    def stopping_distance(k):  # ruckig's own time-optimal stop from v, per joint
        otg, inp, traj = Ruckig(1), InputParameter(1), Trajectory(1)
        inp.control_interface = ControlInterface.Velocity
        inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [v], [0.0]
        inp.target_velocity, inp.target_acceleration = [0.0], [0.0]
        inp.max_velocity = [LIMITS.max_velocity[k]]
        inp.max_acceleration = [LIMITS.max_acceleration[k]]
        inp.max_jerk = [LIMITS.max_jerk[k]]
        assert otg.calculate(inp, traj) == Result.Working
        return traj.at_time(traj.duration)[0][0]  # from 0 at constant sign of velocity

    stop = [stopping_distance(k) for k in range(3)]
    # the goal: all sliders 0.5 mm inside the end (zero tilt: every slider at the same place)
    offset = mech.home_z - mech.inverse(*mech.home)[0]
    target = end - side * 5e-4
    for over, refused in ((1e-4, True), (-1e-4, False)):
        ctl = SpindleHeadController(mech, LIMITS, cycle_time_s=DT)
        # moving towards the end so that braking alone ends `over` past it (the goal is inside)
        ctl.trajectory.reset(tuple(end + side * over - s for s in stop), velocity=(v, v, v))
        if refused:
            with pytest.raises(GoalRejected) as err:
                ctl.submit(0.0, 0.0, target + offset)
            e = err.value
            assert e.limit == 'trajectory_stroke' and e.bound == end and e.leg == 1
            assert ('above stroke max' if side > 0 else 'below stroke min') in str(e)
            assert 1e-6 < side * (e.value - end) < 2e-4  # well under a millimetre
        else:
            ctl.submit(0.0, 0.0, target + offset)
            outs = run(ctl, 1500)
            reached = [p for o in outs for p in o.state.position]
            assert (max(reached) <= hi) if side > 0 else (min(reached) >= lo)


def test_the_extrapolated_seed_saves_forward_kinematics_iterations():
    """In a 1 kHz sweep most cycles converge in one Newton step from the extrapolated seed."""
    limits = MotionLimits((0.1,) * 3, (1.0,) * 3, (20.0,) * 3)
    for mech in (pm1(), pm2()):
        ctl = SpindleHeadController(mech, limits, cycle_time_s=0.001)
        iterations = []
        for k in range(3000):
            t = k * 0.001
            if k % 5 == 0:  # a 200 Hz stream of a tilt circle
                w = 2 * math.pi * t
                ctl.submit(0.3 * math.sin(w), 0.3 * math.sin(w + 1.0), mech.home_z, stamp_s=t)
            iterations.append(ctl.step(t).fk_iterations)
        steady = np.array(iterations[200:])
        assert (steady >= 0).all() and steady.max() <= 2
        # from the plain previous solution one step suffices on under 5 % of these cycles; the
        # sweep is beyond the sliders' acceleration (24-31 % of the cycles in one step since
        # the tracker matches such a reference's motion, 36-47 % before)
        assert np.mean(steady == 1) > 0.2, np.bincount(steady)


def test_ruckig_error_makes_the_head_hold():
    mech = pm1()
    ctl = SpindleHeadController(mech, LIMITS, cycle_time_s=DT)
    ctl.submit(0.2, 0.0, mech.home_z)
    moving = run(ctl, 100)
    real = ctl.trajectory._otg

    class Failing:
        calls = 0

        def calculate(self, inp, trajectory):
            Failing.calls += 1
            if Failing.calls <= 1 + len(_JERK_RETRIES):  # the plan and its lower-jerk retries
                raise RuckigError('[ruckig] injected failure')
            return real.calculate(inp, trajectory)

    ctl.trajectory._otg = Failing()
    with pytest.raises(GoalRejected) as err:
        ctl.submit(-0.2, 0.0, mech.home_z)
    assert err.value.limit == 'ruckig' and 'injected' in str(err.value)
    assert ctl.holds == 1 and 'injected' in ctl.last_hold_reason
    outs = run(ctl, 500)
    assert_within_limits(moving + outs, LIMITS, DT)
    assert not outs[-1].moving and np.abs(outs[-1].state.velocity).max() == 0
    # the next valid goal works
    ctl.submit(0.0, 0.0, mech.home_z)
    outs = run(ctl, 1500)
    np.testing.assert_allclose(outs[-1].state.position, mech.inverse(*mech.home), atol=1e-9)


def test_start_at_a_measurement_and_refusals_name_the_leg():
    mech = pm1()
    ctl = SpindleHeadController(mech, LIMITS, cycle_time_s=DT)
    measured = mech.inverse(0.05, -0.05, mech.home_z)
    ctl.start_at(measured)
    out = ctl.step()
    np.testing.assert_allclose(out.state.position, measured)
    np.testing.assert_allclose((out.psi, out.theta), (0.05, -0.05), atol=1e-10)
    assert out.state.velocity == (0.0, 0.0, 0.0)
    with pytest.raises(MeasurementRejected) as err:
        ctl.start_at([math.nan, 0.1, 0.1])
    assert err.value.limit == 'non_finite'
    lo, hi = mech.stroke
    with pytest.raises(MeasurementRejected) as err:
        ctl.start_at([0.15, hi + 1e-6, 0.15])  # a micrometre outside is outside
    assert (err.value.limit, err.value.leg, err.value.bound) == ('stroke', 2, hi)
    assert 'leg 2' in str(err.value) and 'above stroke max' in str(err.value)
    assert ctl.measurements_rejected == 2
    np.testing.assert_allclose(ctl.step().state.position, measured)  # the state was kept
    ctl.submit(0.0, 0.0, mech.home_z)
    ctl.step()
    with pytest.raises(MeasurementRejected) as err:
        ctl.start_at(measured)
    assert err.value.limit == 'moving'


SLOW = MotionLimits(max_velocity=(0.01,) * 3, max_acceleration=(0.5,) * 3, max_jerk=(10.0,) * 3)


def moving_with_slow_limits_staged():
    """Return a controller moving to a goal, the limits ``SLOW`` staged on it."""
    mech = pm1()
    ctl = SpindleHeadController(mech, LIMITS, cycle_time_s=DT)
    ctl.submit(0.1, 0.0, mech.home_z)
    ctl.step()
    assert not ctl.configure(mech, SLOW)
    return mech, ctl, SLOW


def test_configuration_waits_for_rest():
    mech, ctl, slow = moving_with_slow_limits_staged()
    assert ctl.pending_configuration and ctl.limits is LIMITS
    run(ctl, 1000)
    assert not ctl.pending_configuration and ctl.limits is slow
    ctl.submit(0.0, 0.0, mech.home_z)
    outs = run(ctl, 3000)
    assert_within_limits(outs, slow, DT)


def test_a_goal_at_the_first_moment_of_rest_runs_at_the_staged_limits():
    """A goal taken before the cycle that would apply a staged change is planned after it."""
    mech, ctl, slow = moving_with_slow_limits_staged()
    steps = 0
    while ctl.moving:  # stop at the very cycle the head came to rest
        ctl.step()
        steps += 1
        assert steps < 5000
    assert ctl.pending_configuration  # no cycle at rest has run yet
    ctl.submit(-0.1, 0.05, mech.home_z)  # the node takes goals before it steps
    assert not ctl.pending_configuration and ctl.limits is slow
    outs = run(ctl, 4000)
    assert_within_limits(outs, slow, DT)
    speed = max(max(map(abs, o.state.velocity)) for o in outs)
    assert 0.009 < speed <= 0.01 + 1e-12


def test_trajectory_samples_for_joint_trajectory_output():
    traj = SliderTrajectory(LIMITS, (0.105, 0.195), cycle_time_s=DT, start=(0.15, 0.15, 0.15))
    duration = traj.plan((0.16, 0.14, 0.155))
    samples = traj.sample(0.01)
    times = [t for t, _ in samples]
    assert all(b > a for a, b in zip(times, times[1:]))
    assert times[-1] == pytest.approx(duration)
    assert (
        samples[-1][1].velocity == (0.0, 0.0, 0.0)
        or max(map(abs, samples[-1][1].velocity)) < 1e-12
    )
    np.testing.assert_allclose(samples[-1][1].position, (0.16, 0.14, 0.155), atol=1e-9)
    with pytest.raises(PlanError):
        traj.plan((math.nan, 0.15, 0.15))
    assert traj.target == (0.16, 0.14, 0.155)


def test_a_few_ulps_from_target_do_not_make_ruckig_swing():
    """Regression: with phase sync, ruckig swung by micrometres for a 5e-17 m displacement."""
    tool = MotionLimits(
        max_velocity=(0.05, 0.05, 0.05, 0.5, 0.5),
        max_acceleration=(0.5, 0.5, 0.5, 5.0, 5.0),
        max_jerk=(10.0, 10.0, 10.0, 100.0, 100.0),
    )
    z0 = 0.2248717526990508
    traj = SliderTrajectory(
        tool, [(-1.0, 1.0)] * 5, cycle_time_s=DT, start=(0.0, 0.0, z0, 0.0, 0.12), phase_sync=True
    )
    # the state and goal the node logged when it happened (a tool-mode RTCP stream)
    traj.reset(
        (
            2.6251768650127324e-46,
            9.275624923044988e-45,
            0.22487175269905077,
            1.0666666666666667e-06,
            0.11999999448287511,
        ),
        velocity=(
            -1.6933166972247356e-46,
            -5.983052330194067e-45,
            1.7887782730111827e-17,
            0.0008,
            -4.137843662635708e-06,
        ),
        acceleration=(
            -8.466583486123678e-44,
            -2.991526165097033e-42,
            8.943891365055913e-15,
            0.4,
            -0.002068921831317854,
        ),
    )
    traj.plan((0.0, 0.0, z0, 0.0024727301351972998, 0.11997452065200546))
    zs = [traj.step().position[2] for _ in range(200)]
    assert max(abs(z - z0) for z in zs) < 1e-15


def test_near_limit_notes_name_the_joint_and_the_limit():
    mech = pm1(tilt_max=(0.3, 0.3))
    ctl = SpindleHeadController(mech, LIMITS, cycle_time_s=DT)
    ctl.trajectory.reset((0.1055, 0.15, 0.194))
    out = ctl.step()
    notes = ctl.near_limits(out)
    assert any('leg 1 at 0.1055 m' in n and 'stroke min 0.105 m' in n for n in notes), notes
    assert any('leg 3 at 0.194 m' in n and 'stroke max 0.195 m' in n for n in notes), notes
    assert not any('leg 2' in n for n in notes)
    ctl.trajectory.reset(mech.inverse(0.297, 0.0, mech.home_z))
    assert any('tilt psi' in n for n in ctl.near_limits(ctl.step()))
