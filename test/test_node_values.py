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
Every computed value of both /diagnostics statuses of a real node, from what the test fed it.

The node runs in process on the test's clock (``node_harness``): goals stamped on that clock, a
measured ``joint_states`` whose joints differ from their commands by different amounts of both
signs (listed in another order than the node's), a known pose, known control periods (the
loop's own clock is the test's too). Each figure is computed here from those inputs, with
references of the test's own (the closed-form parasitic motion, numpy's SVD for the condition
number, sorting for the percentiles), never with the node's functions.
"""

import os
import statistics
import types

from node_harness import cycles, make_node, own_cycles
import numpy as np
from prs3_ros.conversions import pose_goal_msg
import prs3_ros.node as node_module
import pytest
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

NAMES = ('slider_1', 'slider_2', 'slider_3')


def level_of(status) -> int:
    level = status.level
    return ord(level) if isinstance(level, bytes) else int(level)


def head(node):
    """Return ``(level, message, values)`` of the head's status at the node's clock."""
    st = node.diagnostics_msg().status[0]
    return level_of(st), st.message, {kv.key: kv.value for kv in st.values}


def loop(node):
    st = node.loop_diagnostics_msg().status[0]
    return level_of(st), st.message, {kv.key: kv.value for kv in st.values}


def stamped_goal(node, psi, theta, z, stamp_ns=None):
    """Return a pose goal stamped now on the node's clock (or at ``stamp_ns``)."""
    msg = pose_goal_msg(psi, theta, z, frame_id='prs3_base')
    ns = node.sim_clock.ns if stamp_ns is None else stamp_ns
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
    return msg


def deliver(node, msg) -> None:
    """Hand a goal to the node as its subscription does, and take it in as the next cycle does."""
    node._on_goal(msg)
    take = getattr(node, '_take_goals', None)  # goals taken by the cycle: take it now
    if take is not None:
        take()


def measure(node, positions, order=(2, 0, 1)) -> None:
    """Feed a measured joint_states, its joints listed in ``order`` (not the node's)."""
    node._on_joint_states(
        JointState(name=[NAMES[i] for i in order], position=[float(positions[i]) for i in order])
    )


def settle(node, limit=5000):
    for _ in range(limit):
        cycles(node)
        if not node.controller.moving:
            cycles(node)
            return
    raise AssertionError('the head did not come to rest')


def condition_reference(mech, psi, theta, z) -> float:
    """Return the Jacobian's condition number, angular columns over the characteristic length."""
    jac = np.array(mech.jacobian(psi, theta, z), dtype=float)
    k = 1.0 / mech.characteristic_length
    return float(np.linalg.cond(jac * np.array([k, k, 1.0])))


@pytest.fixture
def node(context):
    n = make_node(context, control_rate_hz=500.0)
    yield n
    n.destroy_node()


