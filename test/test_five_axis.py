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
Five-axis controller without ROS.

Tool interpolation keeps the tip on the line, joint interpolation reports its deviation, both keep
every joint inside its limits.
"""

import math

import numpy as np
from prs3_ros.config import build_settings, load_parameters
from prs3_ros.controller import GoalRejected, MeasurementRejected
from prs3_ros.datatypes import MotionLimits
from prs3_ros.five_axis import FiveAxisController
from prs3_ros.kinematics import pm1, pm2, WorkspaceError
from prs3_ros.machine import Machine
import pytest
from references import central_velocity, segment_distance
from ros_probe import REPO

DT = 0.002
JOINT = MotionLimits(
    max_velocity=(0.2, 0.2, 0.1, 0.1, 0.1),
    max_acceleration=(2.0, 2.0, 1.0, 1.0, 1.0),
    max_jerk=(40.0, 40.0, 20.0, 20.0, 20.0),
)
TOOL = MotionLimits(
    max_velocity=(0.1, 0.1, 0.05, 0.5, 0.5),
    max_acceleration=(1.0, 1.0, 0.5, 5.0, 5.0),
    max_jerk=(20.0, 20.0, 10.0, 100.0, 100.0),
)


def machine(head=None):
    return Machine(head or pm1(tilt_max=(0.5236, 0.5236)), tool_offset=(0.0, 0.0, -0.12))


def tip_at_home(m):
    head = m.head
    return m.tip_of(0.0, 0.0, 0.0, 0.0, head.home_z, 0.0, 0.0, 0.0)


def run(ctl, cycles):
    return [ctl.step() for _ in range(cycles)]


def check_joint_limits(outs, limits=JOINT, dt=DT):
    pos = np.array([o.state.position for o in outs])
    vel = np.array([o.state.velocity for o in outs])
    assert np.isfinite(pos).all() and np.isfinite(vel).all()
    assert (np.abs(vel) <= np.array(limits.max_velocity) * (1 + 1e-9)).all(), np.abs(vel).max(
        axis=0
    )
    acc = np.diff(vel, axis=0) / dt
    assert (np.abs(acc) <= np.array(limits.max_acceleration) * (1 + 1e-6)).all(), np.abs(acc).max(
        axis=0
    )
    # the jerk as a drive differentiating the commands sees it, from the velocities and from
    # the commanded accelerations
    jerk = np.diff(acc, axis=0) / dt
    assert (np.abs(jerk) <= np.array(limits.max_jerk) * (1 + 1e-6)).all(), np.abs(jerk).max(axis=0)
    commanded = np.diff([o.state.acceleration for o in outs], axis=0) / dt
    assert (np.abs(commanded) <= np.array(limits.max_jerk) * (1 + 1e-6)).all(), np.abs(
        commanded
    ).max(axis=0)


@pytest.mark.parametrize(
    'head', [pm1(tilt_max=(0.5236, 0.5236)), pm2(tilt_max=(0.5236, 0.5236))], ids=['pm1', 'pm2']
)
def test_tool_interpolation_keeps_the_tip_on_the_line(head):
    m = machine(head)
    ctl = FiveAxisController(m, JOINT, TOOL, cycle_time_s=DT, interpolation='tool')
    a = tip_at_home(m)
    b = (a[0] + 0.03, a[1] - 0.02, a[2] + 0.005)
    ctl.submit(a, 0.0, 0.0)
    run(ctl, 50)
    target = ctl.submit(b, 0.25, -0.2)
    outs = run(ctl, 2000)
    assert not outs[-1].moving
    for o in outs:
        assert segment_distance(o.tip, a, b) < 1e-9
        # the commanded joints really put the tip there
        back = m.forward(o.state.position)
        assert max(abs(p - q) for p, q in zip(back.tip, o.tip)) < 1e-9
    np.testing.assert_allclose(outs[-1].state.position, target, atol=1e-9)
    check_joint_limits(outs)
    assert ctl.last_move_deviation_m < 1e-9
    # the commanded velocities are the rate of the commanded positions
    pos = np.array([o.state.position for o in outs])
    vel = np.array([o.state.velocity for o in outs])
    np.testing.assert_allclose(vel[1:-1], central_velocity(pos, DT), atol=2e-4)


def test_a_wrong_inverse_shows_on_the_reported_tip(monkeypatch):
    """tcp_pose is the forward kinematics of the commanded joints, so a biased inverse shows."""
    m = machine()
    real = Machine.inverse_with_pose

    def biased(self, tip, psi, theta, *args, **kwargs):
        q, pose = real(self, tip, psi, theta, *args, **kwargs)
        return (q[0] + 1.2e-4, *q[1:]), pose  # 0.12 mm on X

    ctl = FiveAxisController(m, JOINT, TOOL, cycle_time_s=DT, interpolation='tool')
    a = tip_at_home(m)
    b = (a[0] + 0.03, a[1] - 0.02, a[2] + 0.005)
    ctl.submit(a, 0.0, 0.0)
    run(ctl, 50)
    ctl.submit(b, 0.25, -0.2)
    monkeypatch.setattr(Machine, 'inverse_with_pose', biased)  # planned right, commanded wrong
    outs = run(ctl, 300)
    worst = max(segment_distance(o.tip, a, b) for o in outs)
    assert worst > 0.5 * 1.2e-4, worst


def test_tool_limits_are_scaled_when_a_joint_would_exceed_its_own():
    m = machine()
    slow_joints = MotionLimits(
        max_velocity=(0.2, 0.2, 0.02, 0.02, 0.02),
        max_acceleration=(2.0, 2.0, 0.2, 0.2, 0.2),
        max_jerk=(40.0,) * 2 + (20.0,) * 3,
    )
    ctl = FiveAxisController(m, slow_joints, TOOL, cycle_time_s=DT, interpolation='tool')
    a = tip_at_home(m)
    ctl.submit(a, 0.3, 0.0)
    outs = run(ctl, 4000)
    assert ctl.last_limit_scale < 0.9  # it had to slow down
    check_joint_limits(outs, slow_joints)
    assert (
        max(np.abs([o.state.velocity for o in outs]).max(axis=0)[2:]) > 0.5 * 0.02
    )  # but not crawl


def test_joint_interpolation_reports_the_deviation_from_the_line():
    m = machine()
    ctl = FiveAxisController(m, JOINT, TOOL, cycle_time_s=DT, interpolation='joint')
    a = tip_at_home(m)
    ctl.submit(a, 0.0, 0.0)
    run(ctl, 10)
    b = (a[0] + 0.02, a[1], a[2])
    ctl.submit(b, 0.3, 0.2)
    outs = run(ctl, 3000)
    assert not outs[-1].moving
    measured = max(segment_distance(o.tip, a, b) for o in outs)
    assert ctl.last_move_deviation_m == pytest.approx(measured, abs=1e-12)
    assert measured > 1e-4  # joint space really bends the tip path
    np.testing.assert_allclose(outs[-1].tip, b, atol=1e-9)
    check_joint_limits(outs)


def test_bad_tip_goals_refused_motion_untouched():
    m = machine()
    ctl = FiveAxisController(m, JOINT, TOOL, cycle_time_s=DT, interpolation='tool')
    a = tip_at_home(m)
    ctl.submit((a[0] + 0.01, a[1], a[2]), 0.1, 0.0)
    run(ctl, 10)
    before = ctl.trajectory.target
    for goal, limit in [
        (((0.5, 0.0, a[2]), 0.0, 0.0), 'xy_travel'),
        (((0.0, 0.0, a[2] + 0.2), 0.0, 0.0), 'stroke'),
        (((math.nan, 0.0, a[2]), 0.0, 0.0), 'non_finite'),
        (((0.0, 0.0, a[2]), 0.9, 0.0), 'tilt'),
    ]:
        with pytest.raises(GoalRejected) as err:
            ctl.submit(*goal)
        assert err.value.limit == limit
        assert ctl.trajectory.target == before
    outs = run(ctl, 2000)
    np.testing.assert_allclose(outs[-1].tip, (a[0] + 0.01, a[1], a[2]), atol=1e-9)


@pytest.mark.parametrize('mode', ['joint', 'tool'])
def test_idle_start_holds_the_start_joints_and_mode_switch_keeps_them(mode):
    m = machine()
    ctl = FiveAxisController(m, JOINT, TOOL, cycle_time_s=DT, interpolation=mode)
    start = (0.0, 0.0) + m.head.inverse_tuple(*m.head.home)
    for out in run(ctl, 5):
        np.testing.assert_allclose(out.state.position, start, atol=1e-12)
        np.testing.assert_allclose(out.tip, tip_at_home(m), atol=1e-12)
    a = tip_at_home(m)
    ctl.submit((a[0] + 0.01, a[1], a[2]), 0.1, 0.05)
    end = run(ctl, 1500)[-1]
    other = 'tool' if mode == 'joint' else 'joint'
    assert ctl.configure(m, JOINT, TOOL, other)
    for out in run(ctl, 5):
        np.testing.assert_allclose(out.state.position, end.state.position, atol=1e-12)
    ctl.submit(a, 0.0, 0.0)
    np.testing.assert_allclose(run(ctl, 2000)[-1].state.position, start, atol=1e-9)


def test_tool_mode_samples_for_joint_trajectory_output():
    m = machine()
    ctl = FiveAxisController(m, JOINT, TOOL, cycle_time_s=DT, interpolation='tool')
    a = tip_at_home(m)
    target = ctl.submit((a[0] + 0.02, a[1] + 0.01, a[2]), 0.2, -0.1)
    samples = ctl.sample(0.01)
    times = [t for t, _ in samples]
    assert all(b > a for a, b in zip(times, times[1:]))
    np.testing.assert_allclose(samples[-1][1].position, target, atol=1e-9)
    assert max(map(abs, samples[-1][1].velocity)) < 1e-6
    for _, s in samples:
        assert np.isfinite(s.position).all() and np.isfinite(s.velocity).all()
        assert (np.abs(s.velocity) <= np.array(JOINT.max_velocity) * 1.01).all()
        back = m.forward(s.position)  # every sampled joint set keeps the tip on the line
        assert segment_distance(back.tip, a, (a[0] + 0.02, a[1] + 0.01, a[2])) < 1e-9


def test_five_axis_start_at_a_measurement():
    m = machine()
    ctl = FiveAxisController(m, JOINT, TOOL, cycle_time_s=DT, interpolation='tool')
    measured = (0.01, -0.02) + m.head.inverse_tuple(0.05, -0.04, m.head.home_z)
    ctl.start_at(measured)
    out = ctl.step()
    np.testing.assert_allclose(out.state.position, measured, atol=1e-12)
    assert (out.psi, out.theta) == pytest.approx((0.05, -0.04), abs=1e-10)
    with pytest.raises(MeasurementRejected) as err:
        ctl.start_at((math.nan,) * 5)
    assert err.value.limit == 'non_finite'
    with pytest.raises(MeasurementRejected) as err:
        ctl.start_at((m.x_travel[1] + 1e-3,) + measured[1:])
    assert (err.value.limit, err.value.leg) == ('travel', 1)
    ctl.submit(tip_at_home(m), 0.0, 0.0)
    ctl.step()
    with pytest.raises(MeasurementRejected):
        ctl.start_at(measured)


def test_a_hold_in_tool_interpolation_keeps_every_joint_in_its_limits():
    """Regression (found by test_properties): the tool-space stop ignored the sliders' limits."""
    m = machine()
    joint = MotionLimits(
        JOINT.max_velocity, JOINT.max_acceleration[:2] + (0.3,) * 3, JOINT.max_jerk
    )
    ctl = FiveAxisController(m, joint, TOOL, cycle_time_s=DT, interpolation='tool')
    tip = tip_at_home(m)
    ctl.submit((tip[0], tip[1], tip[2] + 0.03125), 0.0, 0.0)
    outs = [ctl.step() for _ in range(28)]
    ctl.hold('test')
    outs += [ctl.step() for _ in range(400)]
    vel = np.array([o.state.velocity for o in outs])
    acc = np.diff(vel, axis=0) / DT
    assert (np.abs(acc) <= np.array(joint.max_acceleration) + 1e-6).all(), np.abs(acc).max(0)
    assert (np.abs(vel) <= np.array(joint.max_velocity) * (1 + 1e-9)).all()
    assert not outs[-1].moving and max(map(abs, outs[-1].state.velocity)) == 0.0
    # and the tool planner took over again where the joints stopped
    assert ctl.trajectory is ctl.tool
    np.testing.assert_allclose(ctl.tool.state.position[:3], outs[-1].tip, atol=1e-12)


