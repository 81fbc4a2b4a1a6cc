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

"""The node in process, driven cycle by cycle on a clock of the test's own."""

import contextlib

from prs3_ros.node import Prs3Node
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message


class SimClock:
    """A clock for the node: nanoseconds that advance only when the test says so."""

    def __init__(self, start_ns: int = 1_000_000_000_000) -> None:
        self.ns = start_ns

    def __call__(self) -> int:
        return self.ns


def make_node(context, *, clock_start_ns: int = 1_000_000_000_000, **params) -> Prs3Node:
    """
    Return a node with these parameters (default ``start_from: home``), its timer stopped.

    Its clock starts at ``clock_start_ns`` (ROS time; a simulator's clock starts near 0).
    """
    params.setdefault('start_from', 'home')
    clock = SimClock(clock_start_ns)
    node = Prs3Node(
        context=context,
        now_ns=clock,
        parameter_overrides=[Parameter(k, value=v) for k, v in params.items()],
    )
    node.destroy_timer(node._timer)  # the test drives the cycles
    node.sim_clock = clock
    return node


def cycles(node: Prs3Node, count: int = 1) -> None:
    """Run ``count`` control cycles, the clock advancing one control period before each."""
    period_ns = int(round(1e9 / node.get_parameter('control_rate_hz').value))
    for _ in range(count):
        node.sim_clock.ns += period_ns
        node._on_cycle()


def deliver(node: Prs3Node, msg, *, tool: bool = False) -> None:
    """
    Hand a goal to the node as its subscription does, and take it in as the next cycle does.

    As its raw subscription does: the message serialized (CDR), decoded when the cycle takes it.
    """
    (node._on_tool_goal if tool else node._on_goal)(serialize_message(msg))
    node._take_goals()


@contextlib.contextmanager
def own_cycles(node: Prs3Node):
    """
    Inside, each read of the node's clock moves it a control period on.

    For what runs the node's cycles itself, one clock read a cycle (``brake_to_rest``, which a
    deactivation or a shutdown calls): its cycles then see the time they would see live.
    """
    read = node._now_ns

    def advancing() -> int:
        node.sim_clock.ns += node._period_ns
        return node.sim_clock.ns

    node._now_ns = advancing
    try:
        yield
    finally:
        node._now_ns = read