# ---------------------------------------------------------------- the head's values
def test_pose_sliders_condition_and_following_error_of_a_known_pose(node):
    mech = node.controller.mechanism
    goal = (0.12, -0.08, mech.home_z + 0.003)
    deliver(node, stamped_goal(node, *goal))
    settle(node)
    target = mech.inverse_tuple(*goal)
    level, message, values = head(node)
    assert (level, message) == (0, 'at rest')
    assert [float(v) for v in values['sliders_m'].split()] == pytest.approx(target, abs=1e-9)
    psi, theta, z = (float(values[k]) for k in ('psi_rad', 'theta_rad', 'z_m'))
    assert (psi, theta, z) == pytest.approx(goal, abs=1e-9)
    # PM I's parasitic motion in closed form (README): x, y, phi of the tilt alone
    s, c = np.sin, np.cos
    h = np.hypot(s(goal[0]) * s(goal[1]), c(goal[0]) + c(goal[1]))
    r = 0.080
    expected = (
        -r * s(goal[0]) * s(goal[1]) * c(goal[0]) / h,
        r * (c(goal[0]) ** 2 - c(goal[1]) ** 2 - s(goal[0]) ** 2 * s(goal[1]) ** 2) / (2 * h),
        np.arctan2(s(goal[0]) * s(goal[1]), c(goal[0]) + c(goal[1])),
    )
    got = [float(values[k]) for k in ('parasitic_x_m', 'parasitic_y_m', 'parasitic_phi_rad')]
    assert got == pytest.approx(expected, rel=1e-8, abs=1e-15)
    assert float(values['condition_number']) == pytest.approx(
        condition_reference(mech, *goal), rel=1e-3
    )
    assert int(values['fk_iterations']) >= 0
    assert values['in_position'] == 'True' and 'following_error_m' not in values
    # a drive that reports joints off their commands: the largest distance, positive ...
    measure(node, [t - e for t, e in zip(target, (-3e-4, 6e-4, -1e-4))])
    cycles(node)
    level, message, values = head(node)
    assert float(values['following_error_m']) == pytest.approx(6e-4, abs=1e-12)
    assert values['in_position'] == 'False'  # the measured joints are not on the goal
    # ... or negative (commanded minus measured)
    measure(node, [t - e for t, e in zip(target, (1e-4, -2e-4, -7e-4))])
    cycles(node)
    assert float(head(node)[2]['following_error_m']) == pytest.approx(7e-4, abs=1e-12)
    # a measurement older than half a second is not used
    cycles(node, round(0.5 * 500) + 1)
    assert 'following_error_m' not in head(node)[2]


def test_counters_and_identity_are_what_happened(node):
    mech = node.controller.mechanism
    deliver(node, stamped_goal(node, 0.05, 0.0, mech.home_z))
    deliver(node, stamped_goal(node, 0.05, 0.0, mech.home_z + 1.0))  # unreachable
    deliver(node, pose_goal_msg(0.05, 0.0, mech.home_z, frame_id='tool0'))  # wrong frame
    measure(node, (0.15, 0.15, 0.30))  # above the stroke
    settle(node)
    _, _, values = head(node)
    assert values['commands_published'] == str(node.commands_published)
    assert node.commands_published > 0
    assert {
        k: values[k]
        for k in (
            'mode',
            'pid',
            'mechanism',
            'goals_accepted',
            'goals_rejected',
            'measurements_rejected',
            'holds',
            'held',
            'fk_failures',
            'non_finite_cycles_suppressed',
            'out_of_bounds_cycles_suppressed',
        )
    } == {
        'mode': 'running',
        'pid': str(os.getpid()),
        'mechanism': 'pm1',
        'goals_accepted': '1',
        'goals_rejected': '2',
        'measurements_rejected': '1',
        'holds': '0',
        'held': 'False',
        'fk_failures': '0',
        'non_finite_cycles_suppressed': '0',
        'out_of_bounds_cycles_suppressed': '0',
    }


def notes_of(sliders, psi, theta, mech):
    """List the near-limit notes: sliders within 2 % of the stroke, then tilts beyond 98 %."""
    lo, hi = mech.stroke
    margin = 0.02 * (hi - lo)
    notes = []
    for i, d in enumerate(sliders, 1):
        if d < lo + margin:
            notes.append(f'leg {i} at {d:.6g} m within {margin:.3g} m of stroke min {lo:.6g} m')
        elif d > hi - margin:
            notes.append(f'leg {i} at {d:.6g} m within {margin:.3g} m of stroke max {hi:.6g} m')
    for name, value, bound in (('psi', psi, mech.tilt_max[0]), ('theta', theta, mech.tilt_max[1])):
        if abs(value) > 0.98 * bound:
            notes.append(f'tilt {name} {value:.6g} rad near limit {bound:.6g} rad')
    return notes