@pytest.mark.parametrize('interpolation', ['joint', 'tool'])
def test_an_rtcp_stream_holds_the_tip_in_process(interpolation):
    """Stamped tip goals at 100 Hz (tip held, tool axis circling), followed at 500 Hz."""
    m = machine()
    ctl = FiveAxisController(m, JOINT, TOOL, cycle_time_s=DT, interpolation=interpolation)
    tip = tip_at_home(m)
    outs, times = [], []
    amplitude, period = 0.1, 3.0
    for k in range(2000):  # 4 s
        t = k * DT
        if k % 5 == 0:  # 100 Hz; the circle's radius grows smoothly over the first second
            w = 2 * math.pi * t / period
            ramp = 0.5 * (1.0 - math.cos(math.pi * min(1.0, t)))
            ctl.submit(tip, ramp * amplitude * math.sin(w), ramp * amplitude * math.cos(w), t)
        outs.append(ctl.step(t))
        times.append(t)
    moving = [o for o, t in zip(outs, times) if t > 1.2]
    assert max(max(map(abs, o.state.velocity)) for o in moving) > 1e-3  # it really moved
    for o in moving:
        back = m.forward(o.state.position)  # the reported pose is that of the commanded joints
        np.testing.assert_allclose(back.tip, o.tip, atol=1e-12)
        np.testing.assert_allclose((back.x, back.y, back.phi), (o.x, o.y, o.phi), atol=1e-12)
        assert math.dist(o.tip, tip) < 1e-6
        assert o.fk_iterations >= 0
    check_joint_limits(outs)
    pos = np.array([o.state.position for o in moving])
    vel = np.array([o.state.velocity for o in moving])
    np.testing.assert_allclose(vel[1:-1], central_velocity(pos, DT), atol=1e-4)


