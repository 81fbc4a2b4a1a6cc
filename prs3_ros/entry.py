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
The executables' entry points, which catch SIGINT and SIGTERM before anything heavy is imported.

Importing rclpy, numpy and ruckig takes a few hundred milliseconds; a launch file shut down in that
window would otherwise see a KeyboardInterrupt traceback (exit 1) or a SIGTERM death. Here the
signal only sets :data:`prs3_ros.signals.STOP`, which :func:`prs3_ros.runtime.run` honours as
soon as it starts. Each entry point imports its executable only when called.
"""

from .signals import catch_signals


def prs3_node() -> int:
    """Run ``prs3_node``."""
    catch_signals()
    from .node import main

    return main()


def prs3_mock_cnc() -> int:
    """Run ``prs3_mock_cnc``."""
    catch_signals()
    from .mock_cnc import main

    return main()


def prs3_mock_drive() -> int:
    """Run ``prs3_mock_drive``."""
    catch_signals()
    from .mock_drive import main

    return main()


def prs3_echo() -> int:
    """Run ``prs3_echo``."""
    catch_signals()
    from .echo import main

    return main()


def prs3_lifecycle_node() -> int:
    """Run ``prs3_lifecycle_node``."""
    catch_signals()
    from .lifecycle_node import main

    return main()


def prs3_linuxcnc() -> int:
    """Run ``prs3_linuxcnc``."""
    catch_signals()
    from .linuxcnc_bridge import main

    return main()
