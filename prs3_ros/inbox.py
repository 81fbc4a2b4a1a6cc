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
"""

from __future__ import annotations

from collections import deque
from typing import Any

__all__ = ['GoalInbox']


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