def test_a_forward_kinematics_failure_repeats_the_last_cycle(monkeypatch):
    from prs3_ros.kinematics import ConvergenceError

    m = machine()
    ctl = FiveAxisController(m, JOINT, TOOL, cycle_time_s=DT)
    a = tip_at_home(m)
    ctl.submit((a[0] + 0.01, a[1], a[2]), 0.1, 0.0)
    last = run(ctl, 20)[-1]
    real = m.head.forward_solve

    def failing(*args, **kwargs):
        raise ConvergenceError('injected', reason='diverged', iterations=0, residual=1.0)

    monkeypatch.setattr(type(m.head), 'forward_solve', failing)
    out = ctl.step()
    monkeypatch.setattr(type(m.head), 'forward_solve', real)
    assert ctl.fk_failures == 1 and out.fk_iterations == -1
    assert out.state == last.state and out.tip == last.tip
    assert (out.psi, out.theta, out.z, out.x, out.y, out.phi) == (
        last.psi, last.theta, last.z, last.x, last.y, last.phi
    )  # fmt: skip
    assert out.moving  # the motion goes on: the next cycle solves again
    after = ctl.step()
    assert after.fk_iterations >= 0 and after.state != last.state


def test_a_tool_plan_keeps_every_joints_jerk_where_tilt_and_tip_jerks_add_up():
    """
    The tool limits bound each tool coordinate's jerk; a slider's is the sum of their shares.

    A goal that reverses the tilt while the head moves towards another: each tool coordinate's
    jerk within its limit, a slider's 1.22 times its own before the joints' jerk was checked.
    """
    m = machine()
    ctl = FiveAxisController(m, JOINT, TOOL, cycle_time_s=DT, interpolation='tool')
    a = tip_at_home(m)
    ctl.submit(a, 0.0, 0.0)
    outs = run(ctl, 5)
    ctl.submit((a[0] + 0.00506, a[1] + 0.01836, a[2] - 0.00261), 0.0316, 0.0564)
    outs += run(ctl, 99)
    ctl.submit((a[0] + 0.01393, a[1] - 0.01418, a[2] - 0.00187), 0.2460, -0.2742)
    outs += run(ctl, 1500)
    assert not outs[-1].moving
    check_joint_limits(outs)
    jerk = np.abs(np.diff([o.state.acceleration for o in outs], axis=0) / DT)
    assert jerk.max(axis=0)[2:].max() > 0.8 * 20.0  # a slider near its jerk limit: not crawling


