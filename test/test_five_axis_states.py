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
The five-axis controller's edges without ROS: set-up, home, refusals, moves, configuration.

Written for what mutation testing found untested in prs3_ros/five_axis.py; each expected value
comes from the machine's own geometry or from the numbers the test chose.
"""

import math

from conftest import settle
import numpy as np
from prs3_ros.controller import GoalRejected
from prs3_ros.datatypes import MotionLimits, StreamSettings
from prs3_ros.five_axis import FiveAxisController
from prs3_ros.kinematics import ConvergenceError, Mechanism, pm1
from prs3_ros.machine import Machine
from prs3_ros.trajectory import PlanError
import pytest
from test_five_axis import DT, JOINT, machine, run, tip_at_home, TOOL

HEAD = pm1(tilt_max=(0.5236, 0.5236))


def controller(m=None, **kw):
    return FiveAxisController(m or machine(HEAD), JOINT, TOOL, cycle_time_s=DT, **kw)


def tip_stream(ctl, cycles, tilt):
    """Hold the tip where it is with 100 Hz stamped goals of tool tilt ``tilt(t)``; step at DT."""
    tip = ctl._out.tip
    outs = []
    for k in range(cycles):
        t = k * DT
        if k % 5 == 0:
            ctl.submit(tip, *tilt(t), t)
        outs.append(ctl.step(t))
    return outs


def test_limits_and_interpolation_are_checked_at_construction():
    four = MotionLimits((0.1,) * 4, (1.0,) * 4, (20.0,) * 4)
    for joint, tool in ((four, TOOL), (JOINT, four)):
        with pytest.raises(ValueError) as err:
            FiveAxisController(machine(HEAD), joint, tool, cycle_time_s=DT)
        assert str(err.value) == 'five-axis limits need five values each'
    with pytest.raises(ValueError) as err:
        controller(interpolation='linear')
    assert str(err.value) == "interpolation must be 'joint' or 'tool', got 'linear'"
    with pytest.raises(ValueError):
        controller().configure(machine(HEAD), JOINT, TOOL, 'Tool')


def test_a_new_controller_starts_counted_from_zero_with_its_stream_settings():
    ctl = controller(stream=StreamSettings(fit_window_s=0.05))
    assert ctl.tracker.settings.fit_window_s == 0.05
    assert ctl.moves_completed == 0 and ctl.last_move_deviation_m is None
    assert ctl.last_limit_scale == 1.0 and not ctl.moving
    assert ctl.last_jacobian is None and ctl.last_rejection is None and not ctl.held


def test_a_failed_first_cycle_repeats_the_start_pose(monkeypatch):
    """No cycle has run: the repeated output is the start, with every field finite."""
    ctl = controller()
    start = ctl.machine.forward(ctl.joints.state.position)

    def failing(*args, **kwargs):
        raise ConvergenceError('injected', reason='diverged', iterations=0, residual=1.0)

    monkeypatch.setattr(Mechanism, 'forward_solve', failing)
    out = ctl.step()
    assert out.fk_iterations == -1 and ctl.fk_failures == 1
    assert (out.tip, out.psi, out.theta, out.z, out.x, out.y, out.phi) == (
        start.tip, start.psi, start.theta, start.z, start.x, start.y, start.phi,
    )  # fmt: skip
    assert out.moving is False and out.line_deviation_m == 0.0


# ---------------------------------------------------------------- home
@pytest.mark.parametrize(
    'travel, home',
    [((-0.2, 0.6), 0.0), ((0.0, 0.5), 0.0), ((-0.5, 0.0), 0.0), ((0.1, 0.5), 0.3)],
    ids=['zero inside', 'zero at min', 'zero at max', 'zero outside: mid-travel'],
)
def test_home_joints_put_the_axes_at_zero_or_mid_travel(travel, home):
    m = Machine(HEAD, tool_offset=(0.0, 0.0, -0.12), x_travel=travel, y_travel=(-0.3, -0.1))
    ctl = controller(m)
    joints = ctl.home_joints()
    assert joints[0] == pytest.approx(home, abs=1e-15) and joints[1] == pytest.approx(-0.2)
    assert joints[2:] == HEAD.inverse_tuple(*HEAD.home)


def test_home_is_a_goal_to_the_home_joints_at_zero_tilt():
    ctl = controller()
    a = tip_at_home(ctl.machine)
    ctl.submit((a[0] + 0.02, a[1] - 0.01, a[2]), 0.2, -0.1)
    settle(ctl)
    target = ctl.home()
    out = settle(ctl)
    assert target == pytest.approx(ctl.home_joints(), abs=1e-12)
    assert out.state.position == pytest.approx(ctl.home_joints(), abs=1e-12)
    assert (out.psi, out.theta) == pytest.approx((0.0, 0.0), abs=1e-12)


# ---------------------------------------------------------------- refusals
def test_a_tip_goal_whose_head_height_does_not_settle_is_refused_as_reach(monkeypatch):
    from conftest import skewed_mechanism

    head = skewed_mechanism()
    m = Machine(head, tool_offset=(0.05, 0.0, -0.1))
    ctl = FiveAxisController(m, JOINT, TOOL, cycle_time_s=DT)
    tip = ctl._out.tip
    monkeypatch.setattr(
        Mechanism, 'parasitic_scalar', lambda self, psi, theta, z: (0.0, 0.0, 1e4 * z)
    )
    with pytest.raises(GoalRejected) as err:
        ctl.submit(tip, 0.2, 0.1)
    assert err.value.limit == 'reach'
    assert str(err.value).startswith('tip goal: head height did not settle')
    assert ctl.goals_rejected == 1


def test_a_straight_tool_path_that_bulges_out_of_the_travel_is_refused():
    """
    X = tip x + 0.12 sin(theta) (the lever) bulges between the ends of a move.

    From theta 0 to 0.35 rad with the tip moved so that X is 0 at both ends: the middle reaches
    0.33 mm. With X travel up to 0.2 mm tool interpolation refuses; joint interpolation takes it.
    """
    m = Machine(HEAD, tool_offset=(0.0, 0.0, -0.12), x_travel=(-0.01, 0.0002))
    a = tip_at_home(m)
    b = (a[0] - 0.12 * math.sin(0.35), a[1], a[2] - 0.005)
    for _ in range(5):  # correct for the parasitic motion: X = 0, Y = 0 at the far end
        q = m.inverse(b, 0.0, 0.35)
        b = (b[0] - q[0], b[1] - q[1], b[2])
    assert max(map(abs, m.inverse(b, 0.0, 0.35)[:2])) < 1e-12
    ctl = controller(m, interpolation='tool')
    with pytest.raises(GoalRejected) as err:
        ctl.submit(b, 0.0, 0.35)
    assert err.value.limit == 'xy_travel' and err.value.bound == 0.0002
    assert str(err.value).startswith('the straight tool path leaves the workspace: axis X 0.0002')
    assert not ctl.moving
    ctl.configure(m, JOINT, TOOL, 'joint')
    ctl.submit(b, 0.0, 0.35)
    assert settle(ctl).state.position[0] == pytest.approx(0.0, abs=1e-12)


def test_joint_refusals_and_notes_name_the_axis_or_leg_and_its_bound():
    m = machine(HEAD)
    ctl = controller(m)
    lo, hi = m.x_travel
    ylo, _ = m.y_travel
    slo, shi = HEAD.stroke
    ctl.joints.reset((hi - 1e-4, ylo + 1e-4, slo + 1e-4, 0.15, shi - 1e-4))
    notes = ctl.near_limits(ctl.step())
    for start, bound in (
        ('axis X at', f'of travel max {hi:.6g} m'),
        ('axis Y at', f'of travel min {ylo:.6g} m'),
        ('leg 1 at', f'of stroke min {slo:.6g} m'),
        ('leg 3 at', f'of stroke max {shi:.6g} m'),
    ):
        assert any(n.startswith(start) and n.endswith(bound) for n in notes), (start, notes)
    assert not any(n.startswith('leg 2') for n in notes)
    # a joint plan that cannot brake inside the travel names the axis
    ctl.joints.reset((hi - 1e-3, 0.0, 0.15, 0.15, 0.15), velocity=(0.2, 0.0, 0.0, 0.0, 0.0))
    with pytest.raises(PlanError) as err:
        ctl.joints.preview((hi - 2e-3, 0.0, 0.15, 0.15, 0.15))
    assert str(err.value).startswith('axis X trajectory reaches ')
    assert f'm above travel max {hi:.6g} m' in str(err.value)


def test_a_tool_plan_that_overshoots_the_tilt_says_so_in_radians():
    ctl = controller(interpolation='tool')
    tip = ctl._out.tip
    ctl.tool.reset(tip + (0.5, 0.0), velocity=(0.0, 0.0, 0.0, 0.5, 0.0))
    with pytest.raises(PlanError) as err:
        ctl.tool.preview(tip + (0.5, 0.0))
    assert str(err.value).startswith('psi trajectory reaches 0.5')
    assert 'rad above tilt max 0.5236 rad' in str(err.value)
    assert (err.value.leg, err.value.bound) == (4, 0.5236)


# ---------------------------------------------------------------- moves
@pytest.mark.parametrize('interpolation', ['joint', 'tool'])
def test_moves_are_counted_when_done_or_replaced(interpolation):
    ctl = controller(interpolation=interpolation)
    a = tip_at_home(ctl.machine)
    ctl.submit((a[0] + 0.01, a[1], a[2]), 0.1, 0.0)
    settle(ctl)
    assert ctl.moves_completed == 1 and ctl.last_move_deviation_m is not None
    ctl.submit((a[0] - 0.01, a[1], a[2]), -0.1, 0.0)
    run(ctl, 20)
    ctl.submit(a, 0.0, 0.0)  # replaces the running move, which counts as done
    assert ctl.moves_completed == 2
    settle(ctl)
    assert ctl.moves_completed == 3


# ---------------------------------------------------------------- configuration
def test_a_new_machine_waits_for_rest_and_for_the_joints_inside_its_bounds():
    m = machine(HEAD)
    ctl = controller(m)
    a = tip_at_home(m)
    assert not ctl.pending_configuration
    target = ctl.submit((a[0] + 0.03, a[1], a[2]), 0.0, 0.0)
    ctl.step()
    narrow = Machine(HEAD, tool_offset=(0.0, 0.0, -0.12), x_travel=(-0.1, 0.01))
    # moving: staged, not applied
    assert ctl.configure(narrow, JOINT, TOOL, 'joint') is False
    assert ctl.pending_configuration
    assert ctl.pending_reason == 'waiting for the head to come to rest'
    assert ctl.machine is m
    # at rest outside the new travel: it says where and waits
    settle(ctl)
    ctl.step()
    assert ctl.pending_configuration and ctl.machine is m
    assert ctl.pending_reason == (
        f'the new limits exclude the joints now: axis X at {target[0]:.9g} m above travel max '
        '0.01 m; move inside them first'
    )
    # back inside: applied at the next cycle
    ctl.submit(a, 0.0, 0.0)
    settle(ctl)
    ctl.step()
    assert not ctl.pending_configuration and ctl.pending_reason is None
    assert ctl.machine is narrow and ctl.joints.bounds[0] == (-0.1, 0.01)


def test_a_new_machine_that_excludes_the_end_of_the_running_move_waits():
    m = machine(HEAD)
    ctl = controller(m)
    a = tip_at_home(m)
    target = ctl.submit((a[0] + 0.03, a[1], a[2]), 0.0, 0.0)
    ctl.step()
    narrow = Machine(HEAD, tool_offset=(0.0, 0.0, -0.12), x_travel=(-0.1, 0.01))
    where = ctl.joints.state.position
    assert where[0] < 0.01  # still inside the new travel now; the goal is not
    problem = ctl.configuration_problem(narrow, JOINT, TOOL, 'joint')
    assert problem == (
        'the new limits exclude the joints at the end of the running move: axis X at '
        f'{target[0]:.9g} m above travel max 0.01 m; move inside them first'
    )
    settle(ctl)
    assert ctl.configuration_problem(narrow, JOINT, TOOL, 'joint').startswith(
        'the new limits exclude the joints now: '
    )


def test_a_new_head_that_has_no_pose_at_the_joints_is_refused_with_the_reason():
    ctl = controller()
    other = Machine(pm1(R=0.5, tilt_max=(0.5236, 0.5236)), tool_offset=(0.0, 0.0, -0.12))
    problem = ctl.configuration_problem(other, JOINT, TOOL, 'joint')
    assert problem is not None and problem.startswith(
        'the joints now are no pose of the new head: '
    )
    assert ctl.configure(other, JOINT, TOOL, 'joint') is False
    assert ctl.pending_reason == problem and ctl.machine is not other


def test_an_applied_machine_resets_the_pose_at_the_joints():
    ctl = controller()
    a = tip_at_home(ctl.machine)
    ctl.submit((a[0] + 0.01, a[1], a[2]), 0.1, 0.05)
    out = settle(ctl)
    longer = Machine(HEAD, tool_offset=(0.0, 0.0, -0.2))
    assert ctl.configure(longer, JOINT, TOOL, 'tool') is True
    assert ctl.interpolation == 'tool' and ctl.tool.limits is TOOL
    after = ctl.step()
    assert after.state.position == pytest.approx(out.state.position, abs=1e-12)
    expected = longer.forward(out.state.position)
    assert after.tip == pytest.approx(expected.tip, abs=1e-12)
    assert after.tip[2] == pytest.approx(
        out.tip[2] - 0.08 * math.cos(0.1) * math.cos(0.05), abs=1e-3
    )


# ---------------------------------------------------------------- cycles
def check_cycle(ctl, out, previous):
    """Check one cycle's output against the machine, the head and the previous cycle."""
    m = ctl.machine
    ref = m.head.forward_solve(out.state.position[2:], None)  # from scratch, not the seed
    # both solved to 1e-12 m at the sliders: the angles agree to 1e-10 rad
    assert (out.psi, out.theta, out.z, out.x, out.y, out.phi) == pytest.approx(
        (ref.psi, ref.theta, ref.z, ref.x, ref.y, ref.phi), abs=1e-10
    )
    assert out.tip == pytest.approx(m.forward(out.state.position).tip, abs=1e-10)
    assert 0 <= out.fk_iterations <= 2  # seeded from the plan or the last cycles
    assert ctl.last_jacobian is not None
    # the Jacobian of the last Newton iterate: within the step of the solution
    np.testing.assert_allclose(ctl.last_jacobian, ref.jacobian, atol=1e-6)
    if previous is not None and out.moving and ctl.trajectory is ctl.tool:
        # tool interpolation commands the joints' accelerations as differences of velocities
        acc = [(v - w) / DT for v, w in zip(out.state.velocity, previous.state.velocity)]
        assert out.state.acceleration == pytest.approx(acc, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize('interpolation', ['joint', 'tool'])
def test_every_cycle_reports_the_pose_of_the_commanded_joints(interpolation):
    ctl = controller(interpolation=interpolation)
    a = tip_at_home(ctl.machine)
    idle = ctl.step()
    assert not idle.moving and idle.line_deviation_m == 0.0
    ctl.submit((a[0] + 0.01, a[1] - 0.005, a[2] + 0.003), 0.15, -0.1)
    previous = idle
    outs = []
    for _ in range(3000):
        out = ctl.step()
        check_cycle(ctl, out, previous)
        outs.append(out)
        if interpolation == 'tool':
            assert ctl.joints.state == out.state  # the joint planner follows, to take over
        previous = out
        if not out.moving:
            break
    assert not outs[-1].moving and outs[0].moving
    assert ctl.moves_completed == 1


def test_a_cycle_given_the_same_time_twice_advances_nothing():
    ctl = controller(interpolation='tool')
    a = tip_at_home(ctl.machine)
    ctl.submit((a[0] + 0.01, a[1], a[2]), 0.1, 0.0)
    t = 0.0
    for _ in range(30):
        t += DT
        out = ctl.step(t)
    again = ctl.step(t)
    assert again.state.position == out.state.position
    assert again.state.acceleration == out.state.acceleration


@pytest.mark.parametrize('interpolation', ['joint', 'tool'])
def test_a_late_cycle_commands_where_the_plan_is_by_then(interpolation):
    ctl = controller(interpolation=interpolation)
    twin = controller(interpolation=interpolation)
    a = tip_at_home(ctl.machine)
    for c in (ctl, twin):
        c.submit((a[0] + 0.01, a[1], a[2]), 0.1, 0.0)
        c.step(0.0)
    late = ctl.step(3 * DT)  # two cycles missed
    for k in (1, 2, 3):
        on_time = twin.step(k * DT)
    assert late.state.position == pytest.approx(on_time.state.position, abs=1e-12)


def test_the_control_period_changes_for_every_planner():
    for interpolation in ('joint', 'tool'):
        ctl = controller(interpolation=interpolation)
        twin = controller(interpolation=interpolation)
        ctl.set_cycle_time(DT / 2)
        assert ctl.joints.cycle_time_s == ctl.tool.cycle_time_s == DT / 2
        a = tip_at_home(ctl.machine)
        for c in (ctl, twin):
            c.submit((a[0] + 0.01, a[1], a[2]), 0.1, 0.0)
        half = [ctl.step() for _ in range(20)][-1]
        full = [twin.step() for _ in range(10)][-1]
        assert half.state.position == pytest.approx(full.state.position, abs=1e-12)
    with pytest.raises(ValueError):
        ctl.set_cycle_time(0.0)


def test_a_stream_reports_motion_and_no_line_deviation():
    ctl = controller(interpolation='joint')
    outs = tip_stream(
        ctl, 600, lambda t: (0.05 * math.sin(math.pi * t), 0.05 * (math.cos(math.pi * t) - 1.0))
    )
    streamed = outs[100:]
    assert ctl.tracker.active
    assert all(o.moving for o in streamed) and all(o.line_deviation_m == 0.0 for o in streamed)


def test_failures_are_counted_each_time(monkeypatch):
    ctl = controller()
    a = tip_at_home(ctl.machine)
    ctl.submit((a[0] + 0.01, a[1], a[2]), 0.1, 0.0)
    run(ctl, 5)

    def failing(*args, **kwargs):
        raise ConvergenceError('injected', reason='diverged', iterations=0, residual=1.0)

    monkeypatch.setattr(Mechanism, 'forward_solve', failing)
    outs = run(ctl, 2)
    assert ctl.fk_failures == 2 and all(o.fk_iterations == -1 for o in outs)
    assert all(o.moving for o in outs)


def test_a_failed_cycle_after_a_restart_repeats_the_measured_pose(monkeypatch):
    ctl = controller(interpolation='tool')
    m = ctl.machine
    measured = (0.01, -0.02) + m.head.inverse_tuple(0.05, -0.04, m.head.home_z)
    ctl.start_at(measured)
    start = m.forward(measured)

    def failing(*args, **kwargs):
        raise ConvergenceError('injected', reason='diverged', iterations=0, residual=1.0)

    with monkeypatch.context() as patch:
        patch.setattr(Mechanism, 'forward_solve', failing)
        out = ctl.step()
    assert out.fk_iterations == -1 and not out.moving and out.line_deviation_m == 0.0
    assert out.tip + (out.x, out.y, out.phi) == pytest.approx(
        start.tip + (start.x, start.y, start.phi), abs=1e-12
    )


# ---------------------------------------------------------------- hold
def test_a_hold_in_joint_interpolation_brakes_short_of_the_goal():
    ctl = controller(interpolation='joint')
    a = tip_at_home(ctl.machine)
    target = ctl.submit((a[0] + 0.03, a[1], a[2]), 0.2, 0.0)
    run(ctl, 30)
    ctl.hold()
    out = settle(ctl)
    assert out.state.velocity == (0.0,) * 5
    assert 0.0 < out.state.position[0] < target[0] - 1e-3


def test_a_feed_hold_in_tool_interpolation_stops_on_the_tool_path():
    """Slow tool limits: the stop along the path keeps every joint in its limits, so it is used."""
    slow = TOOL.scaled(0.2)
    m = machine(HEAD)
    ctl = FiveAxisController(m, JOINT, slow, cycle_time_s=DT, interpolation='tool')
    a = tip_at_home(m)
    b = (a[0] + 0.02, a[1] + 0.01, a[2])
    ctl.submit(b, 0.1, 0.05)
    run(ctl, 200)
    ctl.hold('feed hold')
    assert ctl.trajectory is ctl.tool and ctl.tool.moving
    stop = ctl.tool.target
    outs = run(ctl, 1000)
    assert not outs[-1].moving and ctl.last_move_deviation_m < 1e-9
    assert outs[-1].tip == pytest.approx(stop[:3], abs=1e-12)
    assert (outs[-1].psi, outs[-1].theta) == pytest.approx(stop[3:], abs=1e-12)
    from references import segment_distance

    assert max(segment_distance(o.tip, a, b) for o in outs) < 1e-9
    assert 0.0 < math.dist(outs[-1].tip, a) < math.dist(b, a)


# ---------------------------------------------------------------- samples
def test_joint_interpolation_samples_the_joint_plan():
    ctl = controller(interpolation='joint')
    a = tip_at_home(ctl.machine)
    target = ctl.submit((a[0] + 0.01, a[1], a[2]), 0.1, 0.0)
    samples = ctl.sample(0.01)
    assert samples == ctl.joints.sample(0.01) and samples[0][0] == 0.01
    assert samples[-1][1].position == pytest.approx(target, abs=1e-12)


def test_tool_interpolation_samples_carry_accelerations_of_the_sampled_velocities():
    ctl = controller(interpolation='tool')
    a = tip_at_home(ctl.machine)
    ctl.submit((a[0] + 0.02, a[1] + 0.01, a[2]), 0.2, -0.1)
    run(ctl, 25)
    now = ctl.joints.state.velocity
    samples = ctl.sample(0.01)
    prev_t, prev_v = 0.0, now
    for t, s in samples:
        expected = [(v - w) / (t - prev_t) for v, w in zip(s.velocity, prev_v)]
        assert s.acceleration == pytest.approx(expected, rel=1e-9, abs=1e-12)
        prev_t, prev_v = t, s.velocity


# ---------------------------------------------------------------- more edges
def test_the_line_distance_against_the_tests_own():
    from prs3_ros.five_axis import _segment_distance
    from references import segment_distance

    rng = np.random.default_rng(7)
    a, b = (0.0, 0.0, 0.0), (0.1, 0.05, -0.02)
    points = [tuple(rng.uniform(-0.2, 0.3, 3)) for _ in range(50)]
    points += [(0.3, 0.15, -0.06), (-0.1, -0.05, 0.02)]  # beyond either end, on the line
    for p in points:
        assert _segment_distance(p, a, b) == pytest.approx(segment_distance(p, a, b), abs=1e-15)
        assert _segment_distance(p, a, a) == pytest.approx(math.dist(p, a), abs=1e-15)


def test_leg_2_and_theta_have_their_labels_too():
    m = machine(HEAD)
    ctl = controller(m)
    slo, _ = HEAD.stroke
    ctl.joints.reset((0.0, 0.0, 0.15, slo + 1e-4, 0.15))
    notes = ctl.near_limits(ctl.step())
    assert any(
        n.startswith('leg 2 at') and n.endswith(f'of stroke min {slo:.6g} m') for n in notes
    )
    tool = controller(interpolation='tool')
    tip = tool._out.tip
    tool.tool.reset(tip + (0.0, -0.5), velocity=(0.0, 0.0, 0.0, 0.0, -0.5))
    with pytest.raises(PlanError) as err:
        tool.tool.preview(tip + (0.0, -0.5))
    assert str(err.value).startswith('theta trajectory reaches -0.5')
    assert 'rad below tilt min -0.5236 rad' in str(err.value) and err.value.leg == 5


def joint_accelerations_within(outs, limits, dt=DT):
    vel = np.array([o.state.velocity for o in outs])
    acc = np.diff(vel, axis=0) / dt  # measured from the commanded velocities
    ratio = np.abs(acc) / np.array(limits.max_acceleration)
    return ratio.max()


def test_a_replan_in_the_middle_of_a_tool_move_starts_from_the_moving_state():
    ctl = controller(interpolation='tool')
    a = tip_at_home(ctl.machine)
    ctl.submit((a[0] + 0.02, a[1], a[2]), 0.1, 0.0)
    outs = run(ctl, 60)
    assert max(map(abs, outs[-1].state.velocity)) > 1e-3
    ctl.submit((a[0] + 0.02, a[1] + 0.02, a[2]), 0.1, 0.1)
    outs += run(ctl, 3000)
    assert joint_accelerations_within(outs, JOINT) <= 1.0 + 1e-6  # no jump in velocity
    assert ctl.last_limit_scale == 1.0  # these limits never needed slowing


def test_a_tool_plan_slowed_twice_keeps_the_limits_and_reports_the_whole_slow_down():
    """Hypothesis found it (a plan from a moving state): 1.32 at 40 samples, 1.03 at 160."""
    from prs3_ros.config import build_settings

    s = build_settings(
        {
            'axes': 'head_xy',
            'limits.tilt_max_rad': [0.5, 0.5],
            'joint_names': ['x', 'y', 's1', 's2', 's3'],
            'limits.max_acceleration_m_s2': [0.3, 0.3, 0.3],
        }
    )
    joint, tool = s.five_axis_limits
    ctl = FiveAxisController(s.machine, joint, tool, cycle_time_s=DT, interpolation='tool')
    home = ctl.machine.tip_of(0.0, 0.0, 0.0, 0.0, ctl.mechanism.home_z, 0.0, 0.0, 0.0)
    ctl.submit((home[0], home[1] + 0.025, home[2]), 0.0, 0.15)
    outs = run(ctl, 77)
    ctl.submit((home[0] + 0.034375, home[1] + 0.025, home[2]), 0.20625, 0.15)
    scale = ctl.last_limit_scale
    plan = ctl.tool._trajectory
    outs += run(ctl, 3000)
    assert joint_accelerations_within(outs, joint) <= 1.0 + 1e-6
    # the plan is time-optimal under the tool limits scaled by last_limit_scale (acceleration
    # as k^2): braking from the moving state, an axis meets its scaled acceleration limit
    times = np.linspace(0.0, plan.duration, 2001)
    acc = np.abs([plan.at_time(t)[2] for t in times]) / (
        np.array(tool.max_acceleration) * scale**2
    )
    assert 0.98 < acc.max() <= 1.0 + 1e-9
    assert scale < 0.8


def test_a_goal_while_a_stream_drives_the_joints_is_planned_in_joint_space():
    ctl = controller(interpolation='tool')
    tip = ctl._out.tip
    outs = tip_stream(ctl, 300, lambda t: (0.05 * math.sin(2 * math.pi * t), 0.0))
    assert ctl.tracker.active and max(map(abs, outs[-1].state.velocity)) > 1e-3
    goal = (tip[0] + 0.01, tip[1], tip[2])
    target = ctl.submit(goal, 0.0, 0.0)  # unstamped: a move, from the moving tracked state
    assert ctl.trajectory is ctl.joints and not ctl.tracker.active
    t = 300 * DT
    for _ in range(3000):
        outs.append(ctl.step(t))
        t += DT
        if not outs[-1].moving:
            break
    assert joint_accelerations_within(outs, JOINT) <= 1.0 + 1e-6
    assert outs[-1].state.position == pytest.approx(target, abs=1e-12)
    assert ctl.trajectory is ctl.tool  # at rest tool interpolation takes over again


def test_a_ruckig_failure_in_five_axis_brakes_and_refuses():
    from ruckig import RuckigError

    ctl = controller(interpolation='joint')
    a = tip_at_home(ctl.machine)
    ctl.submit((a[0] + 0.03, a[1], a[2]), 0.2, 0.0)
    run(ctl, 30)
    real = ctl.joints._otg

    class FailingMoves:
        """Fails position plans; stops plan."""

        def calculate(self, inp, trajectory):
            if inp.control_interface.name == 'Position':
                raise RuckigError('[ruckig] injected')
            return real.calculate(inp, trajectory)

    ctl.joints._otg = FailingMoves()
    with pytest.raises(GoalRejected) as err:
        ctl.submit(a, 0.0, 0.0)
    assert err.value.limit == 'ruckig' and ctl.holds == 1
    out = settle(ctl)
    assert out.state.velocity == (0.0,) * 5 and 0.0 < out.state.position[0] < 0.03


def test_right_after_a_restart_tool_interpolation_plans_in_tool_space():
    ctl = controller(interpolation='tool')
    m = ctl.machine
    measured = (0.01, -0.02) + m.head.inverse_tuple(0.05, -0.04, m.head.home_z)
    ctl.start_at(measured)
    tip = m.forward(measured).tip
    b = (tip[0] + 0.01, tip[1], tip[2])
    ctl.submit(b, 0.05, -0.04)  # no cycle in between
    assert ctl.trajectory is ctl.tool
    settle(ctl)
    assert ctl.last_move_deviation_m < 1e-9


def test_each_cycle_reports_the_largest_distance_from_the_line_so_far():
    from references import segment_distance

    ctl = controller(interpolation='joint')
    a = tip_at_home(ctl.machine)
    ctl.submit(a, 0.0, 0.0)
    settle(ctl)
    b = (a[0] + 0.02, a[1], a[2])
    ctl.submit(b, 0.3, 0.2)
    worst = 0.0
    for _ in range(3000):
        out = ctl.step()
        worst = max(worst, segment_distance(out.tip, a, b))
        assert out.line_deviation_m == pytest.approx(worst, abs=1e-12)
        if not out.moving:
            break
    assert worst > 1e-4


def test_one_seeded_solve_per_cycle_on_a_general_head_in_five_axis(monkeypatch):
    from conftest import skewed_mechanism, solves_on_a_tilt_circle

    m = Machine(skewed_mechanism(), tool_offset=(0.0, 0.0, -0.1))
    ctl = FiveAxisController(m, JOINT, TOOL, cycle_time_s=0.001, interpolation='joint')
    tip = ctl._out.tip
    calls, iterations = solves_on_a_tilt_circle(
        monkeypatch, ctl, lambda c, psi, theta, t: c.submit(tip, psi, theta, t)
    )
    steady = iterations[300:]
    assert calls == len(iterations)  # one a cycle
    assert max(steady) <= 2 and sum(i == 1 for i in steady) > 0.25 * len(steady)


def test_a_tool_plan_no_slow_down_can_fix_is_refused_after_six_tries(monkeypatch):
    """Forced: a joint ratio of 2 whatever the speed (a start state already over a limit)."""
    ctl = controller(interpolation='tool')
    tries = []

    def always_over(self, trajectory, samples=40, *, jerk=True, before=None):
        tries.append(before)
        return 2.0, 0.0

    monkeypatch.setattr(FiveAxisController, '_joint_limit_ratios', always_over)
    a = tip_at_home(ctl.machine)
    with pytest.raises(GoalRejected) as err:
        ctl.submit((a[0] + 0.01, a[1], a[2]), 0.1, 0.0)
    assert err.value.limit == 'joint_limits' and len(tries) == 6
    # each try checks the jerk across the plan's start, from the joints and velocities a cycle
    # before it, that cycle's real spacing and the last cycle's velocities
    last = ctl._out.state
    expected = (ctl._previous.state.position, ctl._previous_gap_s, ctl._previous.state.velocity)
    assert tries == [expected + (last.velocity,)] * 6
    scale = (0.99 / 2.0) ** 6
    assert str(err.value) == (
        f'no tool-space speed keeps the joints within their limits (last scale {scale:.3g})'
    )
    assert not ctl.moving and ctl.last_limit_scale == 1.0
