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
Print the figures of a LinuxCNC recording: backlog, arrival timing, drift, losses, motion.

Run with the project's venv::

    .venv/bin/python linuxcnc/analyze.py test/data/linuxcnc/*.txt.gz

A recording is record.py's ``--arrivals`` output (the arrival time, a tab, the halsampler line;
gzipped or not). The figures are computed here directly from the columns (numpy), and the
stream's own view (:class:`prs3_ros.linuxcnc.SampleStream`) is printed beside them.
"""

from __future__ import annotations

import argparse
import gzip
from pathlib import Path

import numpy as np
from prs3_ros.linuxcnc import SampleStream


def read(path: Path) -> tuple[np.ndarray, list[str]]:
    """Return the arrival times (s) and the halsampler lines of a recording."""
    opener = gzip.open if path.suffix == '.gz' else open
    arrivals, lines = [], []
    with opener(path, 'rt') as f:
        for row in f:
            stamp, _, line = row.rstrip('\n').partition('\t')
            arrivals.append(float(stamp))
            lines.append(line)
    return np.array(arrivals), lines


def lower_envelope_fit(index: np.ndarray, arrival: np.ndarray, period_s: float, block: int):
    """Return ``(slope, floor)`` of a line through per-block minima of arrival - index * period."""
    offset = arrival - index * period_s
    n = len(offset) // block
    if n < 3:
        return 0.0, float(offset.min())
    blocks = offset[: n * block].reshape(n, block)
    where = blocks.argmin(axis=1) + np.arange(n) * block
    slope, _ = np.polyfit(index[where] * period_s, offset[where], 1)
    floor = offset - slope * index * period_s
    return float(slope), float(floor.min())


def analyse(path: Path, period_s: float) -> None:
    """Print one recording's figures."""
    arrival, lines = read(path)
    values = np.array([[float(v) for v in line.split()] for line in lines])
    index = values[:, 0]
    print(f'{path.name}: {len(lines)} samples, index {int(index[0])}..{int(index[-1])}')
    gaps = np.diff(index)
    print(
        f'  index gaps: {int(np.sum(gaps != 1))}, overrun column at the end: {int(values[-1, 6])}'
    )
    stream = SampleStream()
    for line, t in zip(lines, arrival):
        stream.feed(line, float(t))
    st = stream.stats
    # the backlog as SampleStream judged it (arrivals much faster than the servo rate)
    burst = max(st.backlog_lines, 1)
    span = arrival[burst - 1] - arrival[0]
    rate = burst / span if span > 0 else float('inf')
    print(
        f'  backlog burst: {burst} lines in {span * 1e3:.2f} ms '
        f'({rate:.3g} lines/s; they cover {burst * period_s:.3f} s of servo time)'
    )
    reads, counts = np.unique(arrival[burst:], return_counts=True)
    read_gaps = np.diff(reads)
    print(
        f'  after it: {len(reads)} reads, median {np.median(counts):.0f} lines per read, '
        f'read spacing median {np.median(read_gaps) * 1e3:.2f} ms, '
        f'p99 {np.percentile(read_gaps, 99) * 1e3:.2f} ms, max {read_gaps.max() * 1e3:.2f} ms'
    )
    idx, arr = index[burst:], arrival[burst:]
    slope, floor = lower_envelope_fit(idx, arr, period_s, block=250)
    latency = arr - idx * period_s * (1 + slope) - floor
    print(
        f'  drift of the envelope (arrival vs index * period): {slope * 1e6:+.2f} ppm over '
        f'{(idx[-1] - idx[0]) * period_s:.1f} s; latency above the floor: p50 '
        f'{np.median(latency) * 1e3:.2f} ms, p99 {np.percentile(latency, 99) * 1e3:.2f} ms, '
        f'max {latency.max() * 1e3:.2f} ms'
    )
    pos = values[:, 1:6]
    vel = np.diff(pos, axis=0) / period_s
    acc = np.diff(vel, axis=0) / period_s
    moving = np.nonzero(np.any(np.abs(vel) > 1e-9, axis=1))[0]
    if len(moving):
        print(
            f'  motion from sample {moving[0]} to {moving[-1] + 1} '
            f'({(moving[-1] + 1 - moving[0]) * period_s:.3f} s); '
            f'max |v| X Y Z A B {np.round(np.abs(vel).max(axis=0), 2).tolist()}, '
            f'max |a| {np.round(np.abs(acc).max(axis=0), 1).tolist()} (mm, deg, s)'
        )
    print(f'  final X Y Z A B: {pos[-1].tolist()}')
    print(
        f'  SampleStream: backlog {st.backlog_lines} lines, anchored {st.anchored}, period '
        f'{st.period_s * 1e3:.6f} ms ({st.drift_ppm:+.2f} ppm), lost {st.lost_index_gaps} + '
        f'{st.lost_overruns}, re-anchors {st.reanchors}, garbled {st.garbled}'
    )


def main(argv: list[str] | None = None) -> int:
    """Analyse each recording named."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('recordings', nargs='+', type=Path)
    parser.add_argument('--period-s', type=float, default=1e-3)
    args = parser.parse_args(argv)
    for path in args.recordings:
        analyse(path, args.period_s)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
