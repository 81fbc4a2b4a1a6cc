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
launch_testing test of launch/spindle_head.launch.py with the mock CNC stream.

Runs under `colcon test` on a real ROS 2 Jazzy install; skipped where launch_testing is missing
(the pip-only path), where test_processes.py checks the same behaviour with plain processes.
"""

import math
import time
import unittest

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from launch_support import LAUNCH_MISSING, share, spindle_head_test_description
from prs3_ros.config import load_parameters, mechanism_from_params
from prs3_ros.runtime import make_executor
import pytest
import rclpy
from rclpy.task import Future
from sensor_msgs.msg import JointState

if LAUNCH_MISSING:

    def test_launch_spindle_head():
        pytest.skip(LAUNCH_MISSING)

else:
    import launch_testing.actions
    import launch_testing.asserts

    CONFIG = share('config', 'pm1.yaml')

    @pytest.mark.launch_test
    def generate_test_description():
        return spindle_head_test_description(
            150, config=CONFIG, mock='true', mock_pattern='circle', mock_malformed_every='25'
        )

    class TestSpindleHead(unittest.TestCase):
        """While the launch runs: what the node publishes."""

        @classmethod
        def setUpClass(cls):
            rclpy.init()
            cls.node = rclpy.create_node('prs3_launch_test_probe')
            # the node's executor (EventsExecutor): half the CPU of rclpy's default for the
            # node's 500 Hz topics, CPU the node under test needs on a 2-core machine
            cls.executor = make_executor(cls.node.context)
            cls.executor.add_node(cls.node)

        @classmethod
        def tearDownClass(cls):
            cls.executor.shutdown()
            cls.node.destroy_node()
            rclpy.shutdown()

        def test_commands_offsets_and_diagnostics(self, proc_output):
            joints, offsets, diags = [], {}, []
            self.node.create_subscription(JointState, 'joint_commands', joints.append, 1000)
            self.node.create_subscription(
                PoseStamped,
                'parasitic_offset',
                lambda m: offsets.__setitem__((m.header.stamp.sec, m.header.stamp.nanosec), m),
                1000,
            )
            self.node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 100)

            def rejected():
                return any('goal rejected' in s.message for d in diags for s in d.status)

            # until the mock has moved the head for 500 cycles and a malformed goal was refused
            # (conditions, not a fixed time: a loaded machine only takes longer)
            end = time.monotonic() + 60.0
            moving, seen = [], 0
            while time.monotonic() < end and not (len(moving) > 500 and rejected()):
                self.executor.spin_until_future_complete(Future(), timeout_sec=0.05)
                fresh, seen = joints[seen:], len(joints)
                moving += [j for j in fresh if max(map(abs, j.velocity)) > 1e-4]
            mech = mechanism_from_params(load_parameters(CONFIG))
            self.assertGreater(len(moving), 500, 'the mock stream did not move the head')
            for j in joints:
                self.assertTrue(all(math.isfinite(v) for v in list(j.position) + list(j.velocity)))
                self.assertTrue(all(mech.stroke[0] <= v <= mech.stroke[1] for v in j.position))
            for j in moving[::25]:
                key = (j.header.stamp.sec, j.header.stamp.nanosec)
                if key in offsets:
                    res = mech.forward_solve(list(j.position))
                    p = offsets[key].pose.position
                    self.assertAlmostEqual(p.x, res.x, delta=1e-9)
                    self.assertAlmostEqual(p.y, res.y, delta=1e-9)
            messages = [s.message for d in diags for s in d.status]
            self.assertTrue(
                any('goal rejected' in m for m in messages), 'malformed goals left no ERROR'
            )

    @launch_testing.post_shutdown_test()
    class TestShutdown(unittest.TestCase):
        """After the launch: every process exited cleanly."""

        def test_exit_codes(self, proc_info):
            launch_testing.asserts.assertExitCodes(proc_info)
