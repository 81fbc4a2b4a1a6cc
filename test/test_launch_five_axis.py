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
launch_testing test of the five-axis configuration with the mock's RTCP stream.

``spindle_head.launch.py config:=pm1_xy.yaml mock:=true``: the mock CNC holds the tool tip while
the tool axis circles; the tip the node reports (tcp_pose, the forward kinematics of its commanded
joints) stays put. Skipped where launch_testing or a sourced install is missing.
"""

import math
import time
import unittest

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from launch_support import LAUNCH_MISSING, share, spindle_head_test_description
import numpy as np
from prs3_ros.runtime import make_executor
import pytest
import rclpy
from rclpy.task import Future
from ros_probe import held_up_windows, outside_windows, StallWatch, stamp_ns
from sensor_msgs.msg import JointState

if LAUNCH_MISSING:

    def test_launch_five_axis():
        pytest.skip(LAUNCH_MISSING)

else:
    import launch_testing.actions
    import launch_testing.asserts

    CONFIG = share('config', 'pm1_xy.yaml')
    #: tilted tips in a row on the point that say the head has caught the stream (50 ms)
    CAUGHT = 25
    #: the node's stream counters (/diagnostics) that say it did not follow the stream there
    STREAM_EVENTS = ('stream_ends', 'stream_brakes', 'stream_fallbacks')

    @pytest.mark.launch_test
    def generate_test_description():
        return spindle_head_test_description(
            100, config=CONFIG, mock='true', mock_pattern='circle'
        )

    class TestFiveAxis(unittest.TestCase):
        """While the launch runs: the tip held while the tool axis moves."""

        @classmethod
        def setUpClass(cls):
            rclpy.init()
            cls.node = rclpy.create_node('prs3_launch_five_axis_probe')
            # the node's executor (EventsExecutor): half the CPU of rclpy's default for the
            # node's 500 Hz topics, CPU the node under test needs on a 2-core machine
            cls.executor = make_executor(cls.node.context)
            cls.executor.add_node(cls.node)

        @classmethod
        def tearDownClass(cls):
            cls.executor.shutdown()
            cls.node.destroy_node()
            rclpy.shutdown()

        def test_the_tip_stays_while_the_head_sweeps(self):
            joints, tips, goals = [], [], []
            self.node.create_subscription(JointState, 'joint_commands', joints.append, 1000)
            self.node.create_subscription(PoseStamped, 'tcp_pose', tips.append, 1000)
            self.node.create_subscription(PoseStamped, 'tool_goal', goals.append, 1000)
            # the node's own stream events, by its statuses' stamps: where it ended the stream,
            # braked it or fell back (goals held up on the way), the head caught up afterwards
            events = []

            def on_diagnostics(msg):
                for status in msg.status:
                    values = {kv.key: kv.value for kv in status.values}
                    if all(k in values for k in STREAM_EVENTS):
                        counts = tuple(values[k] for k in STREAM_EVENTS)
                        events.append((stamp_ns(msg.header.stamp), counts))

            self.node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 100)
            end = time.monotonic() + 60.0
            watch = StallWatch()
            stalls = []

            def held(judged_only=True):
                # the stream's first setpoint is a step away from home (the circle starts at
                # theta = A), planned to rest in joint space: the tip is held once the head has
                # caught the stream (the join from the step, with a brake where the join would
                # leave the stroke, takes up to a second): judged from 1 s after the first of
                # CAUGHT tilted tips in a row on the point (a join can pass through the point:
                # one tip there once started the judging 0.12 s before a 3 mm swing, in CI)
                if not goals:
                    return []
                p = goals[0].pose.position
                point = (p.x, p.y, p.z)
                run, caught_at = 0, None
                for t in sorted(tips, key=stamp_s):
                    on = dist(t, point) < 1e-5 and abs(t.pose.orientation.w) < math.cos(0.05)
                    run = run + 1 if on else 0  # tilted (home has the tip there too), on it
                    if run == 1:
                        first_on = t
                    if run == CAUGHT:
                        caught_at = stamp_s(first_on)
                        break
                if caught_at is None:
                    return []
                held = [t for t in steady(tips, goals) if stamp_s(t) > caught_at + 1.0]
                if not judged_only:
                    return held
                # where the machine stalled the processes, the node's commands paused for ten
                # cycles (20 ms) or the node's statuses counted a stream end, brake or fallback,
                # the commands caught up afterwards: the tip is judged outside those windows
                # and the 0.3 s after each (as test_processes_five_axis)
                changed = [
                    (t0, t1) for (t0, c0), (t1, c1) in zip(events, events[1:]) if c1 != c0
                ]
                windows = held_up_windows(
                    stalls + changed, [stamp_ns(j.header.stamp) for j in joints], 20_000_000
                )
                return [t for t in held if outside_windows(stamp_ns(t.header.stamp), windows)]

            try:
                while time.monotonic() < end and len(held()) < 400:
                    self.executor.spin_until_future_complete(Future(), timeout_sec=0.5)
            finally:
                stalls.extend(watch.close())
            self.assertGreaterEqual(
                len(held(judged_only=False)), 400, 'no steady stretch of the mock stream'
            )
            self.assertTrue(events, 'no status with the stream counters')
            caught = held()
            if len(caught) < 100:  # (unittest's skip: launch_testing runs this case)
                self.skipTest(
                    f'the machine stalled {len(stalls)} times: {len(caught)} tips left to judge'
                )
            self.assertEqual(list(joints[-1].name)[:2], ['axis_x', 'axis_y'])
            # the mock holds one tip point in every goal
            point = goals[0].pose.position
            point = (point.x, point.y, point.z)
            for g in goals:
                p = g.pose.position
                self.assertEqual((p.x, p.y, p.z), point)
            # and the head caught the stream soon after it began (its first held tip, judged
            # or not: a stall's window after it says nothing of when the head caught up)
            first = min(stamp_s(t) for t in held(judged_only=False))
            self.assertLess(first - stamp_s(goals[0]), 5.0)
            travel = [
                max(j.position[k] for j in joints) - min(j.position[k] for j in joints)
                for k in range(2)
            ]
            self.assertGreater(sum(travel), 1e-3, 'the X/Y axes did not work to hold the tip')
            tilted = [t for t in caught if abs(t.pose.orientation.w) < math.cos(0.05)]
            self.assertGreater(len(tilted), 100, 'the tool axis did not move')
            worst = max(caught, key=lambda t: dist(t, point))
            self.assertLess(
                dist(worst, point),
                1e-5,
                f'{stamp_s(worst) - stamp_s(caught[0]):.3f} s into the held stretch',
            )

    def dist(tip_msg, point):
        p = tip_msg.pose.position
        return math.dist((p.x, p.y, p.z), point)

    def stamp_s(msg):
        return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9

    def steady(tips, goals, window_s=1.0, gap_s=0.05):
        """
        Return the tips reported while the mock stream was steady, judged by stamps only.

        A loaded 2-core machine may starve the mock: the stream then ends, the head brakes and
        catches the stream again, moving the tip meanwhile. Steady = no gap over gap_s among the
        goal stamps of the window_s before.
        """
        if not goals:
            return []
        g = np.sort([stamp_s(m) for m in goals])
        holes = np.flatnonzero(np.diff(g) > gap_s)  # a hole between g[i] and g[i + 1]
        out = []
        for t in tips:
            ts = stamp_s(t)
            if not g[0] <= ts <= g[-1]:
                continue
            # the window [ts - window_s, ts] must not overlap a hole
            if not np.any((g[holes] < ts) & (g[holes + 1] > ts - window_s)):
                out.append(t)
        return out

    @launch_testing.post_shutdown_test()
    class TestShutdown(unittest.TestCase):
        """After the launch: every process exited cleanly."""

        def test_exit_codes(self, proc_info):
            launch_testing.asserts.assertExitCodes(proc_info)
