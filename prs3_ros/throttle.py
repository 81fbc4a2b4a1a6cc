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
Log lines at most once per interval per kind, decided before anything is formatted or logged.

rclpy's own ``throttle_duration_sec`` is decided after the logger has looked up its caller
(``inspect`` over the stack, a ``realpath`` per frame): 0.6-1 ms a call on the project's VM, the
same whether the line is printed or throttled. A flood of bad goals, one WARN each, stalled the
control loop for that long per goal. Here the decision is a dictionary lookup and a comparison;
the line that is printed says how many were held back since the last one. Standard library only.
"""

from __future__ import annotations

import time
from typing import Callable

__all__ = ['LogThrottle']


class LogThrottle:
    """
    Per kind of message, whether one is due now: at most one per ``interval_s``.

    :param interval_s: least time between two lines of one kind (s).
    :param clock: the time when none is given (s; default the monotonic clock, as rclpy's own
        throttle uses a steady clock).
    """

    def __init__(
        self, interval_s: float = 1.0, clock: Callable[[], float] = time.monotonic
    ) -> None:
        if not interval_s >= 0.0:
            raise ValueError(f'interval_s must be >= 0, got {interval_s!r}')
        self.interval_s = float(interval_s)
        self.clock = clock
        self._last: dict[str, float] = {}
        self._held: dict[str, int] = {}

    def due(self, kind: str, now_s: float | None = None) -> int | None:
        """
        Return None when a line of ``kind`` is not due at ``now_s`` (it is counted as held).

        When due, return how many lines of that kind were held back since the last one
        (0 for the first), and start the interval again. A clock that went back (sim time
        reset) makes the line due.
        """
        if now_s is None:
            now_s = self.clock()
        last = self._last.get(kind)
        if last is not None and 0.0 <= now_s - last < self.interval_s:
            self._held[kind] = self._held.get(kind, 0) + 1
            return None
        self._last[kind] = now_s
        return self._held.pop(kind, 0)

    def suffix(self, kind: str, now_s: float | None = None) -> str | None:
        """Like :meth:`due`, as the text to end the line with: '' or ' (N more since)'."""
        held = self.due(kind, now_s)
        if held is None:
            return None
        return f' ({held} more since)' if held else ''
