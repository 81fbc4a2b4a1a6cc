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
Read LinuxCNC's servo-period setpoints from halsampler lines into stamped SI goals (no ROS).

The sim machine in ``linuxcnc/`` samples the five joints' commands every servo period
(``linuxcnc/prs3_sampler.hal``) and ``halsampler -t`` prints one line per sample::

    <index> <X> <Y> <Z> <A> <B> <overruns>      (mm and degrees; -t adds the index)

This module turns such lines into setpoints the node takes, each with a stamp on the reader's
clock:

* :func:`parse_line` / :class:`LineParser`: one line to a :class:`HalSample`; a malformed line is
  a :class:`LinuxCncLineError` naming the line (``parse_line``) or a counted skip
  (``LineParser``), never a crash. halsampler's own ``overrun`` marker lines are counted.
* :class:`AxisMapping`: which column is which axis, the units (mm or inch, degrees), and the
  CNC's Z origin: ``head`` mode gives :class:`HeadSetpoint` (psi, theta, z), ``head_xy`` mode
  :class:`TipSetpoint` (the tool tip x, y, z in the machine frame and psi, theta).
* :class:`SampleStream`: the whole reader: parsing, lost samples (index gaps, and the sampler's
  overrun count: a sample the full FIFO refused gets no index, so only that column shows it),
  the backlog (the FIFO's content at attach, delivered in one burst), and the sample clock:
  ``stamp = anchor + cycle * period`` with the period and the anchor learned by
  :class:`prs3_ros.clock_sync.ClockSync` from the arrival times, once the backlog is drained.

Conventions: A (about X) is psi, B (about Y) is theta, as the node's ``T = Ry(theta) Rx(psi)``;
the tool axis is ``(sin theta cos psi, -sin psi, cos theta cos psi)``. Angles in radians, lengths
in metres, times in seconds. Nothing here reads a clock: arrival times are the caller's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import shutil
import subprocess
from typing import NamedTuple, Sequence

from .clock_sync import ClockSync, ClockSyncSettings, ClockUpdate, SettleDetector
from .kinematics import Mechanism

__all__ = [
    'AxisMapping',
    'HalSample',
    'HeadSetpoint',
    'INCH_M',
    'LineParser',
    'LinuxCncLineError',
    'MM_M',
    'SampleFormat',
    'SampleStream',
    'StreamSample',
    'SampleStreamSettings',
    'StreamStats',
    'TipSetpoint',
    'eoffset_counts',
    'home_tip_z_m',
    'parse_line',
]

MM_M = 1e-3
"""One millimetre in metres."""
INCH_M = 0.0254
"""One inch in metres."""
DEG_RAD = math.pi / 180.0
"""One degree in radians."""


class LinuxCncLineError(ValueError):
    """A halsampler line that is not a sample; the message names the line number and why."""

    def __init__(self, message: str, *, line_number: int | None, text: str) -> None:
        """Keep the line number and text for the caller."""
        where = f'line {line_number}: ' if line_number is not None else ''
        super().__init__(f'{where}{message}')
        self.line_number = line_number
        self.text = text


# ---------------------------------------------------------------------- one line
@dataclass(frozen=True)
class SampleFormat:
    """
    The layout of a halsampler line.

    :param indexed: the line starts with the sample index (``halsampler -t``).
    :param values: number of value columns (the sampled pins, ``cfg`` of ``loadrt sampler``).
    :param overruns_column: value column holding the sampler's overrun count (netted from
        ``sampler.N.overruns``), or ``None`` when the machine does not sample it. The default
        is the sim machine's: five axes, then the count.
    """

    indexed: bool = True
    values: int = 6
    overruns_column: int | None = 5

    def __post_init__(self) -> None:
        """Refuse a layout that cannot be read."""
        if self.values < 1:
            raise ValueError(f'SampleFormat.values must be >= 1, got {self.values}')
        if self.overruns_column is not None and not 0 <= self.overruns_column < self.values:
            raise ValueError(
                f'SampleFormat.overruns_column {self.overruns_column} is not one of the '
                f'{self.values} value columns'
            )

    @property
    def tokens(self) -> int:
        """Return the number of whitespace-separated fields a sample line has."""
        return self.values + (1 if self.indexed else 0)


class HalSample(NamedTuple):
    """One parsed halsampler line: its index (``None`` without ``-t``), values, overrun count."""

    index: int | None
    values: tuple[float, ...]
    overruns: int | None


def parse_line(
    text: str, fmt: SampleFormat | None = None, *, line_number: int | None = None
) -> HalSample:
    """
    Parse one halsampler line into a :class:`HalSample`.

    Raises :class:`LinuxCncLineError` (``line 1234: 4 values, expected 6``) for a blank, short,
    long or non-numeric line, a fractional index or one beyond 32 bits, a non-finite value, a
    character halsampler does not print (non-ASCII, ``_``), and for halsampler's ``overrun``
    marker (its ``message`` says so; :class:`LineParser` counts it). The index is halsampler's
    unsigned 32-bit counter, which it prints signed: read modulo ``2**32``.
    """
    fmt = fmt if fmt is not None else SampleFormat()
    fields = text.split()
    if not fields:
        raise LinuxCncLineError('empty line', line_number=line_number, text=text)
    if fields[0] == 'overrun' and len(fields) == 1:
        raise LinuxCncLineError(
            'halsampler overrun marker (samples were lost)', line_number=line_number, text=text
        )
    if len(fields) != fmt.tokens:
        got = len(fields) - (1 if fmt.indexed else 0)
        raise LinuxCncLineError(
            f'{got} values, expected {fmt.values}', line_number=line_number, text=text
        )
    if not text.isascii() or '_' in text:
        # float() and int() read other digits and '1_000' too: halsampler prints none of them
        raise LinuxCncLineError(
            'characters halsampler does not print', line_number=line_number, text=text
        )
    index = None
    if fmt.indexed:
        head = fields[0]
        digits = head[1:] if head.startswith('-') else head
        if not digits.isdigit() or len(digits) > 10 or not -(2**31) <= int(head) < 2**32:
            raise LinuxCncLineError(
                f'index {head!r} is not a 32-bit integer', line_number=line_number, text=text
            )
        # halsampler prints its unsigned sample counter with %d: past 2**31 samples (24.9 days
        # at 1 kHz) it reads negative; as the counter it is, modulo 2**32
        index = int(head) % 2**32
        fields = fields[1:]
    try:
        values = tuple(float(v) for v in fields)
    except ValueError:
        raise LinuxCncLineError(
            f'non-numeric value in {fields!r}', line_number=line_number, text=text
        ) from None
    if not all(math.isfinite(v) for v in values):
        raise LinuxCncLineError(
            f'non-finite value in {fields!r}', line_number=line_number, text=text
        )
    overruns = None
    if fmt.overruns_column is not None:
        count = values[fmt.overruns_column]
        if count < 0 or count != int(count):
            raise LinuxCncLineError(
                f'overrun count {fields[fmt.overruns_column]!r} is not a non-negative integer',
                line_number=line_number,
                text=text,
            )
        overruns = int(count)
    return HalSample(index, values, overruns)


class LineParser:
    """
    Parse a stream of halsampler lines, counting what is not a sample instead of raising.

    :meth:`feed` returns a :class:`HalSample` or ``None``; :attr:`garbled` counts malformed
    lines, :attr:`overrun_markers` halsampler's ``overrun`` lines, :attr:`last_error` holds the
    last refusal's message.
    """

    def __init__(self, fmt: SampleFormat | None = None) -> None:
        """Start with zero counts; line numbers count from 1."""
        self.format = fmt if fmt is not None else SampleFormat()
        self.lines = 0
        self.samples = 0
        self.garbled = 0
        self.blank = 0
        self.overrun_markers = 0
        self.last_error: str | None = None

    def feed(self, text: str) -> HalSample | None:
        """Parse one line; return ``None`` (and count it) for anything but a sample."""
        self.lines += 1
        if not text.strip():
            self.blank += 1
            return None
        try:
            sample = parse_line(text, self.format, line_number=self.lines)
        except LinuxCncLineError as exc:
            if text.split() == ['overrun']:
                self.overrun_markers += 1
            else:
                self.garbled += 1
            self.last_error = str(exc)
            return None
        self.samples += 1
        return sample


# ---------------------------------------------------------------------- axes and units
class HeadSetpoint(NamedTuple):
    """A head goal (``axes: head``): tilts psi, theta (rad) and the platform height z (m)."""

    psi: float
    theta: float
    z: float


class TipSetpoint(NamedTuple):
    """A tool-tip goal (``axes: head_xy``): tip x, y, z in the machine frame (m), tilts (rad)."""

    x: float
    y: float
    z: float
    psi: float
    theta: float


def home_tip_z_m(
    mechanism: Mechanism,
    *,
    tool_offset_m: Sequence[float],
    base_offset_m: Sequence[float] = (0.0, 0.0, 0.0),
) -> float:
    """
    Return the tool tip's height in the machine frame with the head at home (m).

    At zero tilt the platform frame is the base frame turned about Z only (by the parasitic phi,
    if any), so the tip lies ``tool_offset_m[2]`` below or above the platform centre, which is at
    ``home_z`` above the base origin; the base origin is ``base_offset_m`` in the machine frame.
    """
    return float(base_offset_m[2]) + mechanism.home_z + float(tool_offset_m[2])


@dataclass(frozen=True)
class AxisMapping:
    """
    How a CNC's sampled axes become the node's goal (SI units).

    :param mode: ``'head'`` (A, B, Z → psi, theta, height) or ``'head_xy'`` (X, Y, Z → the tool
        tip in the machine frame, A, B → the tool axis).
    :param columns: value column of each axis, keys ``x y z a b`` (``x``, ``y`` unused in
        ``head`` mode). Default: the sim machine's order ``X Y Z A B``.
    :param linear_unit_m: the CNC's linear machine unit in metres (:data:`MM_M` or
        :data:`INCH_M`; LinuxCNC's ``[TRAJ]LINEAR_UNITS``).
    :param angular_unit_rad: the CNC's angular unit in radians (degrees: ``pi / 180``).
    :param z_origin_m: the height that CNC Z = 0 stands for: in ``head`` mode the platform height
        (the head's home height by :meth:`for_head`), in ``head_xy`` the tip's height in the
        machine frame (the tip at home by :meth:`for_head_xy`).
    :param xy_origin_m: in ``head_xy``, the machine-frame x, y of CNC X = Y = 0.
    :param signs: per axis ``x y z a b``, +1 or -1 (a CNC whose axis turns the other way).
    """

    mode: str = 'head'
    columns: tuple[tuple[str, int], ...] = (('x', 0), ('y', 1), ('z', 2), ('a', 3), ('b', 4))
    linear_unit_m: float = MM_M
    angular_unit_rad: float = DEG_RAD
    z_origin_m: float = 0.0
    xy_origin_m: tuple[float, float] = (0.0, 0.0)
    signs: tuple[tuple[str, float], ...] = field(
        default=(('x', 1.0), ('y', 1.0), ('z', 1.0), ('a', 1.0), ('b', 1.0))
    )

    def __post_init__(self) -> None:
        """Normalise ``columns`` and ``signs`` (a mapping works too) and check every field."""
        if self.mode not in ('head', 'head_xy'):
            raise ValueError(f"AxisMapping.mode must be 'head' or 'head_xy', got {self.mode!r}")
        columns = dict(self.columns)
        needed = ('z', 'a', 'b') if self.mode == 'head' else ('x', 'y', 'z', 'a', 'b')
        missing = [k for k in needed if k not in columns]
        if missing:
            raise ValueError(f'AxisMapping.columns lacks {missing} for mode {self.mode!r}')
        if any(not isinstance(c, int) or c < 0 for c in columns.values()):
            raise ValueError(f'AxisMapping.columns must be non-negative integers: {columns}')
        unknown = sorted(set(dict(self.signs)) - set('xyzab'))
        if unknown:
            raise ValueError(f'AxisMapping.signs: unknown axes {unknown} (keys x y z a b)')
        signs = {**dict.fromkeys('xyzab', 1.0), **dict(self.signs)}
        if any(s not in (1.0, -1.0) for s in signs.values()):
            raise ValueError(f'AxisMapping.signs must be +1 or -1: {signs}')
        for name in ('linear_unit_m', 'angular_unit_rad'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'AxisMapping.{name} must be positive and finite: {value!r}')
        origin = tuple(float(v) for v in self.xy_origin_m)
        if len(origin) != 2 or not all(math.isfinite(v) for v in (*origin, self.z_origin_m)):
            raise ValueError('AxisMapping: z_origin_m and xy_origin_m must be finite')
        object.__setattr__(self, 'columns', tuple(sorted(columns.items())))
        object.__setattr__(self, 'signs', tuple(sorted(signs.items())))
        # per-sample lookups, not fields
        object.__setattr__(self, '_column', columns)
        object.__setattr__(self, '_sign', signs)
        object.__setattr__(self, 'xy_origin_m', origin)
        object.__setattr__(self, 'z_origin_m', float(self.z_origin_m))

    @classmethod
    def for_head(
        cls, mechanism: Mechanism, *, linear_unit_m: float = MM_M, **kwargs
    ) -> AxisMapping:
        """Return the ``head`` mapping with CNC Z = 0 at the head's home height."""
        return cls(mode='head', linear_unit_m=linear_unit_m, z_origin_m=mechanism.home_z, **kwargs)

    @classmethod
    def for_head_xy(
        cls,
        mechanism: Mechanism,
        *,
        tool_offset_m: Sequence[float],
        base_offset_m: Sequence[float] = (0.0, 0.0, 0.0),
        linear_unit_m: float = MM_M,
        **kwargs,
    ) -> AxisMapping:
        """Return the ``head_xy`` mapping with CNC Z = 0 at the tip's height with the head home."""
        z0 = home_tip_z_m(mechanism, tool_offset_m=tool_offset_m, base_offset_m=base_offset_m)
        return cls(mode='head_xy', linear_unit_m=linear_unit_m, z_origin_m=z0, **kwargs)

    def _get(self, values: Sequence[float], axis: str) -> float:
        column = self._column[axis]
        if column >= len(values):
            raise ValueError(
                f'AxisMapping: axis {axis} is column {column}, the sample has {len(values)}'
            )
        return self._sign[axis] * float(values[column])

    def head(self, values: Sequence[float]) -> HeadSetpoint:
        """Return the head goal of one sample's values (``head`` mode's meaning of A, B, Z)."""
        return HeadSetpoint(
            psi=self._get(values, 'a') * self.angular_unit_rad,
            theta=self._get(values, 'b') * self.angular_unit_rad,
            z=self.z_origin_m + self._get(values, 'z') * self.linear_unit_m,
        )

    def tip(self, values: Sequence[float]) -> TipSetpoint:
        """Return the tool-tip goal of one sample's values (``head_xy`` mode's meaning)."""
        ox, oy = self.xy_origin_m
        return TipSetpoint(
            x=ox + self._get(values, 'x') * self.linear_unit_m,
            y=oy + self._get(values, 'y') * self.linear_unit_m,
            z=self.z_origin_m + self._get(values, 'z') * self.linear_unit_m,
            psi=self._get(values, 'a') * self.angular_unit_rad,
            theta=self._get(values, 'b') * self.angular_unit_rad,
        )

    def convert(self, values: Sequence[float]) -> HeadSetpoint | TipSetpoint:
        """Return the goal of this mapping's mode."""
        return self.head(values) if self.mode == 'head' else self.tip(values)


def eoffset_counts(offset_m: float, *, count_m: float, linear_unit_m: float = MM_M) -> int:
    """
    Return the ``axis.L.eoffset-counts`` value that requests ``offset_m`` (m) from LinuxCNC.

    LinuxCNC multiplies counts by ``axis.L.eoffset-scale`` (machine units per count): with a
    scale of ``count_m / linear_unit_m`` a count is ``count_m`` metres (1e-7: 0.1 um).
    """
    if not (math.isfinite(offset_m) and count_m > 0.0):
        raise ValueError(f'eoffset_counts: offset {offset_m!r} m, count {count_m!r} m')
    counts = round(offset_m / count_m)
    if abs(counts) > 2**31 - 1:
        raise ValueError(f'eoffset_counts: {offset_m} m is beyond s32 counts of {count_m} m')
    return int(counts)


# ---------------------------------------------------------------------- the stream
#: An index at most this far behind the last one is a line repeated or out of order (dropped);
#: further back, or back to 0, LinuxCNC restarted (a new sampler counts from 0).
RESTART_BACKSTEP = 1000


@dataclass(frozen=True)
class SampleStreamSettings:
    """
    Settings of :class:`SampleStream`.

    :param period_s: the servo thread's nominal period (``[EMCMOT]SERVO_PERIOD``, ns, / 1e9).
    :param line_format: the line layout.
    :param mapping: axes and units.
    :param clock: the clock estimator's tuning (its ``nominal_rate`` stays 1: source time is
        ``cycle * period_s``).
    :param backlog_window_s: source time over which arrival spacing is judged for the backlog.
    :param backlog_ratio: the backlog is drained when arrivals over that window span at least
        this fraction of its source span (halsampler's backlog arrives at ~1e6 lines/s, then
        ~10 lines every 10 ms).
    """

    period_s: float = 1e-3
    line_format: SampleFormat = field(default_factory=SampleFormat)
    mapping: AxisMapping = field(default_factory=AxisMapping)
    clock: ClockSyncSettings = field(default_factory=ClockSyncSettings)
    backlog_window_s: float = 0.1
    backlog_ratio: float = 0.5

    def __post_init__(self) -> None:
        """Refuse a period or backlog test that cannot work."""
        if not (math.isfinite(self.period_s) and self.period_s > 0.0):
            raise ValueError(f'SampleStreamSettings.period_s must be positive: {self.period_s!r}')
        if not (self.backlog_window_s > 0.0 and 0.0 < self.backlog_ratio <= 1.0):
            raise ValueError(
                'SampleStreamSettings: backlog_window_s must be > 0 and backlog_ratio in (0, 1]'
            )
        fmt, mapping = self.line_format, self.mapping
        used = ('z', 'a', 'b') if mapping.mode == 'head' else ('x', 'y', 'z', 'a', 'b')
        for axis in used:
            column = mapping._column[axis]
            if column >= fmt.values or column == fmt.overruns_column:
                raise ValueError(
                    f'SampleStreamSettings: axis {axis} in column {column}, which the line '
                    f'format ({fmt.values} values, overruns in {fmt.overruns_column}) has no '
                    'setpoint in'
                )


class StreamSample(NamedTuple):
    """
    One sample of the stream, mapped and stamped.

    :param index: halsampler's index (``None`` without ``-t``).
    :param cycle: the servo cycle: index plus the samples lost before it (the time base).
    :param stamp_s: the node-clock time of the sample (arrival time while not ``anchored``).
    :param anchored: whether ``stamp_s`` comes from the sample clock.
    :param backlog: the sample arrived in the backlog burst.
    :param setpoint: the goal in SI units (:class:`HeadSetpoint` or :class:`TipSetpoint`).
    :param values: the raw values (CNC units).
    :param event: a message for the caller to log (lost samples, a re-anchoring, a restart).
    """

    index: int | None
    cycle: int
    stamp_s: float
    anchored: bool
    backlog: bool
    setpoint: HeadSetpoint | TipSetpoint
    values: tuple[float, ...]
    event: str | None


class StreamStats(NamedTuple):
    """Counters of a :class:`SampleStream` (for ``/diagnostics``)."""

    lines: int
    samples: int
    garbled: int
    overrun_markers: int
    lost_index_gaps: int
    lost_overruns: int
    restarts: int
    backlog_lines: int
    backlog_drained: bool
    anchored: bool
    period_s: float
    drift_ppm: float
    reanchors: int
    latency_s: float
    last_warning: str | None
    out_of_order: int = 0


class SampleStream:
    """
    Turn halsampler lines and their arrival times into mapped, stamped setpoints.

    ``feed(line, arrival_s)`` returns a :class:`StreamSample`, or ``None`` for a line that is not
    a sample (counted). Lost samples: an index that skips (``lost_index_gaps``) and a rise of the
    overrun column (``lost_overruns``); both advance :attr:`StreamSample.cycle`, so stamps stay
    on the servo clock across a loss. An index that goes back further than
    :data:`RESTART_BACKSTEP` is a restart of LinuxCNC: the clock re-anchors and ``restarts``
    counts it; one that goes back less (a line repeated) is dropped and counted in
    ``out_of_order``. Warnings are queued for :meth:`pop_warnings`.
    """

    def __init__(self, settings: SampleStreamSettings | None = None) -> None:
        """Start with nothing read."""
        self.settings = settings if settings is not None else SampleStreamSettings()
        s = self.settings
        self.parser = LineParser(s.line_format)
        self.clock = ClockSync(s.clock)
        self._backlog = SettleDetector(window_s=s.backlog_window_s, ratio=s.backlog_ratio)
        self.backlog_drained = False
        self.backlog_lines = 0
        self.lost_index_gaps = 0
        self.lost_overruns = 0
        self.restarts = 0
        self.out_of_order = 0
        self._last_index: int | None = None
        self._index_base = 0  # 2**32 per wrap of halsampler's counter
        self._last_overruns: int | None = None
        self._unindexed = -1
        self._latency_s = 0.0
        self._run_backlog = 0  # this run's backlog lines (since the start or a restart)
        self._warnings: list[str] = []
        self._last_warning: str | None = None

    def pop_warnings(self) -> list[str]:
        """Return and clear the queued warnings (lost samples, re-anchoring, restarts)."""
        out, self._warnings = self._warnings, []
        return out

    def _warn(self, message: str) -> str:
        self._warnings.append(message)
        self._last_warning = message
        return message

    def _cycle(self, sample: HalSample) -> tuple[int, list[str]] | None:
        """Return the servo cycle of a sample; count losses and restarts (None: out of order)."""
        events = []
        index = sample.index
        if index is None:  # no -t: count the lines
            self._unindexed += 1
            index = self._unindexed
        else:
            index += self._index_base
        last = self._last_index
        if last is not None and index <= last and last - index > 2**31:
            # halsampler's 32-bit counter wrapped (after 49.7 days at 1 kHz): it goes on
            self._index_base += 2**32
            index += 2**32
        if last is not None and last - RESTART_BACKSTEP < index <= last and sample.index != 0:
            # a line repeated or a little out of order, not a restart (a new sampler starts its
            # count at 0): dropped, counted
            self.out_of_order += 1
            return None
        if last is not None and index <= last:
            # a new LinuxCNC (or sampler): a new servo clock, a new FIFO and its backlog
            self.restarts += 1
            self._last_overruns = None
            self._index_base = 0
            index = sample.index  # the new count (only an indexed line goes back: no base now)
            self.backlog_drained = False
            self._run_backlog = 0
            self._backlog.reset()
            events.append(
                self._warn(f'sample index went back from {last} to {index}: LinuxCNC restarted?')
            )
            events.append(self._warn(self.clock.reset('the sample index went back')))
        elif last is not None and index > last + 1:
            lost = index - last - 1
            self.lost_index_gaps += lost
            events.append(self._warn(f'{lost} samples lost: index {last} -> {index}'))
        self._last_index = index
        over = sample.overruns
        if over is not None:
            previous = self._last_overruns
            if previous is not None and over > previous:
                self.lost_overruns += over - previous
                events.append(
                    self._warn(
                        f'{over - previous} samples lost: the sampler FIFO was full '
                        f'(overruns {previous} -> {over}) before index {index}'
                    )
                )
            self._last_overruns = over
        return index + self._lost_base(), events

    def _lost_base(self) -> int:
        return self._last_overruns if self._last_overruns is not None else 0

    def feed(
        self, line: str, arrival_s: float, *, more_waiting: bool = False
    ) -> StreamSample | None:
        """
        Read one line that arrived at ``arrival_s`` (seconds on the caller's clock).

        ``more_waiting``: the read that brought the line filled the reader's buffer, so more
        lines were waiting behind it: a backlog, whatever the arrival times look like (a reader
        slower than the backlog's delivery spaces its reads by its own work, and two reads a
        few tens of milliseconds apart had looked paced).
        """
        sample = self.parser.feed(line)
        if sample is None:
            return None
        known = self._cycle(sample)
        if known is None:
            return None
        cycle, events = known
        source_s = cycle * self.settings.period_s
        backlog = False
        if not self.backlog_drained:
            if more_waiting:
                self._backlog.reset()
            if not more_waiting and self._backlog.update(source_s, arrival_s):
                self.backlog_drained = True
                events.append(
                    f'backlog drained after {self._run_backlog} samples (cycle {cycle})'
                )
            else:
                self.backlog_lines += 1
                self._run_backlog += 1
                backlog = True
        if self.backlog_drained:
            update = self.clock.update(source_s, arrival_s)
        else:
            update = ClockUpdate(arrival_s, False, 0.0, None)
        if update.event is not None:
            events.append(self._warn(update.event) if update.warning else update.event)
        self._latency_s = update.latency_s
        return StreamSample(
            index=sample.index,
            cycle=cycle,
            stamp_s=update.stamp_s,
            anchored=update.anchored,
            backlog=backlog,
            setpoint=self.settings.mapping.convert(sample.values),
            values=sample.values,
            event='; '.join(events) if events else None,
        )

    @property
    def period_s(self) -> float:
        """Return the servo period on the reader's clock: the nominal one times the clock rate."""
        return self.settings.period_s * self.clock.rate

    @property
    def stats(self) -> StreamStats:
        """Return the counters."""
        p = self.parser
        return StreamStats(
            lines=p.lines,
            samples=p.samples,
            garbled=p.garbled,
            overrun_markers=p.overrun_markers,
            lost_index_gaps=self.lost_index_gaps,
            lost_overruns=self.lost_overruns,
            restarts=self.restarts,
            backlog_lines=self.backlog_lines,
            backlog_drained=self.backlog_drained,
            anchored=self.clock.anchored,
            period_s=self.period_s,
            drift_ppm=self.clock.drift * 1e6,
            reanchors=self.clock.reanchors,
            latency_s=self._latency_s,
            last_warning=(
                self._last_warning if self._last_warning is not None else self.clock.last_warning
            ),
            out_of_order=self.out_of_order,
        )


def linuxcnc_missing() -> str | None:
    """Return why LinuxCNC cannot run here (not installed, no Python module), or None."""
    for exe in ('linuxcnc', 'halsampler', 'halcmd'):
        if shutil.which(exe) is None:
            return (
                f'LinuxCNC is not installed ({exe} not found; apt-get install '
                '--no-install-recommends linuxcnc-uspace)'
            )
    probe = subprocess.run(
        ['/usr/bin/python3', '-c', 'import linuxcnc, hal'], capture_output=True, check=False
    )
    if probe.returncode != 0:
        return 'the linuxcnc Python module is missing for /usr/bin/python3'
    return None
