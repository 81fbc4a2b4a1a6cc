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

STAMPS_NODE = (
    'test/test_stamps.py::'
    'test_a_stamp_under_a_second_is_a_stamp_and_an_unstamped_goal_keeps_its_arrival'
)
HARDENING = 'test/test_node_hardening.py::'
VALUES = 'test/test_node_values.py::'
REACTIVATED = (
    'test_a_managed_node_starts_at_a_fresh_measurement_and_takes_goals_again_when_reactivated'
)

BRIDGE_READ = 'test/test_linuxcnc_bridge_read.py::'
BACKSTEP = 'test_stamps_a_re_anchoring_steps_back_are_held_until_they_pass_the_last_published'

#: name: (file, original text, planted text, test files or test ids)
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
    # found by a hand-made mutation of the node, the bridge and the analysis (2026-12-25): each
    # survived every test then
    'subsecond_stamp_taken_as_unset': (
        'prs3_ros/node.py',
        '        if sec or nanosec:\n',
        '        if sec:\n',
        [STAMPS_NODE],
    ),
    'unstamped_goal_timed_at_its_cycle': (
        'prs3_ros/node.py',
        'self._stamps.time_of(given, self._clock_s(arrival_ns))',
        'self._stamps.time_of(given, self._clock_s())',
        [STAMPS_NODE],
    ),
    'refused_measurement_keeps_the_last': (
        'prs3_ros/node.py',
        '            self._measured = None\n',
        '',
        [HARDENING + 'test_a_refused_measurement_is_no_place_to_restart_from_after_a_conflict'],
    ),
    'goals_taken_in_a_conflict': (
        'prs3_ros/node.py',
        '        if self.mode == CONFLICT:\n            raise',
        '        if False:\n            raise',
        [HARDENING + 'test_goals_in_a_command_conflict_are_refused_with_the_conflict_named'],
    ),
    'conflict_found_while_waiting_ignored': (
        'prs3_ros/node.py',
        '        if others and self.mode != CONFLICT:',
        '        if others and self.mode == RUNNING:',
        [HARDENING + 'test_another_commander_found_while_waiting_keeps_the_node_from_starting'],
    ),
    'brake_to_rest_without_the_hold': (
        'prs3_ros/node.py',
        '        self.controller.hold(reason)\n',
        '',
        [HARDENING + 'test_brake_to_rest_stops_a_moving_head_where_braking_takes_it_and_holds'],
    ),
    'conflict_does_not_halt': (
        'prs3_ros/node.py',
        '            self.mode, self._conflict = CONFLICT, others\n'
        '            self.controller.halt()\n',
        '            self.mode, self._conflict = CONFLICT, others\n',
        [VALUES + 'test_another_publisher_on_the_commands_is_an_error_naming_both'],
    ),
    'resume_with_the_other_publisher_there': (
        'prs3_ros/node.py',
        '            others = self._other_publishers()\n            if others:',
        '            others = self._other_publishers()\n            if False:',
        [VALUES + 'test_another_publisher_on_the_commands_is_an_error_naming_both'],
    ),
    'home_while_inactive': (
        'prs3_ros/node.py',
        '            if self.mode != RUNNING or not self._commanding:',
        '            if self.mode != RUNNING:',
        [VALUES + 'test_a_managed_node_is_inactive_until_activated_and_refuses_goals_meanwhile'],
    ),
    'failed_output_check_sends_nothing': (
        'prs3_ros/node.py',
        '                out = self._last_out\n',
        '                out = None\n',
        ['test/test_node.py::test_a_non_finite_cycle_is_never_published'],
    ),
    'reactivation_keeps_the_hold': (
        'prs3_ros/lifecycle_node.py',
        '        self.controller.resume()\n',
        '',
        [VALUES + REACTIVATED],
    ),
    'activation_ignores_the_fresh_measurement': (
        'prs3_ros/lifecycle_node.py',
        '                self._restart_at(measured)',
        '                self.mode = RUNNING',
        [VALUES + REACTIVATED],
    ),
    'deactivation_keeps_commanding': (
        'prs3_ros/lifecycle_node.py',
        "        self.brake_to_rest('deactivate')\n        self._commanding = False\n",
        "        self.brake_to_rest('deactivate')\n",
        [VALUES + REACTIVATED],
    ),
    'late_samples_published': (
        'prs3_ros/linuxcnc_bridge.py',
        '                late = latency > max_latency\n',
        '                late = False\n',
        [BRIDGE_READ + 'test_samples_read_later_than_the_latency_bound_are_dropped_and_the_rest_'
         'go_out_in_order'],
    ),
    'stepped_back_stamps_published': (
        'prs3_ros/linuxcnc_bridge.py',
        '                back = stamp_ns <= last_ns\n',
        '                back = False\n',
        [BRIDGE_READ + BACKSTEP],
    ),
    'last_published_stamp_not_kept': (
        'prs3_ros/linuxcnc_bridge.py',
        '                last_ns = stamp_ns\n',
        '',
        [BRIDGE_READ + BACKSTEP],
    ),
    'table_phi_in_radians': (
        'prs3_ros/analysis.py',
        "('phi_max_deg', 2, 180.0 / math.pi)",
        "('phi_max_deg', 2, 1.0)",
        ['test/test_analysis_values.py'],
    ),
    'workspace_square_takes_the_larger_axis': (
        'prs3_ros/analysis.py',
        '            square = float(min(deg_psi[cp + k], deg_theta[ct + k]))',
        '            square = float(max(deg_psi[cp + k], deg_theta[ct + k]))',
        ['test/test_analysis_values.py'],
    ),
    'backward_jitter_gains_time': (
        'prs3_ros/controller.py',
        '            if (\n                self._clock_given is not None\n'
        '                and now_s < self._clock',
        '            if (\n                False\n                and now_s < self._clock',
        ['test/test_controller_states.py::'
         'test_a_clock_that_jitters_back_gains_no_time_and_one_that_restarts_counts_on'],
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
