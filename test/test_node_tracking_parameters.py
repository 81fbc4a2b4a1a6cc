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
Runtime changes of ``tracking`` and ``stream.*`` reach the controller, in process.

Through ``node.set_parameters`` as ``ros2 param set`` reaches it: the controller's mode and its
tracker's settings change at once (also mid-stream: nothing in them needs rest), a stream being
followed when ``point`` is chosen ends at rest on its last goal as ruckig plans it from where the
head was, and the changed settings decide what the next goals do (a longer timeout bridges a
hole the default ends the stream at, a wider step threshold follows a jump the default plans).
"""

import math

from node_harness import cycles, make_node
from prs3_ros.conversions import pose_goal_msg
from prs3_ros.datatypes import StreamSettings
import pytest
from rclpy.parameter import Parameter
from references import ruckig_plan

DT = 0.002


@pytest.fixture
def node(context):
    n = make_node(context, control_rate_hz=500.0)
    yield n
    n.destroy_node()


def deliver(node, msg) -> None:
    node._on_goal(msg)
    take = getattr(node, '_take_goals', None)  # goals taken by the cycle: take it now
    if take is not None:
        take()


def circle(t):
    w = 2.0 * math.pi * t / 2.0
    return 0.1 * math.sin(w), 0.1 * (math.cos(w) - 1.0)


def stream(node, seconds, *, start_ns=None, every=5, tilt=circle, skip=()):
    """Stamped goals of ``tilt(t)`` every ``every`` cycles for ``seconds``; returns the stamps."""
    start_ns = node.sim_clock.ns if start_ns is None else start_ns
    z = node.controller.mechanism.home_z
    sent = []
    for k in range(round(seconds / DT)):
        if k % every == 0 and k not in skip:
            ns = node.sim_clock.ns
            msg = pose_goal_msg(*tilt((ns - start_ns) * 1e-9), z, frame_id='prs3_base')
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            deliver(node, msg)
            sent.append(ns)
        cycles(node)
    return start_ns, sent


def set_params(node, **values):
    params = [Parameter(k.replace('__', '.'), value=v) for k, v in values.items()]
    return node.set_parameters(params)


def test_every_stream_setting_reaches_the_tracker_at_once_even_mid_stream(node):
    stream(node, 0.3)
    ctl = node.controller
    assert ctl.tracker.active and ctl.moving
    wanted = StreamSettings(
        fit_window_s=0.04,
        max_fit_window_s=0.2,
        delay_s=0.004,
        timeout_s=0.25,
        step_threshold_m=2e-3,
        bandwidth_hz=20.0,
        jerk_bandwidth_hz=3.0,
    )
    results = set_params(
        node,
        stream__fit_window_s=0.04,
        stream__max_fit_window_s=0.2,
        stream__delay_s=0.004,
        stream__timeout_s=0.25,
        stream__step_threshold_m=2e-3,
        stream__bandwidth_hz=20,  # an integer for a double
        stream__jerk_bandwidth_hz=3.0,
    )
    assert all(r.successful for r in results), [r.reason for r in results]
    assert ctl is node.controller and ctl.tracker.settings == wanted
    ref = ctl.tracker.reference
    assert (ref.window_s, ref.max_window_s, ref.bandwidth_hz) == (0.04, 0.2, 3.0)
    assert ctl.tracker.active  # still following
    stream(node, 0.1, start_ns=node.sim_clock.ns - round(0.3e9))
    assert ctl.tracker.active and ctl.tracker.steps == 0


def test_a_refused_stream_setting_leaves_the_tracker_as_it_was(node):
    before = node.controller.tracker.settings
    (result,) = set_params(node, stream__max_fit_window_s=0.01)  # below fit_window_s (0.03)
    assert not result.successful
    assert 'stream.max_fit_window_s' in result.reason and 'stream.fit_window_s' in result.reason
    assert node.controller.tracker.settings == before
    assert node.get_parameter('stream.max_fit_window_s').value == 0.1


def test_point_ends_a_followed_stream_at_rest_on_its_last_goal_as_ruckig_plans_it(node):
    start, sent = stream(node, 0.4)
    ctl = node.controller
    assert ctl.tracker.active and ctl.tracking == 'stream'
    last = ctl.mechanism.inverse_tuple(*circle((sent[-1] - start) * 1e-9), ctl.mechanism.home_z)
    state = ctl.joints.state  # the command of the last cycle
    (result,) = set_params(node, tracking='point')
    assert result.successful
    assert ctl.tracking == 'point' and not ctl.tracker.active  # at once, moving
    plan = ruckig_plan(state, last, ctl.limits)
    positions = []
    for _ in range(round(plan.duration / DT) + 5):
        cycles(node)
        positions.append(tuple(node._messages.joints.position))
    for k, p in enumerate(positions, 1):
        expected = plan.at_time(min(k * DT, plan.duration))[0]
        assert p == pytest.approx(expected, abs=1e-12), k
    assert positions[-1] == pytest.approx(last, abs=1e-8)
    assert tuple(node._messages.joints.velocity) == (0.0, 0.0, 0.0) and not ctl.moving
    status = {kv.key: kv.value for kv in node.diagnostics_msg().status[0].values}
    assert status['tracking'] == 'point' and status['stream_active'] == 'False'
    # from now on stamped goals are planned to rest, one by one, the tracker never engaged
    stream(node, 0.2)
    assert not ctl.tracker.active and ctl.joints.target is not None
    # and back: followed again
    assert set_params(node, tracking='stream')[0].successful
    assert ctl.tracking == 'stream'
    stream(node, 0.2)
    assert ctl.tracker.active


def test_a_longer_timeout_bridges_a_hole_the_default_ends_the_stream_at(node):
    hole = set(range(200, 275))  # no goal for 0.15 s, 0.4 s into the stream
    stream(node, 0.8, skip=hole)
    assert node.controller.tracker.stream_ends == 1  # the default 0.1 s: the stream ended
    cycles(node, 200)
    assert set_params(node, stream__timeout_s=0.2)[0].successful
    ends = node.controller.tracker.stream_ends
    stream(node, 0.8, skip=hole)
    assert node.controller.tracker.stream_ends == ends  # bridged
    assert node.controller.tracker.active


def test_a_wider_step_threshold_follows_a_jump_the_default_plans_to_rest(node):
    def jumping(t):
        psi, theta = circle(t)
        return (psi + 0.01, theta) if t >= 0.3 else (psi, theta)

    stream(node, 0.5, tilt=jumping)
    assert node.controller.tracker.steps == 1  # 0.01 rad moves a slider by about 1.3 mm
    cycles(node, 500)
    assert set_params(node, stream__step_threshold_m=5e-3)[0].successful
    stream(node, 0.5, tilt=jumping)
    assert node.controller.tracker.steps == 1  # no new one: followed


def test_a_stream_setting_alone_stages_nothing(node):
    """
    A change of stream.* alone mid-stream applies at once and stages nothing.

    It used to stage the unchanged geometry and limits with it, so the head reported
    'parameters staged: waiting for the head to come to rest' until it rested.
    """
    stream(node, 0.3)
    assert node.controller.tracker.active
    assert set_params(node, stream__bandwidth_hz=20.0)[0].successful
    assert node.controller.tracker.settings.bandwidth_hz == 20.0
    assert not node.controller.pending_configuration
    cycles(node)
    status = node.diagnostics_msg().status[0]
    values = {kv.key: kv.value for kv in status.values}
    assert 'pending_parameters' not in values, values['pending_parameters']
    assert not status.message.startswith('parameters staged'), status.message


def test_a_stream_setting_while_a_limit_is_staged_keeps_the_limit_staged(node):
    """A staged limit is not dropped by a later stream.* change: it still applies at rest."""
    stream(node, 0.3)
    assert set_params(node, limits__max_jerk_m_s3=[15.0, 15.0, 15.0])[0].successful
    assert node.controller.pending_configuration
    assert set_params(node, stream__bandwidth_hz=20.0)[0].successful
    assert node.controller.pending_configuration
    assert node.controller.tracker.settings.bandwidth_hz == 20.0
    assert node.controller.limits.max_jerk != (15.0, 15.0, 15.0)
