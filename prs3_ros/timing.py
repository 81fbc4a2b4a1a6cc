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
Timing statistics a control loop can afford: O(1) per sample, percentiles only when asked.

:class:`RingStats` keeps the last ``size`` samples in a preallocated numpy array. Adding one is an
index store (no allocation, no deque); :meth:`RingStats.summary` takes the percentiles with
``np.partition`` (linear time) instead of sorting, and runs where it cannot delay a cycle (after
the cycle's publishes). ROS-free.
"""

from __future__ import annotations

import numpy as np

__all__ = ['RingStats']


class RingStats:
    """
    The last ``size`` samples of one quantity (seconds), with percentiles on demand.

    :param size: how many samples are kept (the oldest is overwritten).
    """

    __slots__ = ('_data', '_next', '_count', 'size')

    def __init__(self, size: int = 2000) -> None:
        if size < 1:
            raise ValueError(f'size must be >= 1, got {size}')
        self.size = int(size)
        self._data = np.zeros(self.size)
        self._next = 0
        self._count = 0

    def add(self, value: float) -> None:
        """Store one sample (overwrites the oldest when full)."""
        i = self._next
        self._data[i] = value
        i += 1
        self._next = 0 if i == self.size else i
        if self._count < self.size:
            self._count += 1

    def clear(self) -> None:
        """Forget every sample."""
        self._next = 0
        self._count = 0

    def __len__(self) -> int:
        return self._count

    def count_above(self, threshold: float) -> int:
        """Return how many kept samples exceed ``threshold``."""
        return int(np.count_nonzero(self._data[: self._count] > threshold))

    def values(self) -> np.ndarray:
        """Return a copy of the kept samples, oldest first."""
        n, i = self._count, self._next
        if n < self.size:
            return self._data[:n].copy()
        return np.concatenate((self._data[i:], self._data[:i]))

    def summary(self) -> dict[str, float]:
        """
        Return ``{'p50': .., 'p99': .., 'max': ..}`` of the kept samples (empty when none).

        Percentile ``p`` is the sample of rank ``floor(p / 100 * (n - 1))`` (the lower of the two
        around it, no interpolation), found by one partition; the maximum is the largest of the
        samples the partition put above the p99.
        """
        n = self._count
        if n == 0:
            return {}
        k50, k99 = (n - 1) // 2, (99 * (n - 1)) // 100
        part = np.partition(self._data[:n], (k50, k99))
        return {'p50': float(part[k50]), 'p99': float(part[k99]), 'max': float(part[k99:].max())}
