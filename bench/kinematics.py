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
Kinematics speed, each figure a ratio against a baseline measured in the same run.

    python bench/kinematics.py            (from the repo root, in the project's venv:
    scripts/bench.sh)

Batches: a 1001 x 1001 parasitic surface through ``Mechanism.parasitic`` against the leanest
closed-form numpy expression (each sine and cosine once) and against a Python loop over the scalar
API. Control cycle: scalar ``inverse`` and seeded ``forward`` against the same done through numpy
calls (a numpy inverse, a finite-difference Newton on numpy calls), plus the iteration counts of a
1 kHz sweep.
"""

from __future__ import annotations

import argparse
from collections import Counter
import math
from pathlib import Path
import platform
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from prs3_ros.kinematics import pm1, pm2  # noqa: E402


def best_of(fn, repeat: int) -> float:
    """Smallest wall time of ``repeat`` calls (seconds)."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def per_call(fn, number: int, repeat: int = 5) -> float:
    """Median over ``repeat`` runs of the mean time per call over ``number`` calls (seconds)."""
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        runs.append((time.perf_counter() - t0) / number)
    return statistics.median(runs)


def lean_pm1(psi, theta, r):
    """Baseline: the leanest closed-form numpy expression for PM I we could write."""
    sp, cp, st, ct = np.sin(psi), np.cos(psi), np.sin(theta), np.cos(theta)
    n = sp * st
    d = cp + ct
    h = np.hypot(n, d)
    return -r * n * cp / h, 0.5 * r * (cp * cp - ct * ct - n * n) / h, np.arctan2(n, d)


def lean_pm2(psi, theta, e):
    x = -e * np.sin(psi) * np.sin(theta)
    return x, np.zeros_like(x), np.zeros_like(x)


def fd_newton_numpy(mech, d, guess, tol=1e-12, cap=20, h=1e-7):
    """Solve forward kinematics by Newton with a finite-difference Jacobian on numpy calls."""
    q = np.array(guess, float)
    d = np.asarray(d, float)
    for it in range(cap + 1):
        f = mech.inverse_batch(q[0], q[1], q[2]).d - d
        if np.max(np.abs(f)) <= tol:
            return q, it
        jac = np.empty((3, 3))
        for k in range(3):
            e = np.zeros(3)
            e[k] = h
            jac[:, k] = (mech.inverse_batch(*(q + e)).d - mech.inverse_batch(*(q - e)).d) / (2 * h)
        q = q - np.linalg.solve(jac, f)
    raise RuntimeError('finite-difference Newton did not converge')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--size', type=int, default=1001, help='surface is size x size')
    parser.add_argument('--repeat', type=int, default=7)
    args = parser.parse_args()
    print(
        f'machine: {platform.processor() or platform.machine()}, '
        f'{platform.python_implementation()} '
        f'{platform.python_version()}, numpy {np.__version__}'
    )

    print(
        f'\n== batch: {args.size} x {args.size} parasitic surface (meshgrid inputs), '
        f'best of {args.repeat}'
    )
    g = np.radians(np.linspace(-60, 60, args.size))
    psi, theta = np.meshgrid(g, g, indexing='ij')
    for name, mech, lean, size in (
        ('pm1', pm1(r=0.25), lean_pm1, 0.25),
        ('pm2', pm2(e=0.25), lean_pm2, 0.25),
    ):
        np.testing.assert_allclose(
            np.array(mech.parasitic(psi, theta)), np.array(lean(psi, theta, size)), atol=1e-12
        )
        t_ours = best_of(lambda: mech.parasitic(psi, theta), args.repeat)
        t_lean = best_of(lambda: lean(psi, theta, size), args.repeat)
        sub = g[::50]
        t_loop = best_of(lambda: [mech.parasitic(float(p), float(t)) for p in sub for t in sub], 3)
        t_loop *= psi.size / sub.size**2
        print(
            f'{name}: Mechanism.parasitic {t_ours * 1e3:8.2f} ms | '
            f'lean numpy {t_lean * 1e3:8.2f} ms | '
            f'ratio {t_ours / t_lean:.2f}x | python loop over scalar API (extrapolated) '
            f'{t_loop:7.2f} s = {t_loop / t_ours:.0f}x slower'
        )

    print('\n== control cycle: one pose, median of 5 runs')
    for name, mech in (('pm1', pm1()), ('pm2', pm2())):
        z = mech.home_z
        q = (0.2, -0.1, z)
        t_inv = per_call(lambda: mech.inverse_tuple(*q), 20000)
        t_inv_np = per_call(lambda: mech.inverse_batch(*q), 2000)
        d = mech.inverse_tuple(*q)
        guess = (q[0] + 5e-4, q[1] - 3e-4, q[2] + 1e-4)  # the previous cycle of a fast move
        res = mech.forward_solve(d, guess)
        t_fwd = per_call(lambda: mech.forward_solve(d, guess), 5000)
        q_fd, it_fd = fd_newton_numpy(mech, d, guess)
        assert np.max(np.abs(q_fd - np.array(q))) < 1e-9
        t_fd = per_call(lambda: fd_newton_numpy(mech, d, guess), 200)
        print(
            f'{name}: inverse {t_inv * 1e6:6.2f} us (numpy path {t_inv_np * 1e6:6.1f} us, '
            f'{t_inv_np / t_inv:.1f}x slower) | '
            f'seeded forward {t_fwd * 1e6:6.1f} us in {res.iterations} '
            f'iterations (finite-difference Newton on numpy {t_fd * 1e6:7.1f} us in {it_fd}, '
            f'{t_fd / t_fwd:.1f}x slower)'
        )

    print(
        '\n== iterations of forward seeded from the previous cycle, '
        '1 kHz sweep at 1 Hz, +-0.35 rad'
    )
    for name, mech in (('pm1', pm1()), ('pm2', pm2())):
        t = np.arange(0.0, 2.0, 1e-3)
        poses = zip(
            0.35 * np.sin(2 * math.pi * t),
            0.35 * np.cos(2 * math.pi * t),
            mech.home_z + 0.01 * np.sin(2 * math.pi * t),
        )
        guess = None
        counts: Counter[int] = Counter()
        extrapolated: Counter[int] = Counter()
        last = before = None
        for p in poses:
            d = mech.inverse_tuple(*p)
            res = mech.forward_solve(d, guess)
            counts[res.iterations] += 1
            guess = (res.psi, res.theta, res.z)
            if last is not None and before is not None:  # the node's seed
                seed = tuple(2 * a - b for a, b in zip(last, before))
                extrapolated[mech.forward_solve(d, seed).iterations] += 1
            before, last = last, guess
        print(
            f'{name}: iterations per cycle, previous solution as seed '
            f'{dict(sorted(counts.items()))}; '
            f'extrapolated seed {dict(sorted(extrapolated.items()))}'
        )
    return 0


if __name__ == '__main__':
    sys.exit(main())
