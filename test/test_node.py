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

"""The node in process, with a private rclpy Context per test: no DDS traffic needed."""

import dataclasses
import math

from node_harness import cycles, deliver, make_node
from prs3_ros.conversions import pose_goal_msg, pose_msg, quaternion_from_angles
import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter
from ros_probe import domain_id


@pytest.fixture
def node():
    context = Context()
    rclpy.init(context=context, domain_id=domain_id(60))
    n = make_node(context, control_rate_hz=500.0)
    yield n
    n.destroy_node()
    rclpy.try_shutdown(context=context)


def moving(node):
    """Start a move and run into it: a repeated position then differs from a new one."""
    home_z = node.controller.mechanism.home_z
    deliver(node, pose_goal_msg(0.2, -0.1, home_z, frame_id='prs3_base'))
    cycles(node, 50)
    assert max(map(abs, node._messages.joints.velocity)) > 1e-3


def test_a_non_finite_cycle_is_never_published(node):
    moving(node)
    good = list(node._messages.joints.position)
    real_step = node.controller.step

    def broken(**kw):
        out = real_step(**kw)
        return dataclasses.replace(out, x=math.nan)

    node.controller.step = broken
    published = node.commands_published
    cycles(node)
    assert node.controller.non_finite_cycles == 1
    assert list(node._messages.joints.position) == good
    # the last valid cycle is sent again, stamped now: the drive's command stream goes on
    assert node.commands_published == published + 1
    stamp = node._messages.joints.header.stamp
    assert stamp.sec * 1_000_000_000 + stamp.nanosec == node.sim_clock.ns
    assert all(
        math.isfinite(v)
        for v in (node._messages.offset.pose.position.x, node._messages.pose.pose.position.x)
    )


@pytest.mark.parametrize('field', ['position', 'velocity'])
def test_a_non_finite_slider_command_is_never_published(node, field):
    from prs3_ros.trajectory import SliderState

    moving(node)
    good = list(getattr(node._messages.joints, field))
    real_step = node.controller.step

    def broken(**kw):
        out = real_step(**kw)
        s = out.state
        values = {'position': s.position, 'velocity': s.velocity}
        values[field] = (values[field][0], math.inf, values[field][2])
        state = SliderState(values['position'], values['velocity'], s.acceleration)
        return dataclasses.replace(out, state=state)

    node.controller.step = broken
    cycles(node)
    assert node.controller.non_finite_cycles == 1
    assert list(getattr(node._messages.joints, field)) == good


def test_goals_are_converted_and_delegated(node):
    deliver(
        node, pose_goal_msg(0.1, -0.05, node.controller.mechanism.home_z, frame_id='prs3_base')
    )
    assert node.controller.goals_accepted == 1
    deliver(node, pose_goal_msg(0.1, -0.05, 5.0, frame_id='prs3_base'))
    deliver(
        node,
        pose_msg((0, 0, 0.2), quaternion_from_angles(0, 0, 0), frame_id='prs3_machine'),
        tool=True,
    )
    assert node.controller.goals_rejected == 2
    assert node.controller.last_rejection.limit == 'axes'
    for _ in range(400):
        cycles(node)
    target = node.controller.mechanism.inverse(0.1, -0.05, node.controller.mechanism.home_z)
    assert max(abs(a - b) for a, b in zip(node._messages.joints.position, target)) < 1e-9


def test_parameter_changes_validated_and_staged(node):
    bad = node.set_parameters([Parameter('joint_names', value=['a', 'a', 'b'])])[0]
    assert not bad.successful and 'distinct' in bad.reason
    bad = node.set_parameters([Parameter('axes', value='head_xy')])[0]
    assert not bad.successful
    # at rest: applied between two cycles
    ok = node.set_parameters([Parameter('limits.stroke_m', value=[0.1, 0.2])])[0]
    assert ok.successful
    assert node.controller.mechanism.stroke == (0.1, 0.2)
    # moving: staged until the head is at rest, the reason and /diagnostics agree
    deliver(node, pose_goal_msg(0.2, -0.1, node.controller.mechanism.home_z, frame_id='prs3_base'))
    cycles(node, 20)
    assert node.controller.moving
    ok = node.set_parameters([Parameter('limits.stroke_m', value=[0.104, 0.196])])[0]
    assert ok.successful
    cycles(node)
    assert node.controller.mechanism.stroke == (0.1, 0.2)
    status = node.diagnostics_msg().status[0]
    values = {kv.key: kv.value for kv in status.values}
    assert values['pending_parameters'] == 'waiting for the head to come to rest'
    while node.controller.moving:
        cycles(node)
    cycles(node)
    assert node.controller.mechanism.stroke == (0.104, 0.196)
    assert 'pending_parameters' not in {kv.key for kv in node.diagnostics_msg().status[0].values}


