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
Goals taken in by the control cycle: the bounded inbox, the batch submission, the thinning.

The batch (``submit_many``) must command exactly what submitting the same goals one by one
would (no cycle runs in between): checked against a twin controller fed one goal at a time,
bit for bit, over random mixes of steps, stream setpoints, unreachable goals and plans that fail
on the stroke. Deterministic, in process.
"""

import math
import random

from node_harness import cycles, make_node
from prs3_ros.config import build_settings, load_parameters
from prs3_ros.controller import GoalRejected, SpindleHeadController
from prs3_ros.conversions import pose_goal_msg
from prs3_ros.five_axis import FiveAxisController
from prs3_ros.inbox import GoalBudget, GoalInbox
import pytest
from ros_probe import REPO


# ---------------------------------------------------------------- the inbox
def test_the_inbox_hands_over_everything_oldest_first_when_within_its_budget():
    box = GoalInbox(per_cycle=4, capacity=8)
    for k in range(3):
        box.put(k)
    assert len(box) == 3 and box.take() == [0, 1, 2] and len(box) == 0
    assert (box.received, box.taken, box.dropped, box.last_dropped) == (3, 3, 0, 0)
    assert box.take() == [] and box.last_dropped == 0


def test_a_flood_is_thinned_to_the_newest_and_every_drop_counted():
    box = GoalInbox(per_cycle=4, capacity=8)
    for k in range(6):
        box.put(k)
    assert box.take() == [2, 3, 4, 5] and box.last_dropped == 2
    for k in range(6, 20):  # more than the buffer holds: it lost the oldest already
        box.put(k)
    assert box.take() == [16, 17, 18, 19] and box.last_dropped == 10
    assert (box.received, box.taken, box.dropped) == (20, 8, 12)
    assert box.received == box.taken + box.dropped  # nothing is left for a later cycle


def test_an_inbox_needs_a_budget_it_can_hold():
    with pytest.raises(ValueError):
        GoalInbox(per_cycle=0)
    with pytest.raises(ValueError):
        GoalInbox(per_cycle=9, capacity=8)


# ---------------------------------------------------------------- the batch, against one by one
def head_controller():
    s = build_settings(load_parameters(REPO / 'config' / 'pm1.yaml'))
    return SpindleHeadController.from_settings(s)


def five_axis_controller():
    s = build_settings(load_parameters(REPO / 'config' / 'pm1_xy.yaml'))
    return FiveAxisController.from_settings(s)


def random_batch(rng, ctl, t, five_axis):
    """Goals one cycle may bring: stream setpoints near a path, steps, unreachable ones."""
    goals = []
    for _ in range(rng.randint(1, 6)):
        kind = rng.random()
        t += rng.uniform(1e-4, 1e-3)
        if kind < 0.5:  # a stream sample on a slow circle
            psi, theta = 0.1 * math.sin(t), 0.1 * math.cos(t)
        elif kind < 0.85:  # a step anywhere
            psi, theta = rng.uniform(-0.25, 0.25), rng.uniform(-0.25, 0.25)
        else:  # beyond the tilt limits: refused
            psi, theta = 0.8, 0.0
        stamp = t if rng.random() < 0.8 else None
        if five_axis:
            tip = ctl.machine.forward(ctl.home_joints()).tip
            goals.append(((tip, psi, theta), stamp))
        else:
            goals.append(((psi, theta, ctl.mechanism.home_z), stamp))
    return goals, t


@pytest.mark.parametrize(
    'make, five_axis', [(head_controller, False), (five_axis_controller, True)]
)
def test_a_batch_commands_exactly_what_the_goals_one_by_one_would(make, five_axis):
    rng = random.Random(11)
    batch, single = make(), make()
    t = 0.0
    for cycle in range(600):
        now = cycle * batch.cycle_time_s
        if rng.random() < 0.3:
            goals, t = random_batch(rng, batch, max(t, now), five_axis)
            results = batch.submit_many(goals)
            for (goal, stamp), result in zip(goals, results):
                try:
                    expected = single.submit(*goal, stamp_s=stamp)
                except GoalRejected as exc:
                    assert isinstance(result, GoalRejected) and str(result) == str(exc)
                    continue
                assert result == expected
        a, b = batch.step(now), single.step(now)
        assert a.state == b.state, cycle  # bit for bit
        assert (a.psi, a.theta, a.z) == (b.psi, b.theta, b.z)
    assert batch.goals_accepted == single.goals_accepted
    assert batch.goals_rejected == single.goals_rejected
    assert batch.goals_superseded > 50  # plans it did not have to make
    assert single.goals_superseded == 0


def test_only_the_newest_of_several_step_goals_is_planned():
    ctl = head_controller()
    planned = []
    real = ctl.trajectory.plan

    def counting(target):
        planned.append(tuple(target))
        return real(target)

    ctl.trajectory.plan = counting
    z = ctl.mechanism.home_z
    goals = [((0.05 * k, -0.02 * k, z), None) for k in range(1, 6)]
    results = ctl.submit_many(goals)
    assert planned == [ctl.mechanism.inverse_tuple(0.25, -0.1, z)]
    assert results[:4] == [ctl.mechanism.inverse_tuple(*g[0]) for g in goals[:4]]
    assert ctl.goals_superseded == 4 and ctl.goals_accepted == 5


def failing_plans(ctl, fail_at, reason):
    """Make the plan to ``fail_at`` fail with ``reason``, as ruckig or the stroke check would."""
    from prs3_ros.trajectory import PlanError

    real = ctl.trajectory.plan

    def plan(target):
        if tuple(target) == fail_at:
            raise PlanError(f'{reason} (injected)', reason=reason)
        return real(target)

    ctl.trajectory.plan = plan


def test_when_the_newest_plan_fails_the_one_before_it_stands():
    ctl = head_controller()
    z = ctl.mechanism.home_z
    older, newest = (0.1, 0.0, z), (0.2, 0.0, z)
    failing_plans(ctl, ctl.mechanism.inverse_tuple(*newest), 'stroke')
    results = ctl.submit_many([(older, None), (newest, None)])
    assert isinstance(results[1], GoalRejected) and results[1].limit == 'trajectory_stroke'
    assert results[0] == ctl.mechanism.inverse_tuple(*older)
    assert ctl.trajectory.target == results[0] and not ctl.held


def test_after_a_ruckig_failure_the_head_brakes_and_nothing_older_is_planned():
    ctl = head_controller()
    z = ctl.mechanism.home_z
    ctl.submit(0.2, 0.1, z)
    for _ in range(40):
        ctl.step()
    state = ctl.trajectory.state
    moving = state.velocity
    failing_plans(ctl, ctl.mechanism.inverse_tuple(0.0, -0.2, z), 'ruckig')
    older = ctl.mechanism.inverse_tuple(0.1, 0.0, z)
    results = ctl.submit_many([((0.1, 0.0, z), None), ((0.0, -0.2, z), None)])
    assert results[0] == older and ctl.goals_superseded == 1  # accepted, as one by one
    assert isinstance(results[1], GoalRejected) and results[1].limit == 'ruckig'
    assert max(map(abs, moving)) > 0.01 and ctl.last_hold_reason.startswith('ruckig')
    # the brake: the fastest stop from where it was, not a plan to the older goal
    twin = head_controller().trajectory
    twin.reset(state.position, state.velocity, state.acceleration)
    stop = twin.stop_plan()
    assert ctl.trajectory.target == tuple(stop.at_time(stop.duration)[0]) != older


def test_the_inbox_defaults_and_its_bounds_are_as_documented():
    box = GoalInbox()
    assert box.per_cycle == 16 and box.last_dropped == 0
    for k in range(300):
        box.put(k)
    assert len(box) == 256  # the capacity: the oldest 44 already lost
    assert box.take() == list(range(284, 300)) and box.last_dropped == 284
    GoalInbox(per_cycle=1, capacity=1)  # the least it can be
    GoalInbox(per_cycle=8, capacity=8)  # a take the size of the buffer
    with pytest.raises(ValueError, match=r'^need 1 <= per_cycle <= capacity, got 9, 8$'):
        GoalInbox(per_cycle=9, capacity=8)


def test_exactly_a_takes_worth_is_taken_whole():
    box = GoalInbox(per_cycle=4, capacity=8)
    for k in range(4):
        box.put(k)
    assert box.take() == [0, 1, 2, 3] and box.last_dropped == 0 and box.dropped == 0


# ---------------------------------------------------------------- the budget
def test_a_take_within_the_share_defers_nothing_and_a_costlier_one_is_paid_back():
    budget = GoalBudget(0.5)
    assert budget.ready() and budget.spent(0.5) == 0 and budget.ready()
    assert budget.spent(1.5) == 2  # 1.5 periods at half of each: two cycles more
    assert [budget.ready() for _ in range(3)] == [False, False, True]
    assert (budget.deferred, budget.paybacks) == (2, 1)
    assert budget.spent(0.51) == 1 and not budget.ready(pending=False) and budget.ready()
    assert budget.deferred == 2  # a cycle with nothing waiting defers nothing
    assert budget.spent(0.0) == 0 and budget.spent(float('nan')) == 0


def test_the_budget_defaults_to_half_a_period_and_takes_a_whole_one():
    assert GoalBudget().share == 0.5
    assert GoalBudget(1.0).spent(1.0) == 0  # the whole period is a share it may have
    with pytest.raises(ValueError, match=r'^GoalBudget\.share must be in \(0, 1\] or None'):
        GoalBudget(1.5)


def test_every_costly_take_is_counted_as_a_payback():
    budget = GoalBudget(0.5)
    for _ in range(3):
        assert budget.spent(1.0) == 1 and not budget.ready() and budget.ready()
    assert budget.paybacks == 3 and budget.deferred == 3
    assert budget.spent(-1.0) == 0 and budget.paybacks == 3  # a clock that went back: no cost


def test_without_a_share_every_cycle_takes_goals_in():
    budget = GoalBudget(None)
    assert budget.spent(100.0) == 0 and budget.ready() and budget.deferred == 0
    for share in (0.0, -0.5, 1.5, float('nan')):
        with pytest.raises(ValueError):
            GoalBudget(share)


def test_goal_handling_over_its_share_leaves_the_next_cycles_goals_waiting(context, monkeypatch):
    """
    Each take costs 2.9 ms of a 2 ms period (a tool-space plan does): the next two take none.

    The flood is thinned to the newest, the loop keeps its cycles, the last goal is reached. The
    cost is the test's (the thread's CPU time advanced in the take), so the figures are exact.
    """
    import time

    from prs3_ros import node as node_module

    node = make_node(context)
    try:
        node._goal_budget = GoalBudget(node_module.GOAL_SHARE)  # as a paced node has it
        spent = [0.0]  # the test's CPU time: only a take advances it
        monkeypatch.setattr(time, 'thread_time', lambda: spent[0])
        take = node._take_goals

        def costly():
            take()
            spent[0] += 2.9e-3  # 1.45 periods (off the boundary at 1.5: no rounding)

        monkeypatch.setattr(node, '_take_goals', costly)
        z = node.controller.mechanism.home_z
        rng = random.Random(5)
        goal = None
        for k in range(30):
            for _ in range(10):
                goal = (rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), z)
                node._on_goal(pose_goal_msg(*goal, frame_id='prs3_base'))
            cycles(node)
        timing = node.timing(())
        assert timing['goal_cycles_deferred'] == 20  # of 30 cycles, one in three took goals
        # the first took the ten there, nine more the newest 16 of the 30 since
        assert timing['goals_taken'] == 10 + 9 * 16 and timing['goals_received'] == 300
        assert timing['goals_dropped'] == 300 - 154 - 20  # the last two cycles' goals wait
        assert len(node._inbox) == 20
        cycles(node)  # the payback is over: the newest goal is planned
        assert node.controller.trajectory.target == node.controller.mechanism.inverse_tuple(*goal)
        assert len(node._inbox) == 0
    finally:
        node.destroy_node()


def test_a_streams_setpoints_are_never_held_back_however_long_their_take(context, monkeypatch):
    """
    Only takes that plan a goal to rest are booked: a stream's setpoints feed its fit.

    Live, a 1 kHz LinuxCNC stream in head_xy had takes of 1.4-3.5 ms of CPU booked, deferred,
    and the inbox overflowed with the stream's own setpoints.
    """
    import time

    from prs3_ros import node as node_module

    node = make_node(context)
    try:
        node._goal_budget = GoalBudget(node_module.GOAL_SHARE)
        spent = [0.0]
        monkeypatch.setattr(time, 'thread_time', lambda: spent[0])
        take = node._take_goals

        def costly():
            take()
            spent[0] += 2.9e-3

        monkeypatch.setattr(node, '_take_goals', costly)
        z = node.controller.mechanism.home_z
        for k in range(400):  # a 1 kHz ramp of the tilt, stamped, two setpoints a cycle
            for j in (1, 2):
                stamp = node.sim_clock.ns + j * 1_000_000
                msg = pose_goal_msg(2e-5 * (2 * k + j), 0.0, z, frame_id='prs3_base')
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
                node._on_goal(msg)
            cycles(node)
        timing = node.timing(())
        planned = node.controller.plans_tried
        assert node.controller.stream_status()['stream_active']
        # the join from rest was planned, and paid back; the stream's takes never were
        assert planned <= 2 and timing['goal_cycles_deferred'] <= 2 * planned
        assert timing['goals_dropped'] == 0 and timing['goals_taken'] == 800
    finally:
        node.destroy_node()


# ---------------------------------------------------------------- through the node
def test_a_flood_between_two_cycles_is_thinned_and_the_newest_goal_reached(context):
    node = make_node(context)
    try:
        z = node.controller.mechanism.home_z
        rng = random.Random(3)
        goals = [(rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), z) for _ in range(40)]
        for k, goal in enumerate(goals):  # all before one cycle: a burst of a misbehaving CNC
            msg = pose_goal_msg(*goal, frame_id='prs3_base')
            stamp = node.sim_clock.ns + k * 10_000
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            node._on_goal(msg)
        cycles(node)
        timing = node.timing(())
        assert (timing['goals_received'], timing['goals_taken']) == (40, 16)
        assert timing['goals_dropped'] == 24  # the 24 oldest: never worked off later
        assert timing['goals_superseded'] == 15  # of the 16 taken only the newest planned
        assert node.controller.trajectory.target == node.controller.mechanism.inverse_tuple(
            *goals[-1]
        )
        for _ in range(2000):
            cycles(node)
            if not node.controller.moving:
                break
        target = node.controller.mechanism.inverse_tuple(*goals[-1])
        assert tuple(node._messages.joints.position) == pytest.approx(target, abs=1e-12)
        assert list(node._messages.joints.velocity) == [0.0] * 3
        assert len(node._inbox) == 0 and node.timing(())['goals_taken'] == 16
    finally:
        node.destroy_node()