def test_near_a_tilt_limit_and_near_the_stroke_the_notes_name_the_numbers(node):
    mech = node.controller.mechanism
    lo, hi = mech.stroke
    psi = 0.99 * mech.tilt_max[0]
    deliver(node, stamped_goal(node, psi, 0.0, mech.home_z))
    settle(node)
    cycles(node, 500)  # the goal's second passes
    level, message, values = head(node)
    sliders = [float(v) for v in values['sliders_m'].split()]
    assert sliders == pytest.approx(mech.inverse_tuple(psi, 0.0, mech.home_z), abs=1e-9)
    notes = notes_of(sliders, psi, 0.0, mech)
    assert len(notes) == 2 and notes[-1].startswith('tilt psi')  # leg 3 is near the top too
    assert (level, message) == (1, '; '.join(notes))
    # negative tilts, near the bottom of the stroke
    goal = (-0.125 * mech.tilt_max[0], -0.985 * mech.tilt_max[1], mech.home_z - 0.015)
    deliver(node, stamped_goal(node, *goal))
    settle(node)
    cycles(node, 500)
    level, message, values = head(node)
    sliders = [float(v) for v in values['sliders_m'].split()]
    notes = notes_of(sliders, *goal[:2], mech)
    assert any('stroke min' in n for n in notes) and notes[-1].startswith('tilt theta -')
    assert (level, message) == (1, '; '.join(notes))
    # the three sliders 1 mm under the top of the stroke: within 2 % (1.8 mm) of it
    z = mech.home_z + (hi - 1e-3) - mech.inverse_tuple(*mech.home)[0]
    deliver(node, stamped_goal(node, 0.0, 0.0, z))
    settle(node)
    cycles(node, 500)
    level, message, values = head(node)
    sliders = [float(v) for v in values['sliders_m'].split()]
    assert sliders == pytest.approx([hi - 1e-3] * 3, abs=1e-9)
    assert (level, message) == (
        1,
        '; '.join(
            f'leg {i} at {d:.6g} m within 0.0018 m of stroke max {hi:.6g} m'
            for i, d in enumerate(sliders, 1)
        ),
    )
    # and clear of every limit: at rest, OK
    deliver(node, stamped_goal(node, *mech.home))
    settle(node)
    cycles(node, 500)
    assert head(node)[:2] == (0, 'at rest')


def test_the_stream_figures_are_its_rate_and_the_age_of_its_newest_goal(node):
    """Goals stamped 8, 9, 9, 12, 13 ms apart (median 9 ms, not the mean or the last)."""
    mech = node.controller.mechanism
    spacing_ns = [8_000_000, 9_000_000, 9_000_000, 12_000_000, 13_000_000]
    stamps = [node.sim_clock.ns + 2_000_000]
    for k in range(39):
        stamps.append(stamps[-1] + spacing_ns[k % len(spacing_ns)])
    k = 0
    while k < len(stamps):
        cycles(node)
        while k < len(stamps) and stamps[k] <= node.sim_clock.ns:
            w = np.pi * (stamps[k] - stamps[0]) * 1e-9  # a 2 s circle of 0.1 rad from home
            tilt = (0.1 * np.sin(w), 0.1 * np.cos(w) - 0.1)
            deliver(node, stamped_goal(node, *tilt, mech.home_z, stamps[k]))
            k += 1
    cycles(node, 3)  # between two goals, extrapolating
    _, _, values = head(node)
    median_s = statistics.median(np.diff(stamps) * 1e-9)
    assert median_s == pytest.approx(9e-3, abs=1e-12)
    assert values['tracking'] == 'stream' and values['stream_active'] == 'True'
    assert float(values['stream_rate_hz']) == pytest.approx(1.0 / median_s, rel=1e-9)
    age = (node.sim_clock.ns - stamps[-1]) * 1e-9
    assert float(values['stream_extrapolation_age_s']) == pytest.approx(age, abs=1e-12)
    assert age > 0.004  # the newest goal is cycles old
    # the age at the status's own time, not at the last cycle's
    later = node.sim_clock.ns + 7_000_000
    st = node.diagnostics_msg(later).status[0]
    got = {kv.key: kv.value for kv in st.values}['stream_extrapolation_age_s']
    assert float(got) == pytest.approx((later - stamps[-1]) * 1e-9, abs=1e-12)
    assert (values['stream_steps'], values['stream_ends'], values['stream_brakes']) == (
        '0',
        '0',
        '0',
    )
    assert node.controller.goals_accepted == len(stamps)
    # no goal for longer than stream.timeout_s: the stream has ended, its age goes on
    cycles(node, 60)
    _, _, values = head(node)
    assert values['stream_active'] == 'False' and values['stream_ends'] == '1'
    assert float(values['stream_extrapolation_age_s']) == pytest.approx(
        (node.sim_clock.ns - stamps[-1]) * 1e-9, abs=1e-12
    )


