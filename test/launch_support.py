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
Whether the launch stack and an installed prs3_ros are there, for the launch tests.

launch_testing's pytest plugin imports every test module itself, outside pytest's handling of
skips: a module-level ``pytest.skip`` there aborts the whole collection. A launch test module
therefore asks :data:`LAUNCH_MISSING` and defines a plain skipping test instead of its launch
description when the stack (../shared/launch-jazzy) or a sourced colcon install is missing.
"""

import importlib.util


def _missing() -> str | None:
    for module in ('launch', 'launch_ros', 'launch_testing', 'ament_index_python'):
        if importlib.util.find_spec(module) is None:
            return f'the launch stack is not installed ({module} missing)'
    from ament_index_python.packages import get_package_share_directory

    try:
        get_package_share_directory('prs3_ros')
    except (LookupError, OSError) as exc:  # no colcon install sourced
        return f'prs3_ros is not installed in a sourced workspace ({exc})'
    return None


#: Why the launch tests cannot run here, or None.
LAUNCH_MISSING = _missing()


def share(*parts: str) -> str:
    """Return a path in the installed package's share directory."""
    import os

    from ament_index_python.packages import get_package_share_directory

    return os.path.join(get_package_share_directory('prs3_ros'), *parts)


def spindle_head_test_description(domain_base: int, **launch_arguments: str):
    """
    Return the launch description of a launch test: spindle_head.launch.py with these arguments.

    The test's own DDS domain (``domain_base`` + pid % 50 unless ROS_DOMAIN_ID is set), localhost
    only: for this process (the probe) and, through the launch context, for the launched ones.
    """
    import os

    import launch
    from launch.launch_description_sources import PythonLaunchDescriptionSource
    import launch_testing.actions

    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_DOMAIN_ID', str(domain_base + os.getpid() % 50))
    env = [
        launch.actions.SetEnvironmentVariable(name, os.environ[name])
        for name in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID')
    ]
    head = launch.actions.IncludeLaunchDescription(
        PythonLaunchDescriptionSource(share('launch', 'spindle_head.launch.py')),
        launch_arguments=launch_arguments.items(),
    )
    return launch.LaunchDescription(env + [head, launch_testing.actions.ReadyToTest()])
