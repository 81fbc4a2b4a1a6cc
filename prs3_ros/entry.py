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
signal only sets :data:`STOP`, which :func:`prs3_ros.runtime.run` honours as soon as it starts.
Standard library only.
"""

import faulthandler
import os
import signal
import sys
import threading
import time

STOP = threading.Event()
_installed = False

#: Seconds a process may take to finish after SIGINT/SIGTERM before the watchdog ends it
#: (launch escalates to SIGTERM after 5 s and to SIGKILL 10 s later).
SHUTDOWN_GRACE_S = 4.0


def _watch_shutdown(fd: int, grace_s: float) -> None:
    """
    End the process ``grace_s`` after the first signal if it has not ended by then.

    The byte on ``fd`` comes from the C-level signal handler (``signal.set_wakeup_fd``), so the
    watch starts even when the main thread is stuck in C code and cannot run Python handlers. A
    stuck teardown (a DDS or executor hang) then ends with every thread's traceback on stderr
    and exit code 0, rather than a SIGKILL; faulthandler's own C-level timer follows a second
    later (exit 1) should the interpreter itself be stuck.
    """
    os.read(fd, 1)
    faulthandler.dump_traceback_later(grace_s + 1.0, exit=True)
    time.sleep(grace_s)
    sys.stderr.write(
        f'{os.path.basename(sys.argv[0])}: still running {grace_s:g} s after the shutdown signal; '
        'the threads were:\n'
    )
    faulthandler.dump_traceback(all_threads=True)
    sys.stderr.flush()
    os._exit(0)


def catch_signals() -> threading.Event:
    """Make SIGINT and SIGTERM set :data:`STOP` (once per process); return it."""
    global _installed
    if not _installed:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: STOP.set())
        if threading.current_thread() is threading.main_thread():
            read, write = os.pipe()
            os.set_blocking(write, False)
            signal.set_wakeup_fd(write, warn_on_full_buffer=False)
            threading.Thread(
                target=_watch_shutdown,
                args=(read, SHUTDOWN_GRACE_S),
                name='shutdown-watchdog',
                daemon=True,
            ).start()
        _installed = True
    return STOP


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
    from .monitor import main

    return main()


def prs3_lifecycle_node() -> int:
    """Run ``prs3_lifecycle_node``."""
    catch_signals()
    from .lifecycle_node import main

    return main()