def commanded_velocity(ctl, trajectory, t):
    """Return the joint velocities a cycle at ``t`` of a tool plan commands (``_step_tool``)."""
    pos, vel = trajectory.at_time(min(t, trajectory.duration))[:2]
    e = 1e-4
    ahead = [p + e * v for p, v in zip(pos, vel)]
    behind = [p - e * v for p, v in zip(pos, vel)]
    qa = ctl.machine.inverse(ahead[:3], ahead[3], ahead[4], check=False)
    qb = ctl.machine.inverse(behind[:3], behind[3], behind[4], check=False)
    return (np.array(qa) - np.array(qb)) / (2 * e)


def scalar_limit_ratios(ctl, trajectory, samples=40, before=None):
    """
    Return a tool plan's joint-limit ratios by their definition, one scalar inverse each.

    ``before``: ``(joints, h, velocities, velocities)``, the joints and velocities ``h`` before
    the plan's start and the velocities at it, for the jerk across it: six times the third
    divided difference at ``-h, 0, dt, 2 dt``, and the changes of the mean accelerations
    between the commanded velocities there (the first two cycles' as the output derives them).
    """
    from prs3_ros.trajectory import phase_starts

    dt, duration, lim = ctl.tool.cycle_time_s, trajectory.duration, ctl.joint_limits

    def joints(t):
        pos = trajectory.at_time(min(max(t, 0.0), duration))[0]
        return np.array(ctl.machine.inverse(pos[:3], pos[3], pos[4], check=False))

    count = max(1, min(samples, math.ceil(duration / dt)))
    times = [min(dt, duration)] + [k * duration / count for k in range(1, count + 1)]
    motion, jerk = 0.0, 0.0
    for t in times:
        q, qa, qb, qc = joints(t), joints(t + dt), joints(t - dt), joints(t + 2 * dt)
        motion = max(
            motion,
            np.max(np.abs(qa - qb) / (2 * dt) / lim.max_velocity),
            np.sqrt(np.max(np.abs(qa - 2 * q + qb) / dt**2 / lim.max_acceleration)),
        )
        if t >= dt:
            jerk = max(jerk, np.max(np.abs(qc - 3 * qa + 3 * q - qb) / dt**3 / lim.max_jerk))
    if before is not None and duration >= dt:
        q_before, h = before[:2]
        ts = (-h, 0.0, dt, 2 * dt)
        qs = (np.asarray(q_before), joints(0.0), joints(dt), joints(2 * dt))

        def divided(i, j):  # the divided difference over ts[i..j]
            if i == j:
                return qs[i]
            return (divided(i + 1, j) - divided(i, j - 1)) / (ts[j] - ts[i])

        jerk = max(jerk, np.max(np.abs(6.0 * divided(0, 3)) / lim.max_jerk))

        v1, v2 = (commanded_velocity(ctl, trajectory, t) for t in (dt, 2 * dt))
        vb, v0 = np.array(before[2]), np.array(before[3])
        a0, a1, a2 = (v0 - vb) / h, (v1 - v0) / dt, (v2 - v1) / dt
        jerk = max(jerk, np.max(np.abs(a1 - a0) / (0.5 * (h + dt)) / lim.max_jerk))
        jerk = max(jerk, np.max(np.abs(a2 - a1) / dt / lim.max_jerk))
        motion = max(motion, np.sqrt(np.max(np.maximum(abs(a1), abs(a2)) / lim.max_acceleration)))
    starts = [0.0]
    for t in phase_starts(trajectory)[1:] + [duration]:
        if t - starts[-1] >= 1.5 * dt or t == duration:
            starts.append(t)
    for t0, t1 in zip(starts, starts[1:]):
        m = max(0.5 * (t0 + t1), 1.5 * dt)
        q0, q1, q2, q3 = (joints(m + k * dt) for k in (-1.5, -0.5, 0.5, 1.5))
        jerk = max(jerk, np.max(np.abs(q3 - 3 * q2 + 3 * q1 - q0) / dt**3 / lim.max_jerk))
    return motion / 0.98, jerk ** (1 / 3) / 0.98


