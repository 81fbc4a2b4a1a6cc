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
Goals between two control cycles: taken in at once, worked off by the cycle, never a backlog.

A subscription callback only puts what arrived here (constant time, no kinematics, no planning),
so no number of goals can stall the executor in front of the control timer. The cycle takes what
is there, oldest first, at most ``per_cycle`` of them: what a flood brings beyond that is thinned
from the oldest side (those goals are stale by the time the cycle could work them off: a goal
planned to rest supersedes the ones before it, and a stream's fit looks at its newest setpoints),
and counted; nothing is ever queued into a later cycle. Standard library only.

:class:`GoalBudget` bounds what taking goals in costs the loop: a cycle whose goal handling took
more than its share of a period (a tool-space plan, its joint limits checked, is some
milliseconds) leaves the goals of the next cycles in the inbox until that time is paid back, so
a flood of goals that each need a plan runs the loop at its rate, the goals thinned, instead of
stretching every cycle.
"""

from __future__ import annotations

from collections import deque
import math
from typing import Any

__all__ = ['GoalBudget', 'GoalInbox']


class GoalInbox:
    """
    A bounded buffer of goals as they arrived, taken by the control cycle.

    :param per_cycle: most goals one cycle takes; older ones are dropped, counted.
    :param capacity: most goals held between two cycles (the oldest are dropped beyond it).
    """

    __slots__ = ('_items', 'per_cycle', 'received', 'taken', 'dropped', 'last_dropped')

    def __init__(self, *, per_cycle: int = 16, capacity: int = 256) -> None:
        if not 1 <= per_cycle <= capacity:
            raise ValueError(f'need 1 <= per_cycle <= capacity, got {per_cycle}, {capacity}')
        self._items: deque = deque(maxlen=capacity)
        self.per_cycle = per_cycle
        self.received = 0  #: goals put in
        self.taken = 0  #: goals the cycles took
        self.dropped = 0  #: goals thinned out of a flood, never worked off
        self.last_dropped = 0  #: dropped at the last take

    def put(self, item: Any) -> None:
        """Hold ``item`` (the oldest held is dropped when the buffer is full)."""
        self.received += 1
        self._items.append(item)

    def __len__(self) -> int:
        return len(self._items)

    def take(self) -> list:
        """Return the goals since the last take, oldest first, the newest ``per_cycle`` only."""
        held = len(self._items)
        arrived = self.received - self.taken - self.dropped  # including any the buffer lost
        items = list(self._items)
        self._items.clear()
        if held > self.per_cycle:
            first = held - self.per_cycle
            items = items[first:]
        self.last_dropped = arrived - len(items)
        self.dropped += self.last_dropped
        self.taken += len(items)
        return items


class GoalBudget:
    """
    Which cycles take goals in, so that goal handling uses at most ``share`` of the loop's time.

    :param share: the fraction of the control periods goal handling may take, on average;
        ``None``: no budget (every cycle takes goals in: cycles driven at times of their own,
        not paced by the wall clock the cost is measured on).

    After a take that cost ``c`` control periods, the next ``ceil(c / share) - 1`` cycles take
    none (:meth:`ready` says so, counting them in :attr:`deferred`): a take within the share
    costs nothing, a costlier one is paid back before the next. Goals wait in the inbox
    meanwhile (the newest of a flood are taken then): a goal waits at most as long as the last
    take cost, over the share.
    """

    __slots__ = ('share', 'deferred', 'paybacks', '_wait')

    def __init__(self, share: float | None = 0.5) -> None:
        if share is not None and not 0.0 < share <= 1.0:
            raise ValueError(f'GoalBudget.share must be in (0, 1] or None, got {share!r}')
        self.share = None if share is None else float(share)
        self.deferred = 0  #: cycles that left their goals for a later one
        self.paybacks = 0  #: takes that cost more than the share
        self._wait = 0

    def ready(self, pending: bool = True) -> bool:
        """
        Tell whether this cycle takes goals in; call it once every cycle.

        ``pending``: goals are waiting (a cycle that says no to them counts as deferred).
        """
        if self._wait > 0:
            self._wait -= 1
            if pending:
                self.deferred += 1
            return False
        return True

    def spent(self, periods: float) -> int:
        """Book a take that cost ``periods`` control periods; return the cycles it defers."""
        if self.share is None or not periods > 0.0:
            return 0
        wait = max(0, math.ceil(periods / self.share) - 1)
        if wait:
            self.paybacks += 1
        self._wait = wait
        return wait
