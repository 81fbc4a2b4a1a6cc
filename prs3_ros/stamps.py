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
Goal stamps on the node's clock: the time each goal belongs to, or its arrival where that fails.

A stream is followed by its stamps (:mod:`prs3_ros.tracking`), so a stamp the node cannot use must
not reach the tracker: one that is zero (unset), not later than the previous goal's, or further
than ``stamp_tolerance_s`` from the goal's arrival is replaced by the arrival time (kept later
than the previous goal's), counted, and reported. Times are seconds on the node's clock (ROS
time, or sim time) since an origin the caller chooses. Standard library only.
"""

from __future__ import annotations

__all__ = ['GoalStamps']


class GoalStamps:
    """
    Turns goal stamps into the times the controller is given.

    :param tolerance_s: a stamp further than this from its arrival time is not used (s).
    """

    def __init__(self, *, tolerance_s: float) -> None:
        self.tolerance_s = float(tolerance_s)
        self.fallbacks = 0
        #: ``(what was wrong, arrival time)`` of the latest stamp not used, None before one
        self.last_problem: tuple[str, float] | None = None
        self._last: float | None = None

    def time_of(self, stamp_s: float | None, arrival_s: float) -> tuple[float, str | None]:
        """
        Return ``(time for the controller, what was wrong with the stamp or None)``.

        ``stamp_s``: the goal's stamp on the node's clock, None for a zero (unset) stamp;
        ``arrival_s``: when it arrived, on the same clock.
        """
        last = self._last
        problem = None
        if stamp_s is None:
            problem = 'zero'
        elif last is not None and stamp_s <= last:
            problem = f'not later than the previous goal ({stamp_s - last:+.6f} s)'
        elif abs(stamp_s - arrival_s) > self.tolerance_s:
            problem = f'{stamp_s - arrival_s:+.3f} s from its arrival'
        t = stamp_s
        if problem is not None:
            self.fallbacks += 1
            self.last_problem = (problem, arrival_s)
            t = arrival_s if last is None else max(arrival_s, last + 1e-6)
        self._last = t
        return t, problem