def test_the_batched_joint_limit_check_is_its_scalar_definition():
    m = machine()
    rng = np.random.default_rng(8)
    a = tip_at_home(m)
    for _ in range(12):
        ctl = FiveAxisController(m, JOINT, TOOL, cycle_time_s=DT, interpolation='tool')
        ctl.submit(a, 0.0, 0.0)
        run(ctl, 5)
        tip = tuple(np.array(a) + rng.uniform(-1.0, 1.0, 3) * (0.02, 0.02, 0.005))
        ctl.submit(tip, *rng.uniform(-0.3, 0.3, 2))
        run(ctl, int(rng.integers(0, 60)))  # from rest or moving
        target = tuple(np.array(a) + rng.uniform(-1.0, 1.0, 3) * (0.02, 0.02, 0.005))
        trajectory = ctl.tool.preview(target + tuple(rng.uniform(-0.3, 0.3, 2)))
        got = ctl._joint_limit_ratios(trajectory)
        assert got == pytest.approx(scalar_limit_ratios(ctl, trajectory), rel=1e-9, abs=1e-12)
        for h in (DT, rng.uniform(0.3, 3.0) * DT):  # the cycle before on time, early or late
            before = (np.array(ctl._previous.state.position), h) + ctl._before()[2:]
            across = ctl._joint_limit_ratios(trajectory, before=before)
            assert across == pytest.approx(
                scalar_limit_ratios(ctl, trajectory, before=before), rel=1e-9, abs=1e-12
            )
            assert across[0] >= got[0]
        # velocities before the start that the plan's first cycle continues without a jerk,
        # but not its second: the change of the mean acceleration from the first cycle on
        h = rng.uniform(0.3, 3.0) * DT
        v1 = commanded_velocity(ctl, trajectory, DT)
        v0 = v1 + rng.uniform(-1.0, 1.0, 5) * 1e-3
        before = (np.array(ctl._previous.state.position), h, v0 - (v1 - v0) * h / DT, v0)
        across = ctl._joint_limit_ratios(trajectory, before=before)
        assert across == pytest.approx(  # differences of velocities, each one of inverses
            scalar_limit_ratios(ctl, trajectory, before=before), rel=1e-8, abs=1e-12
        )
        assert across[1] > 1.0  # refused: a mean acceleration change of up to 0.5 m/s^2 a cycle
        assert ctl._joint_limit_ratios(trajectory, jerk=False) == (
            pytest.approx(got[0], rel=1e-12),
            0.0,
        )
        # two samples: the first cycle and the plan's middle, where a rest-to-rest plan is fastest
        assert ctl._joint_limit_ratios(trajectory, 2, jerk=False)[0] == pytest.approx(
            scalar_limit_ratios(ctl, trajectory, samples=2)[0], rel=1e-9, abs=1e-12
        )


