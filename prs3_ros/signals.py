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

import ctypes
import ctypes.util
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


class _SigEvent(ctypes.Structure):
    """glibc's ``struct sigevent`` (64 bytes), as ``SIGEV_THREAD`` uses it."""

    _fields_ = [
        ('sigev_value', ctypes.c_void_p),
        ('sigev_signo', ctypes.c_int),
        ('sigev_notify', ctypes.c_int),
        ('sigev_notify_function', ctypes.c_void_p),
        ('sigev_notify_attributes', ctypes.c_void_p),
        ('_pad', ctypes.c_byte * 32),
    ]


class _TimeSpec(ctypes.Structure):
    _fields_ = [('tv_sec', ctypes.c_long), ('tv_nsec', ctypes.c_long)]


class _ITimerSpec(ctypes.Structure):
    _fields_ = [('it_interval', _TimeSpec), ('it_value', _TimeSpec)]


_SIGEV_THREAD = 2
_CLOCK_MONOTONIC = 1


def _exit_0_timer():
    """
    Create an unarmed C-level timer that calls ``_exit(0)``; return its arming function or None.

    A teardown can stall in C code that holds the GIL (rclpy's ``destroy_node`` waiting in DDS,
    seen under full CPU load), and then no Python thread runs: not the watchdog below, not a
    signal handler. A POSIX timer with ``SIGEV_THREAD`` runs its function on a thread of its own
    that never touches Python; the function is libc's ``_exit``, whose argument is the timer's
    value, 0. The returned function arms it ``seconds`` ahead and says whether it did. Linux
    (glibc) only: elsewhere, or should anything here fail, None.
    """
    try:
        libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
        create = getattr(libc, 'timer_create', None)
        timers = libc
        if create is None:  # glibc before 2.34 keeps the timers in librt
            timers = ctypes.CDLL(ctypes.util.find_library('rt') or 'librt.so.1')
            create = timers.timer_create
        settime = timers.timer_settime
        event = _SigEvent()
        event.sigev_value = None  # sival_int 0: _exit(0)
        event.sigev_notify = _SIGEV_THREAD
        event.sigev_notify_function = ctypes.cast(libc._exit, ctypes.c_void_p).value
        timer = ctypes.c_void_p()
        if create(_CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(timer)) != 0:
            return None
    except (OSError, AttributeError, TypeError, ValueError):
        return None

    def arm(seconds: float) -> bool:
        whole = int(seconds)
        spec = _ITimerSpec(it_value=_TimeSpec(whole, int((seconds - whole) * 1e9)))
        try:
            return settime(timer, 0, ctypes.byref(spec), None) == 0
        except (OSError, TypeError, ValueError):
            return False

    return arm


_arm_exit_0 = None
_arming = threading.Lock()


def _arm_timers(grace_s: float) -> None:
    """
    Arm the C-level timers once, from whichever sees the first signal first.

    The Python signal handler runs on the main thread before it goes back to any teardown, and
    the watchdog thread wakes on the C-level handler's byte; either may be first, and the other
    finds them armed. faulthandler dumps the tracebacks half a second after the grace and the
    ``_exit(0)`` timer ends the process a second after it; where that timer cannot be armed,
    faulthandler ends it (exit code 1).
    """
    if not _arming.acquire(blocking=False):
        return  # armed already, or being armed now by the other
    if _arm_exit_0 is not None and _arm_exit_0(grace_s + 1.0):
        faulthandler.dump_traceback_later(grace_s + 0.5, exit=False)
    else:
        faulthandler.dump_traceback_later(grace_s + 1.0, exit=True)


def _on_signal(signum, frame) -> None:
    STOP.set()
    _arm_timers(SHUTDOWN_GRACE_S)


def _watch_shutdown(fd: int, grace_s: float) -> None:
    """
    End the process ``grace_s`` after the first signal if it has not ended by then.

    The byte on ``fd`` comes from the C-level signal handler (``signal.set_wakeup_fd``), so the
    watch starts even when the main thread is stuck in C code and cannot run Python handlers. A
    stuck teardown (a DDS or executor hang) then ends with every thread's traceback on stderr
    and exit code 0, rather than a SIGKILL. Should the interpreter itself be stuck (C code
    holding the GIL), the C-level timers of :func:`_arm_timers` take over.
    """
    os.read(fd, 1)
    _arm_timers(grace_s)
    time.sleep(grace_s)
    faulthandler.cancel_dump_traceback_later()  # this dump instead of faulthandler's
    sys.stderr.write(
        f'{os.path.basename(sys.argv[0])}: still running {grace_s:g} s after the shutdown signal; '
        'the threads were:\n'
    )
    faulthandler.dump_traceback(all_threads=True)
    sys.stderr.flush()
    os._exit(0)


def catch_signals() -> threading.Event:
    """Make SIGINT and SIGTERM set :data:`STOP` (once per process); return it."""
    global _installed, _arm_exit_0
    if not _installed:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, _on_signal)
        if threading.current_thread() is threading.main_thread():
            _arm_exit_0 = _exit_0_timer()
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