# ---------------------------------------------------------------- the head's precedence
def test_waiting_then_refusals_named_together_then_at_rest(context):
    node = make_node(context, start_from='joint_states', control_rate_hz=500.0)
    try:
        mech = node.controller.mechanism
        cycles(node)
        assert head(node)[:2] == (
            1,
            'waiting for joint_states on /joint_states: nothing commanded',
        )
        # a goal before any measurement is refused, an ERROR with the reason
        deliver(node, stamped_goal(node, 0.0, 0.0, mech.home_z))
        cycles(node)
        level, message, values = head(node)
        reason = 'no command yet: waiting for joint_states on /joint_states'
        assert (level, message) == (2, f'goal rejected: {reason}')
        assert (values['rejected_limit'], values['rejected_leg']) == ('waiting', '')
        # a measured state lacking a joint, while the refused goal is recent: both named
        node._on_joint_states(JointState(name=['slider_1', 'slider_3'], position=[0.15, 0.15]))
        cycles(node)
        level, message, values = head(node)
        assert (level, message) == (
            2,
            f'goal rejected: {reason}; joint_states refused: joint_states lacks slider_2',
        )
        assert values['measurement_refused'] == 'joint_states lacks slider_2'
        # a valid one starts the node there; a second after the refusals it is at rest
        home = mech.inverse_tuple(*mech.home)
        measure(node, home)
        cycles(node, 501)
        measure(node, home)  # fresh
        level, message, values = head(node)
        assert (level, message, values['mode']) == (0, 'at rest', 'running')
        assert not {'goal_rejected', 'measurement_refused'} & set(values)
        assert float(values['following_error_m']) == pytest.approx(0.0, abs=1e-15)
    finally:
        node.destroy_node()


def test_goals_refused_while_held_are_counted_in_a_warn_never_an_error(node):
    mech = node.controller.mechanism
    deliver(node, stamped_goal(node, 0.1, 0.0, mech.home_z))
    cycles(node, 20)
    node._on_hold(Trigger.Request(), Trigger.Response())
    settle(node)
    assert head(node)[:2] == (1, 'holding: hold service')
    for k in range(3):
        deliver(node, stamped_goal(node, 0.05 * k, 0.0, mech.home_z))
        cycles(node)
    level, message, values = head(node)
    assert (level, message) == (1, 'holding: hold service (3 goals refused while held)')
    assert values['goals_refused_while_held'] == '3' and values['held'] == 'True'
    assert values['holds'] == '1' and values['last_hold'] == 'hold service'
    assert 'goal_rejected' not in values
    # an unreachable goal while held is refused as held too: the head says it holds
    deliver(node, stamped_goal(node, 0.0, 0.0, mech.home_z + 1.0))
    cycles(node)
    assert head(node)[:2] == (1, 'holding: hold service (4 goals refused while held)')
    node._on_resume(Trigger.Request(), Trigger.Response())
    cycles(node, 501)
    level, message, values = head(node)
    assert (level, message, values['held']) == (0, 'at rest', 'False')


def test_an_error_ages_out_after_one_second_of_the_nodes_clock(node):
    mech = node.controller.mechanism
    cycles(node)
    deliver(node, stamped_goal(node, 0.0, 0.0, mech.home_z + 1.0))
    cycles(node, 499)  # 0.998 s later
    assert head(node)[0] == 2
    cycles(node, 2)  # 1.002 s
    assert head(node)[:2] == (0, 'at rest')


