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
Map a remote clock onto the local one from (source time, arrival time) pairs (stdlib only).

A stream stamped on another clock (a CNC's servo period count, a goal stamp from another host)
arrives late by a latency that is never negative and has a floor. This module estimates the
mapping ``stamp = offset + rate * source`` (both in seconds) as the *lower envelope* of the
pairs: the line under every arrival, touching the earliest ones, so a stamp is the earliest time
the sample could have arrived. It

* waits until the stream has *settled* (arrivals spread like the source times: a backlog
  delivered in a burst is not the latency floor) and anchors on the earliest arrival then;
* follows the drift of the two clocks slowly: the minimum of each block of ``block_s`` of
  source time goes into a window of ``window_blocks``; the line through the lowest minimum of
  each half of the window, lowered to touch the lowest of all, is the target (late blocks lie
  above it and do not tilt it); the mapping in use slews towards it, its rate off the fitted
  one by at most ``max_slew``, so stamps stay continuous and increasing;
* re-anchors, with a warning (a message and a counter), when the offset jumps: at once for an
  arrival earlier than its stamp by more than ``jump_tolerance_s`` (arrivals are never early;
  at the end of the next block the anchor steps down once to that block's earliest arrival),
  and after ``jump_confirm_blocks`` blocks that all arrived later than ``jump_tolerance_s`` at
  the source's pace (late blocks that arrive in a burst are a stalled reader catching up: only
  latency);
* resets when the source time goes back (the source restarted): stamps are arrival times
  until the stream has settled again.

Nothing here reads a clock: the caller passes both times, so any stream and any clock work.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math

__all__ = ['ClockSync', 'ClockSyncSettings', 'ClockUpdate', 'SettleDetector']


@dataclass(frozen=True)
class ClockSyncSettings:
    """
    Tuning of :class:`ClockSync` (seconds of the source clock unless said otherwise).

    :param block_s: source time per envelope block (one minimum each).
    :param window_blocks: blocks in the drift window (``block_s * window_blocks`` of history).
    :param min_fit_blocks: blocks needed before the drift is estimated (nominal rate before).
    :param nominal_rate: expected ratio of local to source seconds (1 for two clocks in seconds).
    :param max_drift: largest believable ``|rate / nominal_rate - 1|``; fits beyond it are clamped.
    :param max_slew: largest rate correction while slewing towards the envelope, as a
        fraction of the nominal rate (1e-3: 1 ms per second at a nominal rate of 1).
    :param jump_tolerance_s: an offset change this large is a jump, not drift or latency.
    :param jump_confirm_blocks: consecutive late blocks that confirm a jump to a later offset.
    :param settle_window_s: source time over which the arrival spread is judged.
    :param settle_ratio: settled when the arrivals of that window span at least this fraction
        of its source span (a backlog delivered at a thousand times the rate spans 0.001).
    """

    block_s: float = 0.25
    window_blocks: int = 40
    min_fit_blocks: int = 4
    nominal_rate: float = 1.0
    max_drift: float = 1e-3
    max_slew: float = 1e-3
    jump_tolerance_s: float = 0.02
    jump_confirm_blocks: int = 4
    settle_window_s: float = 0.1
    settle_ratio: float = 0.5

    def __post_init__(self) -> None:
        """Refuse settings the estimator cannot run on, naming the field."""
        positive = {
            'block_s': self.block_s,
            'nominal_rate': self.nominal_rate,
            'max_drift': self.max_drift,
            'max_slew': self.max_slew,
            'jump_tolerance_s': self.jump_tolerance_s,
            'settle_window_s': self.settle_window_s,
            'settle_ratio': self.settle_ratio,
        }
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(
                    f'ClockSyncSettings.{name} must be positive and finite: {value!r}'
                )
        for name in ('window_blocks', 'min_fit_blocks', 'jump_confirm_blocks'):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f'ClockSyncSettings.{name} must be an integer >= 1: {value!r}')
        if self.min_fit_blocks > self.window_blocks:
            raise ValueError(
                f'ClockSyncSettings.min_fit_blocks ({self.min_fit_blocks}) exceeds '
                f'window_blocks ({self.window_blocks})'
            )


