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
Real-time scheduling for the control thread, as ros2_control's controller manager does it.

:func:`make_realtime` puts the calling thread under ``SCHED_FIFO`` at a priority and locks the
process's memory (``mlockall(MCL_CURRENT | MCL_FUTURE)``, so no page fault lands in a cycle). A
system may refuse either (no root, no ``rtprio`` / ``memlock`` limit, a container without
``CAP_SYS_NICE``): then the thread keeps normal scheduling and :class:`RealtimeReport` says why,
for the caller to WARN. Allowing a user, in ``/etc/security/limits.conf`` (log in again after)::

    @realtime  -  rtprio   98
    @realtime  -  memlock  unlimited

(with the user in the ``realtime`` group). Linux only; elsewhere the report says it is
unsupported. Standard library only.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from dataclasses import dataclass
import os

__all__ = ['RealtimeReport', 'make_realtime', 'LIMITS_CONF']

#: The limits.conf lines that allow the members of group ``realtime`` what this module asks.
LIMITS_CONF = '@realtime - rtprio 98\n@realtime - memlock unlimited\n'

_MCL_CURRENT, _MCL_FUTURE = 1, 2  # <sys/mman.h> on Linux


@dataclass(frozen=True)
class RealtimeReport:
    """
    What :func:`make_realtime` obtained.

    :param priority: the SCHED_FIFO priority asked for (0: nothing asked).
    :param scheduled: True when the thread now runs under SCHED_FIFO at ``priority``.
    :param memory_locked: True when the memory is locked.
    :param problems: why what was not obtained was refused (empty when all was).
    """

    priority: int
    scheduled: bool
    memory_locked: bool
    problems: tuple[str, ...] = ()

    @property
    def summary(self) -> str:
        """Return one line for a log and /diagnostics."""
        if self.priority == 0:
            return 'off (normal scheduling)'
        got = []
        if self.scheduled:
            got.append(f'SCHED_FIFO {self.priority}')
        if self.memory_locked:
            got.append('memory locked')
        text = ', '.join(got) if got else 'normal scheduling'
        if self.problems:
            text += ' (refused: ' + '; '.join(self.problems) + ')'
        return text


def _mlockall() -> str | None:
    """Lock current and future memory; return why not, or None."""
    name = ctypes.util.find_library('c')
    if name is None:
        return 'mlockall: no C library found'
    libc = ctypes.CDLL(name, use_errno=True)
    if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        return f'mlockall: {os.strerror(err)} (raise the memlock limit)'
    return None


def make_realtime(priority: int, *, lock_memory: bool = True) -> RealtimeReport:
    """
    Run the calling thread under SCHED_FIFO at ``priority`` (1-99) and lock memory.

    ``priority`` 0 does nothing. Never raises for a refusal: the report lists it.
    """
    priority = int(priority)
    if priority == 0:
        return RealtimeReport(0, False, False)
    if not 1 <= priority <= 99:
        raise ValueError(f'priority must be 0 (off) or 1-99, got {priority}')
    problems = []
    scheduled = False
    if hasattr(os, 'sched_setscheduler'):
        try:
            # pid 0: the calling thread (Linux schedules threads, not processes)
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            scheduled = os.sched_getscheduler(0) == os.SCHED_FIFO
        except (PermissionError, OSError) as exc:
            problems.append(
                f'SCHED_FIFO {priority}: {exc.strerror or exc} (needs root or an rtprio limit)'
            )
    else:
        problems.append('SCHED_FIFO: not supported on this system')
    locked = False
    if lock_memory:
        if os.name == 'posix':
            why = _mlockall()
            locked = why is None
            if why is not None:
                problems.append(why)
        else:
            problems.append('mlockall: not supported on this system')
    return RealtimeReport(priority, scheduled, locked, tuple(problems))


def restore_normal() -> None:
    """Return the calling thread to SCHED_OTHER (for tests and benches that asked for FIFO)."""
    if hasattr(os, 'sched_setscheduler'):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
