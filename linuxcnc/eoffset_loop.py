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
Prototype of the way back: LinuxCNC's A/B → the head's parasitic x, y → X/Y external offsets.

A reader for run_sim.sh (``PRS3_READER``) that stands in for bridge + node: it reads the servo
samples from ``halsampler -t`` (as record.py does, and writes the same recording), computes the
PM I parasitic x, y of each newest sample's A/B with ``prs3_ros.kinematics`` (the closed form
the node publishes as ``parasitic_offset``), optionally predicted ``--lead-s`` ahead from the
last two samples, and writes minus that to eoffset_feeder.py, which sets LinuxCNC's
``axis.x/y.eoffset-counts``. The recording's X/Y columns then show what LinuxCNC made of it:
analyse them with ``--analyse`` (ideal X/Y = minus the parasitic offset of the same sample).

    export PRS3_READER="$PWD/.venv/bin/python $PWD/linuxcnc/eoffset_loop.py"
    bash linuxcnc/run_sim.sh linuxcnc/programs/lines.ngc /tmp/x.txt /tmp/x.arrivals.txt
    .venv/bin/python linuxcnc/eoffset_loop.py --analyse /tmp/x.arrivals.txt

Run by run_sim.sh as the caller; HAL processes are started through ``$PRS3_AS_USER`` (the
setpriv prefix to LinuxCNC's user, empty when not root).
"""

from __future__ import annotations

import argparse
import gzip
import math
import os
from pathlib import Path
import shlex
import subprocess
import sys
import time

import numpy as np
from prs3_ros.kinematics import pm1
from prs3_ros.linuxcnc import LineParser

HERE = Path(__file__).resolve().parent


def run_loop(out: str, arrivals_path: str | None, lead_s: float) -> int:
    """Read samples, feed offsets, record; return 0 when halsampler ended normally."""
    prefix = shlex.split(os.environ.get('PRS3_AS_USER', ''))
    env = ['env', f'HOME={os.environ.get("HOME", "/tmp")}']
    feeder = subprocess.Popen(
        [*prefix, *env, '/usr/bin/python3', str(HERE / 'eoffset_feeder.py')],
        stdin=subprocess.PIPE,
        text=True,
        bufsize=1,
    )
    sampler = subprocess.Popen(
        [*prefix, *env, '/usr/bin/stdbuf', '-oL', 'halsampler', '-t'],
        stdout=subprocess.PIPE,
        bufsize=0,
    )
    head = pm1()
    parser = LineParser()
    last = latest = None  # the sample before the newest, and the newest of the last read
    sent = 0
    pending = b''
    arrivals = open(arrivals_path, 'w') if arrivals_path else None
    with open(out, 'wb') as raw:
        while True:
            chunk = os.read(sampler.stdout.fileno(), 1 << 16)
            now = time.monotonic()
            if not chunk:
                break
            raw.write(chunk)
            pending += chunk
            *complete, pending = pending.split(b'\n')
            newest = None
            for line in complete:
                text = line.decode(errors='replace')
                if arrivals is not None:
                    arrivals.write(f'{now:.6f}\t{text}\n')
                sample = parser.feed(text)
                if sample is not None:
                    last, newest = (newest if newest is not None else latest), sample
            if newest is None:
                continue
            latest = newest
            psi, theta = (math.radians(v) for v in newest.values[3:5])
            if lead_s > 0.0 and last is not None and last.index is not None:
                steps = max(1, newest.index - last.index)
                d_psi = (psi - math.radians(last.values[3])) / (steps * 1e-3)
                d_theta = (theta - math.radians(last.values[4])) / (steps * 1e-3)
                psi, theta = psi + d_psi * lead_s, theta + d_theta * lead_s
            x, y, _ = head.parasitic(psi, theta)
            try:
                feeder.stdin.write(f'{-x:.9f} {-y:.9f}\n')
            except BrokenPipeError:
                break
            sent += 1
    if arrivals is not None:
        arrivals.close()
    feeder.stdin.close()
    feeder.wait(timeout=10)
    rc = sampler.wait()
    print(f'eoffset_loop: {parser.samples} samples read, {sent} offsets sent, lead {lead_s} s')
    return 0 if rc == 0 else 1


def analyse(path: str) -> int:
    """Print how closely LinuxCNC's X/Y followed minus the parasitic offset of its own A/B."""
    opener = gzip.open if path.endswith('.gz') else open
    with opener(path, 'rt') as f:
        rows = [r.rstrip('\n').split('\t', 1)[1].split() for r in f]
    v = np.array([[float(x) for x in r] for r in rows if len(r) == 7])
    head = pm1()
    x, y, _ = head.parasitic(np.radians(v[:, 4]), np.radians(v[:, 5]))
    ideal = -np.stack([x, y], axis=1) * 1e3  # mm, what X/Y should carry
    actual = v[:, 1:3]
    moving = np.nonzero(np.abs(np.diff(v[:, 4])) + np.abs(np.diff(v[:, 5])) > 0)[0]
    span = slice(moving[0], moving[-1] + 200)
    err = np.hypot(*(actual[span] - ideal[span]).T)
    print(
        f'{path}: {len(v)} samples; parasitic offset up to {np.abs(ideal).max():.4f} mm; '
        f'X/Y error against it while moving: max {err.max() * 1e3:.1f} um, '
        f'rms {np.sqrt(np.mean(err**2)) * 1e3:.1f} um'
    )
    best = min(
        range(0, 80),
        key=lambda s: np.mean((actual[span][s:] - ideal[span][: len(err) - s]) ** 2),
    )
    shifted = np.hypot(*(actual[span][best:] - ideal[span][: len(err) - best]).T)
    print(
        f'  best fit: X/Y = ideal delayed by {best} servo periods ({best} ms); '
        f'then max {shifted.max() * 1e3:.1f} um, rms {np.sqrt(np.mean(shifted**2)) * 1e3:.1f} um'
    )
    speed = np.hypot(*np.diff(ideal, axis=0).T).max() * 1e3
    print(f'  fastest parasitic offset rate: {speed:.2f} mm/s')
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run the loop (as run_sim.sh's reader) or analyse its recording."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('out', nargs='?')
    parser.add_argument('--arrivals')
    parser.add_argument('--lead-s', type=float, default=float(os.environ.get('PRS3_LEAD_S', 0)))
    parser.add_argument('--analyse', metavar='RECORDING')
    args = parser.parse_args(argv)
    if args.analyse:
        return analyse(args.analyse)
    if not args.out:
        parser.error('OUT is required to run the loop')
    return run_loop(args.out, args.arrivals, args.lead_s)


if __name__ == '__main__':
    sys.exit(main())