@dataclass(frozen=True)
class ClockUpdate:
    """
    What :meth:`ClockSync.update` made of one pair.

    :param stamp_s: the sample's time on the local clock: the mapping's value once anchored,
        the arrival time before (``anchored`` says which).
    :param anchored: whether ``stamp_s`` comes from the mapping.
    :param latency_s: arrival minus stamp (0 before anchoring; negative: arrived early).
    :param event: ``None``, or a message for the caller to log: the anchoring, a re-anchoring,
        a reset for a source time that went back.
    :param warning: ``event`` is a warning (a re-anchoring or a reset), not information.
    """

    stamp_s: float
    anchored: bool
    latency_s: float
    event: str | None = None
    warning: bool = False


class SettleDetector:
    """
    Tell a stream that arrives at its own rate from a backlog delivered in a burst.

    Keeps the pairs of the last ``window_s`` of source time; the stream is settled when their
    arrivals span at least ``ratio`` times their source span (and the window is full).
    """

    def __init__(self, *, window_s: float, ratio: float) -> None:
        """Start empty: not settled."""
        self.window_s = float(window_s)
        self.ratio = float(ratio)
        self._pairs: deque[tuple[float, float]] = deque()

    def reset(self) -> None:
        """Forget every pair (after a discontinuity)."""
        self._pairs.clear()

    def floor(self, rate: float) -> float:
        """Return the least ``arrival - rate * source`` of the window's pairs."""
        return min(a - rate * c for c, a in self._pairs)

    def update(self, source_s: float, arrival_s: float) -> bool:
        """Add a pair; return whether the stream is settled."""
        pairs = self._pairs
        pairs.append((source_s, arrival_s))
        while len(pairs) > 2 and source_s - pairs[1][0] >= self.window_s:
            pairs.popleft()
        first_source, first_arrival = pairs[0]
        span = source_s - first_source
        if span < self.window_s:
            return False
        return arrival_s - first_arrival >= self.ratio * span


def envelope_slope(points) -> float | None:
    """
    Return the slope of the line below every ``(x, y)`` point that lies closest to them all.

    The lower envelope of a delay's minima: the line under all the points with the least sum of
    distances to them (the linear programme of clock-skew estimation, Moon et al. 1999), which
    is the edge of their lower convex hull above the points' mean ``x``. Late points (a
    congested block) lie above it and do not tilt it; it takes every point into account, not
    two (the lowest of each half of the window had swung by over 100 ppm with 2 ms of reader
    jitter). ``None`` with fewer than two distinct ``x``.
    """
    pts = sorted(points)
    hull: list = []
    for p in pts:
        while len(hull) >= 2:
            (x0, y0), (x1, y1) = hull[-2], hull[-1]
            # keep the turn convex from below: drop the middle point when it lies above
            if (x1 - x0) * (p[1] - y0) - (y1 - y0) * (p[0] - x0) <= 0.0:
                hull.pop()
            else:
                break
        if hull and hull[-1][0] == p[0]:
            continue  # the same x, higher (sorted): never on the lower hull
        hull.append(p)
    if len(hull) < 2:
        return None
    # the hull ends at the largest x, not below the mean (min(): should the sum round up)
    mean_x = min(sum(x for x, _ in pts) / len(pts), hull[-1][0])
    (x0, y0), (x1, y1) = next(e for e in zip(hull, hull[1:]) if e[1][0] >= mean_x)
    return (y1 - y0) / (x1 - x0)


