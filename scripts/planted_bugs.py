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
Plant the bugs an audit of the suite found surviving, one at a time, and check a test catches each.

    python scripts/planted_bugs.py [--only NAME] [--list]

Each bug is one textual change to one file of a copy of the working tree (``git ls-files``), and
the in-process tests named for it run against that copy (``pytest -x``); the bug is caught when
they fail. Exit code 1 when one survives. The copy keeps the working tree untouched.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile
import time

REPO = Path(__file__).resolve().parents[1]

#: name: (file, original text, planted text, test files)
BUGS = {
    'rotate_rz_minus_phi': (
        'prs3_ros/kinematics.py',
        '    sf, cf = math.sin(phi), math.cos(phi)\n    vx, vy, vz = v',
        '    sf, cf = -math.sin(phi), math.cos(phi)\n    vx, vy, vz = v',
        ['test/test_tcp.py'],
    ),
    'tool_inverse_x_off_0_12_mm': (
        'prs3_ros/machine.py',
        '        return (pose[0], pose[1]) + d, pose',
        '        return (pose[0] + 1.2e-4, pose[1]) + d, pose',
        ['test/test_five_axis.py'],
    ),
    'segment_distance_halved': (
        'prs3_ros/five_axis.py',
        '    return math.sqrt(sum((ap[i] - t * ab[i]) ** 2 for i in range(3)))',
        '    return 0.5 * math.sqrt(sum((ap[i] - t * ab[i]) ** 2 for i in range(3)))',
        ['test/test_five_axis.py'],
    ),
    'tool_joint_velocities_20_percent_low': (
        'prs3_ros/five_axis.py',
        '        return q, tuple((a - b) / (2.0 * _DERIVATIVE_STEP_S)'
        ' for a, b in zip(qa, qb)), pose',
        '        return q, tuple(0.8 * (a - b) / (2.0 * _DERIVATIVE_STEP_S)'
        ' for a, b in zip(qa, qb)), pose',
        ['test/test_five_axis.py'],
    ),
    'jerk_limit_1_5x': (
        'prs3_ros/trajectory.py',
        '        inp.max_jerk = list(limits.max_jerk)\n        return inp',
        '        inp.max_jerk = [1.5 * j for j in limits.max_jerk]\n        return inp',
        ['test/test_controller.py', 'test/test_five_axis.py'],
    ),
    'joint_limit_scaling_ignores_acceleration': (
        'prs3_ros/five_axis.py',
        '        worst = max(float(np.max(v / vmax)), math.sqrt(float(np.max(a / amax))))',
        '        worst = float(np.max(v / vmax))',
        ['test/test_five_axis.py'],
    ),
    'stroke_check_1_mm_slack': (
        'prs3_ros/trajectory.py',
        '            if ext.highest > hi + 1e-12:',
        '            if ext.highest > hi + 1e-3:',
        ['test/test_controller.py'],
    ),
    'non_finite_guard_ignores_sliders': (
        'prs3_ros/controller.py',
        '        values = out.state.position + out.state.velocity\n        values += (out.psi',
        '        values = ()\n        values += (out.psi',
        ['test/test_node.py'],
    ),
    'quaternion_tolerance_50_percent': (
        'prs3_ros/conversions.py',
        'QUATERNION_NORM_TOLERANCE = 1e-2',
        'QUATERNION_NORM_TOLERANCE = 0.5',
        ['test/test_conversions.py'],
    ),
    'forward_seed_not_extrapolated': (
        'prs3_ros/controller.py',
        '        guess = (2.0 * last[0] - before[0], 2.0 * last[1] - before[1], '
        '2.0 * last[2] - before[2])',
        '        guess = last[:3]',
        ['test/test_controller.py'],
    ),
}


def copy_tree(dest: Path) -> None:
    files = subprocess.run(
        ['git', 'ls-files', '-co', '--exclude-standard'],
        cwd=REPO,
        check=True,
        capture_output=True,
        text=True,
    ).stdout.split()
    for f in files:
        src = REPO / f
        if src.is_file():
            (dest / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / f)


def plant(name: str, work: Path) -> tuple[bool, float, str]:
    path, old, new, tests = BUGS[name]
    target = work / path
    text = (REPO / path).read_text()
    if text.count(old) != 1:
        raise SystemExit(f'{name}: the original text is not in {path} exactly once')
    target.write_text(text.replace(old, new))
    env = dict(os.environ, PYTHONPATH=str(work), PYTHONDONTWRITEBYTECODE='1')
    start = time.perf_counter()
    try:
        run = subprocess.run(
            [sys.executable, '-m', 'pytest', '-x', '-q', '-p', 'no:cacheprovider', *tests],
            cwd=work,
            env=env,
            capture_output=True,
            text=True,
        )
    finally:
        target.write_text(text)
    lines = [ln for ln in run.stdout.splitlines() if ln.startswith('FAILED')]
    return run.returncode != 0, time.perf_counter() - start, lines[0] if lines else ''


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    p.add_argument('--only', action='append', choices=sorted(BUGS))
    p.add_argument('--list', action='store_true')
    args = p.parse_args()
    if args.list:
        print('\n'.join(BUGS))
        return 0
    names = args.only or list(BUGS)
    survived = []
    with tempfile.TemporaryDirectory(prefix='prs3-planted-') as tmp:
        work = Path(tmp)
        copy_tree(work)
        probe = subprocess.run(
            [sys.executable, '-c', 'import prs3_ros; print(prs3_ros.__file__)'],
            cwd=work,
            env=dict(os.environ, PYTHONPATH=str(work)),
            capture_output=True,
            text=True,
        ).stdout.strip()
        if not probe.startswith(str(work)):
            raise SystemExit(f'the copy is not what gets imported ({probe})')
        for name in names:
            caught, seconds, first = plant(name, work)
            print(f'{"caught  " if caught else "SURVIVED"} {name:42} {seconds:5.1f} s  {first}')
            if not caught:
                survived.append(name)
    print(f'{len(names) - len(survived)} of {len(names)} planted bugs caught')
    return 1 if survived else 0


if __name__ == '__main__':
    sys.exit(main())