# ---------------------------------------------------------------- the control loop's values
class LoopClock:
    """The loop's own clock (``time.perf_counter`` of the node module), set by the test."""

    def __init__(self) -> None:
        self.t = 1000.0

    def perf_counter(self) -> float:
        return self.t


def reference_summary(values):
    s = sorted(values)
    n = len(s)
    return {'p50': s[(50 * (n - 1)) // 100], 'p99': s[(99 * (n - 1)) // 100], 'max': s[-1]}


def test_the_loop_reports_its_periods_late_cycles_and_rate(node, monkeypatch):
    import time

    clock = LoopClock()
    fake = types.SimpleNamespace(
        perf_counter=clock.perf_counter, monotonic=time.monotonic, sleep=time.sleep
    )
    monkeypatch.setattr(node_module, 'time', fake)
    rng = np.random.default_rng(7)
    # 300 periods near 2 ms; three of them late (over 3 ms), one just short of it (2.99 ms)
    periods = list(2e-3 + rng.uniform(-2e-4, 2e-4, 300))
    periods[50], periods[120], periods[200], periods[260] = 3.1e-3, 4e-3, 2.99e-3, 10e-3
    times = [clock.t]
    cycles(node)  # the first cycle has no period
    for p in periods:
        clock.t += p
        times.append(clock.t)
        cycles(node)
    measured = list(np.diff(times))  # the periods as the node's clock differences give them
    level, message, values = loop(node)
    assert (level, message) == (0, 'on time')
    assert values['late_cycles_recent'] == '3 of 300'
    assert values['missed_cycles'] == '3'
    assert values['cycles'] == str(node._cycle) == '301'
    assert values['rate_hz'] == '500'
    for key, value in reference_summary(measured).items():
        assert values[f'period_{key}_us'] == f'{value * 1e6:.1f}', key
    assert values['period_max_us'] == '10000.0'
    assert values['compute_p99_us'] == '0.0'  # no time passed inside a cycle
    # one more late period: 4 of 301 is over 1 %
    clock.t += 3.5e-3
    cycles(node)
    level, message, values = loop(node)
    assert (level, message) == (
        1,
        '4 of the last 301 cycles late (> 1.5 periods): see realtime_priority',
    )
    assert values['late_cycles_recent'] == '4 of 301' and values['missed_cycles'] == '4'


def test_a_new_control_rate_restarts_the_periods_and_is_reported(node, monkeypatch):
    import time

    from rclpy.parameter import Parameter

    clock = LoopClock()
    monkeypatch.setattr(
        node_module,
        'time',
        types.SimpleNamespace(perf_counter=clock.perf_counter, monotonic=time.monotonic),
    )
    for _ in range(20):
        clock.t += 5e-3  # late at 500 Hz
        cycles(node)
    assert loop(node)[2]['late_cycles_recent'] == '19 of 19'
    assert node.set_parameters([Parameter('control_rate_hz', value=100.0)])[0].successful
    for _ in range(11):
        clock.t += 10.2e-3  # on time at 100 Hz
        cycles(node)
    level, message, values = loop(node)
    assert (level, message) == (0, 'on time')
    assert values['rate_hz'] == '100' and values['late_cycles_recent'] == '0 of 10'


def managed_node(context, start_from: str):
    """Return a lifecycle node on a clock of the test's own, unconfigured."""
    from node_harness import SimClock
    from prs3_ros.lifecycle_node import Prs3LifecycleNode
    from rclpy.parameter import Parameter

    clock = SimClock()
    node = Prs3LifecycleNode(
        context=context,
        now_ns=clock,
        parameter_overrides=[Parameter('start_from', value=start_from)],
    )
    node.sim_clock = clock
    return node


def test_a_managed_node_is_inactive_until_activated_and_refuses_goals_meanwhile(context):
    node = managed_node(context, 'home')
    try:
        node.trigger_configure()
        node.destroy_timer(node._timer)  # the test drives the cycles
        cycles(node)
        assert head(node)[:2] == (0, 'inactive (managed node): nothing commanded')
        deliver(node, stamped_goal(node, 0.0, 0.0, node.controller.mechanism.home_z))
        cycles(node)
        level, message, values = head(node)
        assert (level, message) == (
            2,
            'goal rejected: inactive (managed node): activate it to command',
        )
        assert values['rejected_limit'] == 'inactive' and values['goals_accepted'] == '0'
        homing = node._on_home(Trigger.Request(), Trigger.Response())  # nor ~/home
        assert not homing.success and homing.message == 'not commanding: inactive'
        assert not node.controller.moving
        node.trigger_activate()
        if node._timer is not None:
            node.destroy_timer(node._timer)
        cycles(node, 501)
        assert head(node)[:2] == (0, 'at rest')
    finally:
        node.destroy_node()


def test_a_managed_node_starts_at_a_fresh_measurement_and_takes_goals_again_when_reactivated(
    context,
):
    """
    Activated, it starts where the joints were measured; inactive again, goals are refused.

    And a deactivation's brake leaves the head held: the next activation lifts the hold, or
    every goal after it would be refused as "held".
    """
    from prs3_ros.node import RUNNING

    node = managed_node(context, 'joint_states')

    def activate():
        node.trigger_activate()
        if node._timer is not None:
            node.destroy_timer(node._timer)

    try:
        node.trigger_configure()
        node.destroy_timer(node._timer)  # the test drives the cycles
        mech = node.controller.mechanism
        home = list(mech.inverse(*mech.home))
        node._on_joint_states(JointState(name=list(NAMES), position=home))
        measured = tuple(mech.inverse(0.03, -0.02, mech.home_z))  # the joints moved since
        node._on_joint_states(JointState(name=list(NAMES), position=list(measured)))
        activate()
        cycles(node)
        assert node.mode == RUNNING and tuple(node._messages.joints.position) == measured
        deliver(node, stamped_goal(node, 0.1, 0.0, mech.home_z))
        cycles(node, 40)
        with own_cycles(node):  # the deactivation's brake runs its cycles itself
            node.trigger_deactivate()
        assert not node.controller.moving and node.controller.held  # braked on the way
        deliver(node, stamped_goal(node, 0.0, 0.1, mech.home_z))
        assert node.controller.last_rejection.limit == 'inactive'
        node._on_joint_states(
            JointState(name=list(NAMES), position=list(node._messages.joints.position))
        )
        activate()
        assert not node.controller.held
        deliver(node, stamped_goal(node, 0.0, 0.1, mech.home_z))
        cycles(node, 700)
        target = mech.inverse(0.0, 0.1, mech.home_z)
        assert max(abs(a - b) for a, b in zip(node._messages.joints.position, target)) < 1e-9
    finally:
        node.destroy_node()


def test_another_publisher_on_the_commands_is_an_error_naming_both(node):
    import time

    import rclpy

    intruder = rclpy.create_node('intruder', context=node.context)
    try:
        deliver(node, stamped_goal(node, 0.2, 0.0, node.controller.mechanism.home_z))
        cycles(node, 20)
        assert node.controller.moving
        intruder.create_publisher(JointState, 'joint_commands', 10)
        for _ in range(500):  # the graph learns of it (a condition, not a time, is waited for)
            if node.count_publishers('/joint_commands') == 2:
                break
            time.sleep(0.01)
        cycles(node, 10)  # the commands are checked every 10th cycle at 500 Hz
        # stopped where the drive holds the last command: nothing runs on behind the conflict
        assert not node.controller.moving
        assert node.controller.joints.state.position == tuple(node._messages.joints.position)
        level, message, values = head(node)
        assert (level, values['mode']) == (2, 'command conflict')
        assert message == (
            'not commanding, another publisher: /joint_commands has 2 publishers (/intruder, '
            '/prs3_kinematics) (resume when gone)'
        )
        published = node.commands_published
        cycles(node, 20)
        assert node.commands_published == published  # it stopped commanding
        refused = node._on_resume(Trigger.Request(), Trigger.Response())
        assert not refused.success and '/intruder' in refused.message
        assert node.mode == 'command conflict'
    finally:
        intruder.destroy_node()