def test_point_goals_between_late_cycles_are_planned_and_keep_the_jerk():
    """
    A goal every cycle, re-planned in tool space, while some cycles come late.

    The jerk across each plan's start is taken from the joints of the cycle before the last:
    read as a period before when it was 1.75 periods, a late cycle's motion looked like a jerk
    thousands of times the limit, each plan was slowed six times and overshot the travel (live,
    ``rtcp.ngc`` in point mode: 433 goals refused, 0.49 rad off). With the real spacing every
    goal is taken and the commanded jerk, over the cycles' own times, stays within the limits.
    """
    m = machine()
    ctl = FiveAxisController(m, JOINT, TOOL, cycle_time_s=DT, interpolation='tool')
    a = np.array(tip_at_home(m))
    t, outs, times = 0.0, [], []
    for k in range(1, 900):
        late = k % 7 == 0
        t += DT * (1.75 if late else 1.0)
        u = min(t, 1.0)  # a line at 20 mm/s while the tilt turns, then held
        tip = a + (0.02 * u, -0.01 * u, 0.003 * u)
        ctl.submit(tuple(tip), 0.2 * u, -0.1 * u)
        outs.append(ctl.step(now_s=t))
        times.append(t)
    assert ctl.goals_rejected == 0
    # as a drive differentiating the commanded velocities sees it: each cycle's mean acceleration
    # over its own interval, their change over the spacing of the intervals' middles
    vel, h = np.array([o.state.velocity for o in outs]), np.diff(times)[:, None]
    mean_acc = np.diff(vel, axis=0) / h
    jerk = np.abs(np.diff(mean_acc, axis=0)) / (0.5 * (h[1:] + h[:-1]))
    assert (jerk <= np.array(JOINT.max_jerk) * 1.01).all(), jerk.max(axis=0)
    assert math.dist(outs[-1].tip, a + (0.02, -0.01, 0.003)) < 1e-3


@pytest.mark.parametrize('rate_hz, scale', [(500.0, 1.5), (1000.0, 1.3)])
def test_point_goals_of_a_rapid_from_rest_keep_the_commanded_velocities_jerk(rate_hz, scale):
    """
    A G0 of X, Z and both tilts from rest, streamed at 1 kHz, each goal planned in tool space.

    LinuxCNC starts it with an acceleration step on every axis (``scale`` times 48 mm/s^2 on
    X, 30 and 50 deg/s^2 on the tilts: the final rapid of a CAM program). Every cycle starts a
    plan from the last one's state; the jerk across a plan's start was taken from the joints'
    positions only, and the velocities the cycles command, as a drive differentiates them,
    had a jerk up to 1.015 times the limit.
    """
    params = load_parameters(REPO / 'config' / 'pm1_xy.yaml')
    params['control_rate_hz'], params['tracking'] = rate_hz, 'point'
    ctl = FiveAxisController.from_settings(build_settings(params))
    dt = ctl.cycle_time_s
    home = np.array(tip_at_home(ctl.machine) + (0.0, 0.0))
    start = home + (-0.0095, 0.0, 0.005, math.radians(-6.0), math.radians(-10.0))
    acc = np.array([0.048, 0.0, -0.025, math.radians(30.0), math.radians(50.0)]) * scale

    def setpoint(t):  # accelerate for 0.45 s, then brake: a trapezoid without a cruise
        u = min(max(t, 0.0), 0.45)
        w = min(max(t - 0.45, 0.0), 0.45)
        return start + acc * (0.5 * u * u + 0.45 * w - 0.5 * w * w)

    ctl.submit(tuple(start[:3]), *start[3:])
    for k in range(1, 400):  # at rest on the start
        ctl.step(now_s=k * dt)
    t0, taken, vel = 399 * dt, 0, []
    for c in range(1, int(1.2 / dt)):
        while (taken + 1) * 0.001 <= c * dt + 1e-12:
            taken += 1
            p = setpoint(taken * 0.001)
            ctl.submit(tuple(p[:3]), *p[3:])
        vel.append(ctl.step(now_s=t0 + c * dt).state.velocity)
    assert ctl.goals_rejected == 0
    jerk = np.abs(np.diff(np.array(vel), n=2, axis=0)) / dt**2
    assert (jerk <= np.array(ctl.joint_limits.max_jerk) * (1 + 1e-9)).all(), (
        jerk / ctl.joint_limits.max_jerk
    ).max()


