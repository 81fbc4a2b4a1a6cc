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
Read a HAL sampler's FIFO every millisecond and print its samples as ``halsampler -t`` does.

``halsampler`` waits 10 ms whenever the FIFO is empty (``hal_stream_wait_readable``), so at a
1 kHz servo thread its samples arrive in bursts of about ten, up to 10 ms late: the node then
follows setpoints that old. This reader attaches to the same FIFO (``hal.stream`` on the key
``hal.sampler_base + channel``), takes every sample that is there, writes them in one flush and
sleeps ``--poll-s`` (1 ms): samples arrive at most about a millisecond after the servo thread
wrote them. The lines are halsampler's: the sample number (``sampleno - 1``, as ``-t`` prints
it), then each value as ``%f`` (floats), ``0``/``1`` (bits) or an integer, each followed by a
space; an index jump (samples lost to a full FIFO) prints ``overrun`` first, as halsampler does
(halsampler also prints one before its first sample when it attaches late: this reader starts
from the first sample it finds).

Runs on the system Python (LinuxCNC's ``hal`` module), as the user LinuxCNC runs as. It ends at
SIGTERM (LinuxCNC's shutdown unloads the HAL user components it finds) or SIGINT after one last
drain, exit code 0; without HAL or the sampler FIFO it says so on stderr, exit code 1.
"""

import argparse
import math
import os
import signal
import sys
import time

import hal

_stop = False


def _on_signal(*_):
    global _stop
    _stop = True


def _formatter(types: str):
    """Return ``row -> text`` for one sample, halsampler's format for each element type."""
    parts = []
    for kind in types:
        parts.append('%f ' if kind in 'fFrR' else ('%d ' if kind in 'bBsSuUlLkK' else '%s '))
    fmt = ''.join(parts)

    def text(row) -> str:
        return fmt % tuple(int(v) if isinstance(v, bool) else v for v in row)

    return text


def main(argv=None) -> int:
    """Attach to the sampler FIFO and print every sample until stopped."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--channel', type=int, default=0, help='the sampler number (sampler.N)')
    parser.add_argument('--poll-s', type=float, default=0.001, help='sleep between drains, s')
    parser.add_argument('--name', default=f'prs3_sampler_reader{os.getpid()}', help='HAL name')
    args = parser.parse_args(argv)
    if not (math.isfinite(args.poll_s) and args.poll_s > 0.0):
        parser.error(f'--poll-s must be a positive number of seconds, got {args.poll_s!r}')
    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGINT, _on_signal)

    try:
        comp = hal.component(args.name)
    except getattr(hal, 'error', OSError) as exc:  # no HAL running (LinuxCNC not started)
        print(f'sampler_reader: no HAL to attach to: {exc}', file=sys.stderr)
        return 1
    comp.ready()
    try:
        fifo = hal.stream(comp, hal.sampler_base + args.channel)
    except OSError as exc:
        print(f'sampler_reader: no sampler.{args.channel} FIFO: {exc}', file=sys.stderr)
        return 1
    types = fifo.element_types
    text = _formatter(types.decode() if isinstance(types, bytes) else str(types))
    out = sys.stdout
    last = None
    try:
        while True:
            lines = []
            row = fifo.read()
            while row is not None:
                number = fifo.sampleno
                if last is not None and number != last + 1:
                    lines.append('overrun\n')
                last = number
                lines.append(f'{number - 1} {text(row)}\n')
                row = fifo.read()
            if lines:
                out.write(''.join(lines))
                out.flush()
            if _stop:
                break
            time.sleep(args.poll_s)
    except BrokenPipeError:  # the bridge ended first
        pass
    finally:
        try:
            comp.exit()
        except Exception:  # noqa: B902 - HAL already gone at LinuxCNC's shutdown
            pass
    return 0


if __name__ == '__main__':
    sys.exit(main())
