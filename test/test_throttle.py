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

"""The log throttle: one line per kind per interval, the held-back ones counted; the node's use."""

from node_harness import cycles, make_node
from prs3_ros.conversions import pose_goal_msg
from prs3_ros.throttle import LogThrottle
import pytest
import rclpy
from rclpy.context import Context
from rclpy.serialization import serialize_message


def test_one_line_per_kind_per_interval_and_the_held_ones_counted():
    t = LogThrottle(1.0)
    assert t.due('a', 10.0) == 0  # the first: due, none held
    assert t.due('a', 10.5) is None
    assert t.due('b', 10.5) == 0  # kinds are apart
    assert t.due('a', 10.999) is None
    assert t.due('a', 11.0) == 2  # an interval after the last line: the two held back
    assert t.due('a', 11.5) is None
    assert t.suffix('a', 12.25) == ' (1 more since)'
    assert t.suffix('a', 13.5) == ''
    assert t.suffix('a', 13.6) is None
    assert t.suffix('b', 11.49) is None and t.suffix('b', 11.5) == ' (1 more since)'


def test_a_second_line_at_the_same_instant_is_held_and_the_default_is_one_second():
    t = LogThrottle()
    assert t.interval_s == 1.0
    assert t.due('a', 5.0) == 0
    assert t.due('a', 5.0) is None  # no time passed: within the interval
    assert t.due('a', 5.999) is None and t.due('a', 6.0) == 2


def test_a_clock_that_went_back_makes_the_line_due():
    t = LogThrottle(1.0)
    assert t.due('a', 100.0) == 0
    assert t.due('a', 5.0) == 0  # sim time reset: not held for 95 s
    assert t.due('a', 5.5) is None


def test_the_clock_is_the_given_one_and_zero_interval_holds_nothing():
    now = [0.0]
    t = LogThrottle(2.0, clock=lambda: now[0])
    assert t.due('a') == 0
    now[0] = 1.9
    assert t.due('a') is None
    now[0] = 2.0
    assert t.due('a') == 1
    z = LogThrottle(0.0)
    assert [z.due('a', 1.0) for _ in range(3)] == [0, 0, 0]
    with pytest.raises(ValueError, match='interval_s must be >= 0'):
        LogThrottle(-1.0)
    with pytest.raises(ValueError):
        LogThrottle(float('nan'))


def test_a_flood_of_bad_goals_logs_one_warn_per_second_saying_how_many_more():
    context = Context()
    rclpy.init(context=context, args=['--ros-args', '--params-file', 'config/pm1.yaml'])
    node = make_node(context)
    try:
        now = [0.0]
        node._log_throttle = LogThrottle(1.0, clock=lambda: now[0])
        lines = []
        logger = node.get_logger()
        node.get_logger = lambda: Recorder(logger, lines)
        bad = pose_goal_msg(0.0, 0.0, 0.3, frame_id='tool0')
        for k in range(30):  # 30 refusals, 10 a second
            now[0] = k / 10
            node._on_goal(serialize_message(bad))
            cycles(node)
        assert node.controller.goals_rejected == 30
        refusals = [text for level, text in lines if text.startswith('goal rejected')]
        assert [level for level, text in lines if text.startswith('goal rejected')] == ['warn'] * 3
        assert refusals[0].endswith("is not the base frame 'prs3_base'")
        assert refusals[1].endswith(' (9 more since)') and refusals[2].endswith(' (9 more since)')
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


class Recorder:
    """A logger that records (level, text) and passes every other call on."""

    def __init__(self, logger, lines):
        self._logger, self._lines = logger, lines

    def warning(self, text, **kw):
        self._lines.append(('warn', text))

    def error(self, text, **kw):
        self._lines.append(('error', text))

    def __getattr__(self, name):
        return getattr(self._logger, name)
