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
launch_testing test of launch/linuxcnc.launch.py: the chain runs a program and ends with it.

``linuxcnc.launch.py program:=test/data/linuxcnc/chain_head.ngc``: LinuxCNC runs the program,
the launch ends by itself when the bridge has printed its summary, and every process exits 0.
The active test only waits for the bridge's end (the launch then shuts down: a test still
running would be cut off); the checks are post-shutdown. Skipped where launch_testing, a sourced
install or LinuxCNC is missing (test_linuxcnc_chain.py runs the same chain as plain processes).
"""

import os
from pathlib import Path
import unittest

from launch_support import LAUNCH_MISSING, share
import pytest

PROGRAM = Path(__file__).resolve().parent / 'data' / 'linuxcnc' / 'chain_head.ngc'


def _missing() -> str | None:
    if LAUNCH_MISSING:
        return LAUNCH_MISSING
    from prs3_ros.linuxcnc_bridge import linuxcnc_missing

    return linuxcnc_missing()


MISSING = _missing()

if MISSING:

    def test_launch_linuxcnc():
        pytest.skip(MISSING)

else:
    import launch
    from launch.launch_description_sources import PythonLaunchDescriptionSource
    import launch_testing.actions
    import launch_testing.asserts

    @pytest.mark.launch_test
    def generate_test_description():
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        os.environ.setdefault('ROS_DOMAIN_ID', str(200 + os.getpid() % 30))
        env = [
            launch.actions.SetEnvironmentVariable(name, os.environ[name])
            for name in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID')
        ]
        chain = launch.actions.IncludeLaunchDescription(
            PythonLaunchDescriptionSource(share('launch', 'linuxcnc.launch.py')),
            launch_arguments={'program': str(PROGRAM)}.items(),
        )
        return launch.LaunchDescription(env + [chain, launch_testing.actions.ReadyToTest()])

    class TestChain(unittest.TestCase):
        """While the launch runs: wait for the bridge to end (LinuxCNC has run the program)."""

        def test_the_bridge_ends_with_the_program(self, proc_info):
            proc_info.assertWaitForShutdown(process='prs3_linuxcnc', timeout=900)

    @launch_testing.post_shutdown_test()
    class TestShutdown(unittest.TestCase):
        """After the launch: its summary, and every process exited 0."""

        def test_exit_codes(self, proc_info):
            launch_testing.asserts.assertExitCodes(proc_info)

        def test_the_summary_line(self, proc_output):
            text = ''.join(
                output.text.decode(errors='replace')
                for output in proc_output
                if 'prs3_linuxcnc' in output.process_name
            )
            self.assertIn(f'prs3_linuxcnc: {PROGRAM.name}: ', text)
            self.assertIn(', 0 lost, ', text)