def test_ruckig_failure_holds_and_diagnostics_say_why(node):
    from prs3_ros.trajectory import _JERK_RETRIES
    from ruckig import RuckigError

    home_z = node.controller.mechanism.home_z
    deliver(node, pose_goal_msg(0.2, 0.0, home_z, frame_id='prs3_base'))
    for _ in range(50):
        cycles(node)
    planner = node.controller.trajectory
    real = planner._otg

    class FailEveryTry:  # the plan and its retries with a lower jerk
        calls = 0

        def calculate(self, inp, traj):
            FailEveryTry.calls += 1
            if FailEveryTry.calls <= 1 + len(_JERK_RETRIES):
                raise RuckigError('[ruckig] injected')
            return real.calculate(inp, traj)

    planner._otg = FailEveryTry()
    deliver(node, pose_goal_msg(-0.2, 0.0, home_z, frame_id='prs3_base'))
    status = node.diagnostics_msg().status[0]
    values = {kv.key: kv.value for kv in status.values}
    assert status.level == b'\x02' or status.level == 2
    assert 'injected' in status.message and 'injected' in values['last_hold']
    assert values['rejected_limit'] == 'ruckig' and values['holds'] == '1'
    for _ in range(500):
        cycles(node)
    assert (
        max(map(abs, node._messages.joints.velocity)) == 0.0
    )  # held: at rest, not at the refused goal


def published(node, publisher_attr):
    """Record what the node publishes on one of its publishers (in place of publishing it)."""
    seen = []
    real = getattr(node, publisher_attr)

    class Recorder:
        topic_name = real.topic_name

        def publish(self, msg):
            if hasattr(msg, 'status') and not msg.status[0].name.endswith('spindle head'):
                return  # the control loop's status
            level = msg.status[0].level if hasattr(msg, 'status') else None
            if isinstance(level, bytes):  # rclpy gives a byte field as bytes
                level = ord(level)
            seen.append((node.sim_clock.ns, level))

    setattr(node, publisher_attr, Recorder())
    return seen


def test_diagnostics_keep_their_rate_through_a_flood_of_bad_goals(node):
    """Regression: each rejection pushed the next regular /diagnostics 0.1 s further away."""
    diags = published(node, '_pub_diag')
    bad = pose_goal_msg(0.1, 0.0, 5.0, frame_id='prs3_base')  # unreachable height
    for _ in range(1000):  # 2 s at 500 Hz, five bad goals per cycle
        for _ in range(5):
            deliver(node, bad)
        cycles(node)
    times = [t for t, _ in diags]
    gaps = [(b - a) * 1e-9 for a, b in zip(times, times[1:])]
    # while goals are refused: at most one extra per 10 ms on top of the regular 10 Hz, and never
    # a gap of more than a period (10 Hz) plus the cycles a /diagnostics takes (slices)
    assert 150 <= len(diags) <= 2.0 / 0.01 + 2.0 * 10 + 1, len(diags)
    assert max(gaps) <= 0.1 + 0.002 * 6 + 1e-9, max(gaps)
    assert all(level == 2 for _, level in diags[1:])  # ERROR: goal rejected
    for _ in range(600):  # the rejections age out; the regular rate goes on
        cycles(node)
    tail = [t for t, _ in diags if t > times[-1]]
    assert 10 <= len(tail) <= 13 and diags[-1][1] == 0, (len(tail), diags[-1])


def test_markers_show_the_commanded_sliders_at_their_rate(node):
    seen = []

    class Recorder:
        topic_name = 'markers'

        def publish(self, msg):
            seen.append((node.sim_clock.ns, msg))

    node._pub_markers = Recorder()
    deliver(node, pose_goal_msg(0.2, -0.1, node.controller.mechanism.home_z, frame_id='prs3_base'))
    for _ in range(500):  # 1 s at 500 Hz
        cycles(node)
    assert 9 <= len(seen) <= 11  # 10 Hz
    _, last = seen[-1]
    sliders = next(m for m in last.markers if m.ns == 'sliders')
    mech = node.controller.mechanism
    commanded = list(node._messages.joints.position)
    for leg, d, p in zip(mech.legs, commanded, sliders.points):
        # the markers are of a cycle at most two periods old: at rest, exactly the command
        expected = [b + d * u for b, u in zip(leg.base, leg.rail)]
        assert [p.x, p.y, p.z] == pytest.approx(expected, abs=1e-12)
