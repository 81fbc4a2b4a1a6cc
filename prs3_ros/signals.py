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
SIGINT and SIGTERM for a process that must end cleanly: a flag, and a watchdog for a stuck end.

The signal only sets :data:`STOP`, which :func:`prs3_ros.runtime.run` honours between callbacks;
should the teardown then hang (a DDS or executor hang), the watchdog ends the process. Standard
library only: the entry points install it before anything heavy is imported.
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