@pytest.mark.parametrize('repeat_every', [1, 3])
def test_a_cycle_repeated_at_the_last_ones_instant_changes_no_plan(repeat_every):
    """
    Point goals every cycle; some cycles come twice, at the same instant, with their goal.

    The repeat moves nothing, so the joints it commands are the last cycle's: taken as the
    "cycle before" with no time between, they had the next plan's jerk across its start go
    unchecked (1.04 times the limit, a repeat every cycle). The cycles at distinct times
    command what they command without the repeats.
    """
    m = machine()
    a = np.array(tip_at_home(m))

    def run_with(repeat_every):
        ctl = FiveAxisController(m, JOINT, TOOL, cycle_time_s=DT, interpolation='tool')
        outs = []
        for k in range(1, 900):
            t = k * DT
            u = min(t, 1.0)
            goal = (tuple(a + (0.02 * u, -0.01 * u, 0.003 * u)), 0.2 * u, -0.1 * u)
            ctl.submit(*goal)
            outs.append(ctl.step(now_s=t))
            if repeat_every and k % repeat_every == 0:
                ctl.submit(*goal)
                again = ctl.step(now_s=t).state.position
                assert math.dist(again, outs[-1].state.position) < 1e-12
        assert ctl.goals_rejected == 0
        return np.array([o.state.position + o.state.velocity for o in outs])

    plain, repeated = run_with(0), run_with(repeat_every)
    assert np.abs(repeated - plain).max() < 1e-12
    vel = repeated[:, len(JOINT.max_jerk):]
    jerk = np.abs(np.diff(vel, n=2, axis=0)) / DT**2
    assert (jerk <= np.array(JOINT.max_jerk) * 1.01).all(), jerk.max(axis=0)


@pytest.mark.parametrize('gap', [1e-16, 1e-12, 1e-9])
def test_a_cycle_a_rounding_after_the_last_commands_no_acceleration_from_noise(gap):
    """
    Two cycles at one instant but for a float's rounding (a caller's ``now_s`` sums).

    The tool output's acceleration is its velocity's change over the cycle: over 1e-16 s that
    was noise divided by it (2500 m/s^2), and the plans from that state were refused. Below the
    node's clock resolution (1 ns) the time since the last cycle is none.
    """
    m = machine()
    ctl = FiveAxisController(m, JOINT, TOOL, cycle_time_s=DT, interpolation='tool')
    a = np.array(tip_at_home(m))
    t, outs = 0.0, []
    for k in range(1, 300):
        t += DT
        u = min(t, 1.0)
        ctl.submit(tuple(a + (0.02 * u, -0.01 * u, 0.003 * u)), 0.2 * u, -0.1 * u)
        outs.append(ctl.step(now_s=t))
        if k % 20 == 0:
            t += gap
            outs.append(ctl.step(now_s=t))
    assert ctl.goals_rejected == 0
    acc = np.abs([o.state.acceleration for o in outs])
    assert (acc <= np.array(JOINT.max_acceleration)).all(), acc.max(axis=0)


class BrokenRow:
    """
    A machine whose array inverse marks one row of a limit check (``row``): NaN or outside.

    Its scalar inverse raises for that row's pose where ``scalar_raises`` (as it would, the two
    agreeing), and is the real one elsewhere; every call with the row's pose is counted.
    """

    def __init__(self, real, row, *, nan: bool, scalar_raises: bool) -> None:
        self.real, self.row, self.nan, self.scalar_raises = real, row, nan, scalar_raises
        self.pose = None
        self.hits = 0

    def inverse_array(self, tip, psi, theta):
        q, inside = self.real.inverse_array(tip, psi, theta)
        row = self.row if self.row >= 0 else len(q) + self.row
        self.pose = (tuple(tip[row]), float(psi[row]), float(theta[row]))
        if self.nan:
            q[row] = np.nan
        inside[row] = False
        return q, inside

    def inverse(self, tip, psi, theta, **kwargs):
        if self.pose is not None and (tuple(tip), float(psi), float(theta)) == self.pose:
            self.hits += 1
            if self.scalar_raises:
                raise WorkspaceError('injected: this pose is out of reach', limit='reach')
        return self.real.inverse(tip, psi, theta, **kwargs)


