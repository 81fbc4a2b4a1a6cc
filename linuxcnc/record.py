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
Record halsampler's output with the arrival time of every line (standard library only).

Starts ``halsampler -t`` (line-buffered through ``stdbuf -oL``: on a pipe its stdout is otherwise
block-buffered and lines arrive in 4 KiB bursts), reads its output as it comes and writes

* ``OUT`` -- the lines exactly as halsampler printed them;
* ``--arrivals FILE`` -- the same lines, each prefixed with ``time.monotonic()`` (CLOCK_MONOTONIC,
  the clock the servo thread's deadlines are on) of the read that returned it, and a tab.

It runs until halsampler ends (LinuxCNC's shutdown unloads it) or SIGINT/SIGTERM, then prints one
summary line. Run it as the user LinuxCNC runs as (HAL's shared memory belongs to it).
"""

import argparse
import os
import signal
import subprocess
import sys
import time

CHUNK = 1 << 16


def main(argv: list[str] | None = None) -> int:
    """Record until halsampler ends; exit code 0 when it ended normally."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('out', help='halsampler lines as printed')
    parser.add_argument('--arrivals', help='the lines with their arrival time prefixed')
    parser.add_argument('--channel', type=int, default=0, help='sampler channel (-c)')
    parser.add_argument('--halsampler', default='halsampler')
    args = parser.parse_args(argv)

    cmd = [args.halsampler, '-t', '-c', str(args.channel)]
    if os.path.exists('/usr/bin/stdbuf'):
        cmd = ['/usr/bin/stdbuf', '-oL', *cmd]
    started = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, bufsize=0)
    stop = False

    def on_signal(signum, frame):  # forward, then drain what halsampler still prints
        nonlocal stop
        stop = True
        proc.send_signal(signal.SIGTERM)

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    lines = 0
    first_read_lines = None
    pending = b''
    arrivals = open(args.arrivals, 'w') if args.arrivals else None
    with open(args.out, 'wb') as out:
        while True:
            chunk = os.read(proc.stdout.fileno(), CHUNK)
            now = time.monotonic()
            if not chunk:
                break
            out.write(chunk)
            pending += chunk
            *complete, pending = pending.split(b'\n')
            if first_read_lines is None:
                first_read_lines = len(complete)
            lines += len(complete)
            if arrivals is not None:
                stamp = f'{now:.6f}\t'
                arrivals.write(
                    ''.join(stamp + c.decode(errors='replace') + '\n' for c in complete)
                )
        if pending and arrivals is not None:  # a last partial line, kept as it came
            arrivals.write(f'{time.monotonic():.6f}\t{pending.decode(errors="replace")}\n')
    if arrivals is not None:
        arrivals.close()
    rc = proc.wait()
    print(
        f'record: {lines} lines in {time.monotonic() - started:.3f} s, first read '
        f'{first_read_lines or 0} lines, halsampler exit code {rc}'
        f'{" (stopped by signal)" if stop else ""}',
        flush=True,
    )
    return 0 if rc == 0 or stop else 1


if __name__ == '__main__':
    sys.exit(main())