class ClockSync:
    """
    Estimate ``stamp = offset + rate * source`` from (source, arrival) pairs, as a lower envelope.

    Feed every pair in arrival order to :meth:`update`. Counters and the current estimate are
    attributes: :attr:`anchored`, :attr:`rate`, :attr:`drift` (``rate / nominal_rate - 1``),
    :attr:`reanchors`, :attr:`early_arrivals` (arrived before their stamp, within tolerance),
    :attr:`last_warning`.
    """

    def __init__(self, settings: ClockSyncSettings | None = None) -> None:
        """Start unanchored."""
        self.settings = settings if settings is not None else ClockSyncSettings()
        s = self.settings
        self._settle = SettleDetector(window_s=s.settle_window_s, ratio=s.settle_ratio)
        self.anchored = False
        self.rate = s.nominal_rate  # the fitted rate (local seconds per source second)
        self._map_rate = s.nominal_rate  # the mapping's: the fitted rate plus the slew
        self._offset = 0.0  # stamp = _offset + _map_rate * (source - _ref)
        self._ref = 0.0
        self._minima: deque[tuple[float, float]] = deque(maxlen=s.window_blocks)
        self._block_start: float | None = None
        self._block_min: tuple[float, float] | None = None  # (source, arrival - rate0 * source)
        self._block_first: tuple[float, float] | None = None  # (source, arrival) of its first
        self._late_blocks: list[tuple[float, float]] = []
        self._last_source: float | None = None
        self._refine = False
        self.samples = 0
        self.reanchors = 0
        self.early_arrivals = 0
        self.source_backsteps = 0
        self.last_warning: str | None = None

    # ------------------------------------------------------------------ the mapping
    @property
    def drift(self) -> float:
        """Return the relative rate error of the source clock (dimensionless; 1e-6 = 1 ppm)."""
        return self.rate / self.settings.nominal_rate - 1.0

    def stamp(self, source_s: float) -> float:
        """Return the local time of a source time under the current mapping (anchored only)."""
        if not self.anchored:
            raise RuntimeError('ClockSync.stamp: not anchored yet (the stream has not settled)')
        return self._offset + self._map_rate * (source_s - self._ref)

    def offset_s(self, source_s: float) -> float:
        """Return ``stamp(source_s) - nominal_rate * source_s``: the clocks' offset there (s)."""
        return self.stamp(source_s) - self.settings.nominal_rate * source_s

    def _raw(self, source_s: float, arrival_s: float) -> float:
        """Arrival minus the nominal mapping: what the envelope is fitted to."""
        return arrival_s - self.settings.nominal_rate * source_s

    # ------------------------------------------------------------------ events
    def _anchor(self, source_s: float, arrival_s: float, *, refine: bool = False) -> None:
        self.anchored = True
        self._map_rate = self.rate
        self._ref = source_s
        self._offset = arrival_s
        self._minima.clear()
        self._late_blocks.clear()
        self._block_start = source_s
        self._block_min = (source_s, self._raw(source_s, arrival_s))
        self._block_first = (source_s, arrival_s)
        self._refine = refine

    def _reanchor(
        self, source_s: float, arrival_s: float, why: str, *, refine: bool = False
    ) -> str:
        before = self.stamp(source_s)
        self._anchor(source_s, arrival_s, refine=refine)
        self.reanchors += 1
        self.last_warning = (
            f'clock re-anchored ({why}): offset changed by {arrival_s - before:+.6f} s '
            f'at source time {source_s:.6f} s (re-anchor {self.reanchors})'
        )
        return self.last_warning

    def reset(self, why: str) -> str:
        """
        Drop the anchor: stamps are arrival times until the stream has settled again.

        For a discontinuity the caller knows of (the source restarted). Counts as a re-anchoring
        when it was anchored; returns the warning.
        """
        if self.anchored:
            self.reanchors += 1
        self.anchored = False
        self._settle.reset()
        self._minima.clear()
        self._late_blocks.clear()
        self._last_source = None
        self.last_warning = f'clock reset ({why}): stamps are arrival times until it settles'
        return self.last_warning

    # ------------------------------------------------------------------ per pair
    def update(self, source_s: float, arrival_s: float) -> ClockUpdate:
        """Add one (source, arrival) pair (seconds) and return its stamp."""
        source_s = float(source_s)
        arrival_s = float(arrival_s)
        if not (math.isfinite(source_s) and math.isfinite(arrival_s)):
            raise ValueError(f'ClockSync.update: non-finite time ({source_s!r}, {arrival_s!r})')
        self.samples += 1
        s = self.settings
        warning = None
        last = self._last_source
        if last is not None and source_s < last - s.jump_tolerance_s:
            self.source_backsteps += 1
            warning = self.reset(f'source time went back from {last:.6f} s to {source_s:.6f} s')
        self._last_source = source_s
        settled = self._settle.update(source_s, arrival_s)
        if not self.anchored:
            if not settled:
                return ClockUpdate(arrival_s, False, 0.0, warning, warning is not None)
            # on the earliest arrival of the settled window: the latency floor
            floor = self._settle.floor(s.nominal_rate) + s.nominal_rate * source_s
            self._anchor(source_s, floor)
            event = f'clock anchored at source time {source_s:.6f} s'
            return ClockUpdate(floor, True, arrival_s - floor, event)
        stamp = self.stamp(source_s)
        latency = arrival_s - stamp
        if latency < -s.jump_tolerance_s:
            warning = self._reanchor(source_s, arrival_s, 'arrival before its stamp', refine=True)
            return ClockUpdate(arrival_s, True, 0.0, warning, True)
        if latency < 0.0:
            self.early_arrivals += 1
        warning = self._envelope(source_s, arrival_s)
        if warning is not None:
            stamp = self.stamp(source_s)
            latency = arrival_s - stamp
        return ClockUpdate(stamp, True, latency, warning, warning is not None)

    def _envelope(self, source_s: float, arrival_s: float) -> str | None:
        """Keep the block minimum; at a block's end, follow the drift or confirm a jump."""
        s = self.settings
        raw = self._raw(source_s, arrival_s)
        if self._block_min is None or raw < self._block_min[1]:
            self._block_min = (source_s, raw)
        if self._block_first is None:
            self._block_first = (source_s, arrival_s)
        if source_s - self._block_start < s.block_s:
            return None
        block = self._block_min
        first_source, first_arrival = self._block_first
        spread = s.settle_ratio * s.nominal_rate * (source_s - first_source)
        paced = arrival_s - first_arrival >= spread  # not a burst (a reader catching up)
        self._block_start = source_s
        self._block_min = None
        self._block_first = None
        late = block[1] + s.nominal_rate * block[0] - self.stamp(block[0])
        if self._refine:
            # the first block after re-anchoring on one early arrival: if others came earlier,
            # that one was not on the floor; step down to the earliest once (stamps step back)
            self._refine = False
            if late < 0.0:
                self._offset = self.stamp(source_s) + late
                self._ref = source_s
                late = 0.0
        if late > s.jump_tolerance_s:
            # a late burst is a stalled reader catching up: only paced late blocks are a jump
            if not paced:
                return None
            self._late_blocks.append(block)
            if len(self._late_blocks) >= s.jump_confirm_blocks:
                first = min(self._late_blocks, key=lambda b: b[1])
                floor = first[1] + s.nominal_rate * source_s
                return self._reanchor(source_s, floor, 'arrivals later for a while')
            return None
        self._late_blocks.clear()
        self._minima.append(block)
        self._follow(source_s)
        return None

    def _follow(self, source_s: float) -> None:
        """Slew the mapping towards the lower envelope of the window's block minima."""
        s = self.settings
        minima = self._minima
        n = len(minima)
        rate = self.rate
        if n >= s.min_fit_blocks:
            slope = envelope_slope(minima)
            if slope is not None:
                slope = max(-s.max_drift, min(s.max_drift, slope / s.nominal_rate))
                rate = s.nominal_rate * (1.0 + slope)
        # the envelope line through the minima with that rate, lowered to touch the lowest
        level = min(m + s.nominal_rate * c - rate * c for c, m in minima)
        target = level + rate * source_s
        now = self.stamp(source_s)
        # continuous slew: over the next block (block_s source seconds, nominal_rate times that
        # in local ones) the mapping runs faster or slower by at most max_slew of its rate, so
        # stamps never step, and closes the gap by the block's end, no further
        slew = max(-s.max_slew, min(s.max_slew, (target - now) / (s.block_s * s.nominal_rate)))
        self.rate = rate
        self._map_rate = rate + slew * s.nominal_rate
        self._ref = source_s
        self._offset = now