def a_tool_plan():
    m = machine()
    ctl = FiveAxisController(m, JOINT, TOOL, cycle_time_s=DT, interpolation='tool')
    a = tip_at_home(m)
    ctl.submit(a, 0.0, 0.0)
    run(ctl, 5)
    return m, ctl, ctl.tool.preview((a[0] + 0.01, a[1] - 0.01, a[2] - 0.002, 0.2, -0.1))


@pytest.mark.parametrize('row', [3, -1], ids=['a sample', 'a phase middle stencil point'])
def test_a_limit_check_pose_out_of_reach_is_named_by_the_scalar_inverse(row):
    m, ctl, plan = a_tool_plan()
    ctl.machine = broken = BrokenRow(m, row, nan=True, scalar_raises=True)
    with pytest.raises(WorkspaceError, match='injected') as err:
        ctl._joint_limit_ratios(plan)
    assert err.value.limit == 'reach' and broken.hits == 1


def test_one_sample_outside_the_limits_is_named_by_the_scalar_inverse():
    m, ctl, plan = a_tool_plan()
    ctl.machine = broken = BrokenRow(m, 3, nan=False, scalar_raises=True)  # finite, outside
    with pytest.raises(WorkspaceError, match='injected'):
        ctl._joint_limit_ratios(plan)
    assert broken.hits == 1


def test_a_pose_the_array_inverse_loses_refuses_the_plan_where_the_scalar_one_does_not():
    """The two inverses disagreeing (they must not): the plan is still refused, never NaN."""
    m, ctl, plan = a_tool_plan()
    ctl.machine = broken = BrokenRow(m, -1, nan=True, scalar_raises=False)
    with pytest.raises(WorkspaceError, match='the path leaves the workspace at t = ') as err:
        ctl._joint_limit_ratios(plan)
    assert err.value.limit == 'reach' and broken.hits == 1
    # the time named is the lost pose's: the plan's tool pose there is the one given
    t = float(str(err.value).split('t = ')[1].split(' s')[0])
    pos = plan.at_time(min(max(t, 0.0), plan.duration))[0]
    assert pos[:3] == pytest.approx(broken.pose[0], abs=1e-9)
    assert (pos[3], pos[4]) == pytest.approx(broken.pose[1:], abs=1e-9)


def test_a_lost_pose_beside_the_first_cycles_names_the_cycle_it_is_for():
    """The last rows (either side of the second cycle, for its velocity) have no sample time."""
    m, ctl, plan = a_tool_plan()
    ctl.machine = BrokenRow(m, -1, nan=True, scalar_raises=False)
    with pytest.raises(WorkspaceError) as err:
        ctl._joint_limit_ratios(plan, before=ctl._before())
    assert str(err.value) == f'the path leaves the workspace at t = {2 * DT:.6g} s of the plan'


def test_from_settings_builds_the_controller_the_settings_describe():
    params = load_parameters(REPO / 'config' / 'pm1_xy.yaml')
    params.update(
        {
            'control_rate_hz': 250.0,
            'interpolation': 'joint',
            'tracking': 'point',
            'stream.fit_window_s': 0.04,
        }
    )
    settings = build_settings(params)
    machine = settings.machine
    start = (0.001, -0.002, 0.14, 0.15, 0.16)
    ctl = FiveAxisController.from_settings(settings, start=start)
    assert ctl.machine is machine
    assert (ctl.joint_limits, ctl.tool_limits) == tuple(settings.five_axis_limits)
    assert ctl.cycle_time_s == pytest.approx(1.0 / 250.0, rel=1e-15)
    assert (ctl.interpolation, ctl.tracking) == ('joint', 'point')
    assert ctl.tracker.settings == settings.stream and ctl.tracker.settings.fit_window_s == 0.04
    assert ctl.joints.state.position == pytest.approx(start, abs=1e-15)
    default = FiveAxisController.from_settings(
        build_settings(load_parameters(REPO / 'config' / 'pm1_xy.yaml'))
    )
    assert (default.interpolation, default.tracking) == ('tool', 'stream')
    assert default.cycle_time_s == pytest.approx(1.0 / 500.0, rel=1e-15)
