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
Goal stamps on the node's clock: the time each goal belongs to, learned where a clock differs.

A stream is followed by its stamps (:mod:`prs3_ros.tracking`), so the tracker must get times on
the node's clock that are as consistent as the stream's own:

* A stamp within ``stamp_tolerance_s`` of its arrival, later than the previous goal's, is used
  as it is: the node and the CNC share a clock (one host, or synchronised hosts).
* A stream whose stamps lie further off (a CNC on another host without time sync, a sample
  clock that drifts from the node's) is on *another clock*: its offset and drift against the
  node's are learned from the stamps and arrival times (:class:`~prs3_ros.clock_sync.ClockSync`,
  the lower envelope of arrival minus stamp: arrivals are late, never early) and its stamps are
  mapped through them. Until the estimate has settled its goals take their arrival times.
  Replacing every such stamp by its arrival time, as the node once did, turned a consistent
  stream into arrival-time jitter (and one replaced stamp made the next look "not later").
* A stamp that is zero (unset) or not later than the previous goal's stamp has no consistent
  clock: its goal takes its arrival time (kept later than the previous goal's time), counted.

Times are seconds on the node's clock since an origin the caller chooses. No ROS.
"""

from __future__ import annotations

from .clock_sync import ClockSync, ClockSyncSettings

__all__ = ['GoalStamps']

#: Clock estimation for goal streams: 0.1 s blocks (a minimum of arrival minus stamp each), 4 s
#: of them for the drift; an offset change of 20 ms is a jump (a new clock, a paused source).
GOAL_CLOCK = ClockSyncSettings(block_s=0.1, window_blocks=40, min_fit_blocks=4)


class GoalStamps:
    """
    Turns goal stamps into the times the controller is given.

    :param tolerance_s: a stamp further than this from its arrival is on another clock (s).
    """

    def __init__(self, *, tolerance_s: float) -> None:
        self.tolerance_s = float(tolerance_s)
        self.fallbacks = 0  #: goals given their arrival time
        self.corrected = 0  #: goals whose stamp was mapped from another clock
        #: ``(what was wrong, arrival time)`` of the latest stamp not used as it is
        self.last_problem: tuple[str, float] | None = None
        self._clock = ClockSync(GOAL_CLOCK)
        self.foreign = False  #: the stream's stamps are on another clock
        self._last_stamp: float | None = None
        self._last: float | None = None

    @property
    def offset_s(self) -> float | None:
        """Return the learned offset of another clock (node time minus stamp, s), or None."""
        if not (self.foreign and self._clock.anchored) or self._last_stamp is None:
            return None
        return self._clock.offset_s(self._last_stamp)

    @property
    def drift_ppm(self) -> float | None:
        """Return the learned drift of another clock against the node's (ppm), or None."""
        if not (self.foreign and self._clock.anchored):
            return None
        return self._clock.drift * 1e6

    def _later(self, t: float) -> float:
        last = self._last
        return t if last is None or t > last else last + 1e-6

    def time_of(self, stamp_s: float | None, arrival_s: float) -> tuple[float, str | None]:
        """
        Return ``(time for the controller, what was wrong with the stamp or None)``.

        ``stamp_s``: the goal's stamp on the node's clock's scale, None for a zero (unset) stamp;
        ``arrival_s``: when it arrived, on the node's clock.
        """
        problem = None
        if stamp_s is None:
            problem = 'zero: arrival time used'
        elif self._last_stamp is not None and stamp_s <= self._last_stamp:
            problem = (
                f'not later than the previous goal ({stamp_s - self._last_stamp:+.6f} s): '
                'arrival time used'
            )
        if problem is not None:
            self.fallbacks += 1
            self.last_problem = (problem, arrival_s)
            t = self._later(arrival_s)
            self._last = t
            return t, problem
        self._last_stamp = stamp_s
        if not self.foreign:
            if abs(stamp_s - arrival_s) <= self.tolerance_s:  # one clock: the stamp as it is
                t = self._later(stamp_s)
                self._last = t
                return t, None
            self.foreign = True
            self._clock.reset('a new clock')
        update = self._clock.update(stamp_s, arrival_s)
        if update.anchored and abs(update.stamp_s - stamp_s) < 0.5 * self.tolerance_s:
            self.foreign = False  # the clocks agree again: stamps as they are from now on
            t = self._later(stamp_s)
        elif update.anchored:
            self.corrected += 1
            t = self._later(update.stamp_s)
            if self.corrected == 1 or update.warning:
                problem = (
                    f'{stamp_s - arrival_s:+.3f} s from its arrival: another clock, its offset '
                    'learned'
                )
        else:
            self.fallbacks += 1
            problem = f'{stamp_s - arrival_s:+.3f} s from its arrival: arrival time used'
            t = self._later(arrival_s)
        if problem is not None:
            self.last_problem = (problem, arrival_s)
        self._last = t
        return t, problem
