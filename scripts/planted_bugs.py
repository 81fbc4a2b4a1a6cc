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
MOCK_CNC = 'test/test_mock_cnc.py::'
ECHO = 'test/test_echo.py::'
SUMMARY = 'test/test_linuxcnc_bridge_summary.py::'
LIMITS = 'test/test_linuxcnc_limits.py::'
JUDGE = 'test/test_replay_judge.py::'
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
    'cnc_circle_half_speed': (
        'prs3_ros/mock_cnc.py',
        'w = 2.0 * math.pi / period *',
        'w = math.pi / period *',
        [
            MOCK_CNC
            + 'test_the_mocks_circle_is_its_start_alone_then_the_circle_of_its_period_from_rest',
        ],
    ),
    'cnc_walk_accepts_unreachable': (
        'prs3_ros/mock_cnc.py',
        '            except WorkspaceError:\n                continue',
        '            except WorkspaceError:\n                pass',
        [MOCK_CNC + 'test_the_mocks_random_walk_is_seeded_and_stays_reachable_at_its_height'],
    ),
    'cnc_walk_unseeded': (
        'prs3_ros/mock_cnc.py',
        'rng = random.Random(seed)',
        'rng = random.Random()',
        [MOCK_CNC + 'test_the_mocks_random_walk_is_seeded_and_stays_reachable_at_its_height'],
    ),
    'cnc_z_arg_ignored': (
        'prs3_ros/mock_cnc.py',
        'self.z = mech.home_z if args.z is None else args.z',
        'self.z = mech.home_z',
        [MOCK_CNC + 'test_the_mocks_step_is_one_goal_a_hold_at_its_height_and_once_is_one_goal'],
    ),
    'cnc_once_sends_two': (
        'prs3_ros/mock_cnc.py',
        'if a.once and self.sent:',
        'if a.once and self.sent > 1:',
        [MOCK_CNC + 'test_the_mocks_step_is_one_goal_a_hold_at_its_height_and_once_is_one_goal'],
    ),
    'cnc_step_period_from_rate': (
        'prs3_ros/mock_cnc.py',
        "period = args.hold_s if args.pattern == 'step' else 1.0 / args.rate_hz",
        'period = 1.0 / args.rate_hz',
        [MOCK_CNC + 'test_the_mocks_step_is_one_goal_a_hold_at_its_height_and_once_is_one_goal'],
    ),
    'cnc_xy_quaternion_axes_swapped': (
        'prs3_ros/mock_cnc.py',
        'quaternion_from_angles(psi, theta, 0.0)',
        'quaternion_from_angles(theta, psi, 0.0)',
        [
            MOCK_CNC
            + 'test_the_mocks_tool_goals_hold_the_tip_in_the_machine_frame_and_follow_the_circle',
        ],
    ),
    'cnc_xy_goal_in_base_frame': (
        'prs3_ros/mock_cnc.py',
        'frame_id=self.machine_frame,',
        'frame_id=self.frame,',
        [
            MOCK_CNC
            + 'test_the_mocks_tool_goals_hold_the_tip_in_the_machine_frame_and_follow_the_circle',
        ],
    ),
    'cnc_malformed_unstamped': (
        'prs3_ros/mock_cnc.py',
        '    msg.header.stamp = good.header.stamp\n    msg.pose = good.pose',
        '    msg.pose = good.pose',
        [MOCK_CNC + 'test_every_nth_mock_message_is_broken_in_turn_and_keeps_its_stamp'],
    ),
    'echo_first_line_at_first_command': (
        'prs3_ros/echo.py',
        'if self.count % self.every:',
        'if (self.count - 1) % self.every:',
        [ECHO + 'test_a_line_every_nth_command_numbered_by_it_and_five_joints_labelled_as_axes'],
    ),
    'echo_five_axis_label': (
        'prs3_ros/echo.py',
        "'d[mm]' if len(msg.position) == 3 else",
        "'d[mm]' if len(msg.position) else",
        [ECHO + 'test_a_line_every_nth_command_numbered_by_it_and_five_joints_labelled_as_axes'],
    ),
    'echo_loop_never_cleared': (
        'prs3_ros/echo.py',
        "self.loop = '' if not level else f'loop {text}'",
        "self.loop = f'loop {text}' if level else self.loop",
        [ECHO + 'test_a_warning_leaves_the_line_once_the_head_and_its_loop_are_ok_again'],
    ),
    'echo_level_stale_as_error': (
        'prs3_ros/echo.py',
        "3: 'STALE'",
        "3: 'ERROR'",
        [ECHO + 'test_a_warning_leaves_the_line_once_the_head_and_its_loop_are_ok_again'],
    ),
    'echo_duration_from_start': (
        'prs3_ros/echo.py',
        'node.first is not None and time.monotonic() >= node.first + args.duration_s',
        'node.first is not None and time.monotonic() >= args.duration_s',
        [ECHO + 'test_main_takes_every_at_least_1_and_stops_its_duration_after_the_first_command'],
    ),
    'drive_position_own_index': (
        'prs3_ros/mock_drive.py',
        'self.position[k] = float(msg.position[i])',
        'self.position[k] = float(msg.position[k])',
        ['test/test_mock_drive.py'],
    ),
    'drive_unnamed_joint_crash': (
        'prs3_ros/mock_drive.py',
        'if i is not None and i < len(msg.position):',
        'if i < len(msg.position):',
        ['test/test_mock_drive.py'],
    ),
    'drive_unstamped': (
        'prs3_ros/mock_drive.py',
        '        self.msg.header.stamp = self.get_clock().now().to_msg()\n',
        '',
        ['test/test_mock_drive.py'],
    ),
    'drive_xy_home_order': (
        'prs3_ros/mock_drive.py',
        'home = xy + list(mech.inverse_tuple(*mech.home))',
        'home = list(mech.inverse_tuple(*mech.home)) + xy',
        ['test/test_mock_drive.py'],
    ),
    'drive_zero_rate_accepted': (
        'prs3_ros/mock_drive.py',
        'if not args.rate_hz > 0.0:',
        'if args.rate_hz < 0.0:',
        ['test/test_mock_drive.py'],
    ),
    'drive_names_ignore_config': (
        'prs3_ros/mock_drive.py',
        "names = list(params.get('joint_names', DEFAULTS['joint_names']))",
        "names = list(DEFAULTS['joint_names'])",
        ['test/test_mock_drive.py'],
    ),
    'te_last_pose_skipped': (
        'prs3_ros/linuxcnc_bridge.py',
        '(p_ns <= s_ns[-1])',
        '(p_ns < s_ns[-1])',
        [
            SUMMARY
            + 'test_poses_on_the_first_and_last_sample_are_compared_and_a_'
            'nanosecond_beyond_is_not',
        ],
    ),
    'te_keep_ignores_delay': (
        'prs3_ros/linuxcnc_bridge.py',
        'keep = (p_ns - shift >= s_ns[0])',
        'keep = (p_ns >= s_ns[0])',
        [
            SUMMARY
            + 'test_poses_on_the_first_and_last_sample_are_compared_and_a_'
            'nanosecond_beyond_is_not',
        ],
    ),
    'te_samples_not_sorted': (
        'prs3_ros/linuxcnc_bridge.py',
        'np.asarray(samples[name], dtype=float)[order])',
        'np.asarray(samples[name], dtype=float))',
        [SUMMARY + 'test_samples_in_any_order_are_interpolated_in_stamp_order'],
    ),
    'te_tilt_rms_is_mean': (
        'prs3_ros/linuxcnc_bridge.py',
        'tilt_rms_rad=float(np.sqrt(np.mean(tilt * tilt))),',
        'tilt_rms_rad=float(np.mean(tilt)),',
        [
            SUMMARY
            + 'test_the_rms_errors_are_root_mean_squares_and_the_worst_are_placed_at_their_pose',
        ],
    ),
    'te_tip_max_at_tilt_worst': (
        'prs3_ros/linuxcnc_bridge.py',
        'tip_max_at_s=float(tp[int(np.argmax(tip_err))]),',
        'tip_max_at_s=float(tp[worst]),',
        [
            SUMMARY
            + 'test_the_rms_errors_are_root_mean_squares_and_the_worst_are_placed_at_their_pose',
        ],
    ),
    'te_axis_not_normalised': (
        'prs3_ros/linuxcnc_bridge.py',
        '    ax, ay, az = ax / norm, ay / norm, az / norm\n',
        '',
        [SUMMARY + 'test_the_tool_axis_is_a_direction_whatever_its_length'],
    ),
    'summary_tip_in_um': (
        'prs3_ros/linuxcnc_bridge.py',
        'f\'{errors["tip_max_m"] * 1e3:.4f} mm, rms',
        'f\'{errors["tip_max_m"] * 1e6:.4f} mm, rms',
        [SUMMARY + 'test_the_summary_line_gives_the_errors_in_rad_and_mm_and_the_tool_in_mm'],
    ),
    'summary_lost_gaps_only': (
        'prs3_ros/linuxcnc_bridge.py',
        "'lost': st.lost_index_gaps + st.lost_overruns,",
        "'lost': st.lost_index_gaps,",
        [SUMMARY + 'test_the_counts_report_each_loss_and_each_drop_apart'],
    ),
    'refusals_stale_reason': (
        'prs3_ros/linuxcnc_bridge.py',
        "if self.count and 'goal_rejected' in values:",
        "if 'goal_rejected' in values:",
        [SUMMARY + 'test_a_reason_heard_before_the_program_is_not_given_for_later_refusals'],
    ),
    'finish_refused_exit_1': (
        'prs3_ros/linuxcnc_bridge.py',
        '                EXIT_NOT_FOLLOWED,\n            )',
        '                EXIT_FAILED,\n            )',
        [SUMMARY + 'test_a_program_whose_goals_the_node_refused_ends_with_exit_code_3'],
    ),
    'finish_refused_ignored_when_unheard_none': (
        'prs3_ros/linuxcnc_bridge.py',
        'if self.refusals.heard else None',
        'if self.refusals.heard else 0',
        [SUMMARY + 'test_a_program_followed_ends_with_0_and_one_linuxcnc_failed_with_1'],
    ),
    'tool_length_key_wrong': (
        'prs3_ros/linuxcnc_bridge.py',
        "params.get('machine.tool_length_m', DEFAULT_TOOL_LENGTH_M)",
        "params.get('tool_length_m', DEFAULT_TOOL_LENGTH_M)",
        [SUMMARY + 'test_the_head_mode_tip_is_measured_at_the_configs_tool'],
    ),
    'diag_late_ok': (
        'prs3_ros/linuxcnc_bridge.py',
        "            level, message = WARN, f'{state}: {self.late_dropped} late samples not publ"
        "ished'",
        "            level, message = OK, f'{state}: {self.late_dropped} late samples not publis"
        "hed'",
        [SUMMARY + 'test_diagnostics_warn_of_late_samples_and_say_how_many'],
    ),
    'check_period_override_ignored': (
        'prs3_ros/linuxcnc_bridge.py',
        '        period = args.period_s\n',
        '',
        [
            SUMMARY
            + 'test_the_period_argument_overrides_the_ini_and_the_delay_may_be_half_a_second',
        ],
    ),
    'check_compensate_without_program': (
        'prs3_ros/linuxcnc_bridge.py',
        "        if args.program is None:\n            raise ConfigError(\n                '--co"
        'mpensate needs',
        "        if False:\n            raise ConfigError(\n                '--compensate needs",
        [SUMMARY + 'test_compensation_needs_a_program_to_run_the_feeder_beside'],
    ),
    'ini_default_linear_inch': (
        'prs3_ros/linuxcnc_bridge.py',
        "ini.get('TRAJ', 'LINEAR_UNITS', fallback='mm')",
        "ini.get('TRAJ', 'LINEAR_UNITS', fallback='inch')",
        [SUMMARY + 'test_an_ini_without_period_or_units_is_a_1_ms_mm_and_degree_machine'],
    ),
    'offset_lead_sign': (
        'prs3_ros/linuxcnc_bridge.py',
        '            x += (x - last[1]) / dt * horizon',
        '            x -= (x - last[1]) / dt * horizon',
        [SUMMARY + 'test_with_a_lead_the_offset_of_a_ramp_is_fed_where_the_ramp_will_be'],
    ),
    'offset_lead_no_age': (
        'prs3_ros/linuxcnc_bridge.py',
        'horizon = (self.get_clock().now().nanoseconds - stamp) * 1e-9 + lead',
        'horizon = lead',
        [SUMMARY + 'test_with_a_lead_the_offset_of_a_ramp_is_fed_where_the_ramp_will_be'],
    ),
    'lim_causal_lag_6': (
        'linuxcnc/limits.py',
        'return abs(step_m_s2) ** 3 / (3.0 * jerk_m_s3**2)',
        'return abs(step_m_s2) ** 3 / (6.0 * jerk_m_s3**2)',
        [
            LIMITS
            + 'test_the_jerk_lag_is_what_a_jerk_limited_follower_trails_an_acceleration_step_by',
        ],
    ),
    'lim_inverse_is_jacobian': (
        'linuxcnc/limits.py',
        'lag_k = max(lag_k, float(np.linalg.norm((inv @ lags)[:2])))',
        'lag_k = max(lag_k, float(np.linalg.norm((jac @ lags)[:2])))',
        [LIMITS + 'test_an_a_b_acceleration_step_at_its_limit_lags_0_01_mm_at_the_tool_tip'],
    ),
    'lim_tilt_budget_times_tool': (
        'linuxcnc/limits.py',
        'tilt_budget = TIP_BUDGET_M / 0.12',
        'tilt_budget = TIP_BUDGET_M * 0.12',
        [LIMITS + 'test_an_a_b_acceleration_step_at_its_limit_lags_0_01_mm_at_the_tool_tip'],
    ),
    'lim_z_margin_sign': (
        'linuxcnc/limits.py',
        'z_range_m=(lo - z0 + Z_MARGIN_M, hi - z0 - Z_MARGIN_M)',
        'z_range_m=(lo - z0 - Z_MARGIN_M, hi - z0 - Z_MARGIN_M)',
        [LIMITS + 'test_the_z_range_ends_5_mm_before_the_first_slider_meets_a_stroke_end'],
    ),
    'lim_coupling_no_lever': (
        'linuxcnc/limits.py',
        '        return -np.array([x + lever[0], y + lever[1]])',
        '        return -np.array([x, y])',
        [LIMITS + 'test_holding_the_tip_through_a_full_rate_a_b_move_takes_this_x_y_speed'],
    ),
    'lim_no_jdot': (
        'linuxcnc/limits.py',
        'terms.append((jac @ np.array([sa, sb, 0.0]), jdot @ qd))',
        'terms.append((jac @ np.array([sa, sb, 0.0]), 0.0 * (jdot @ qd)))',
        [LIMITS + 'test_the_slider_acceleration_at_the_a_b_limits_includes_the_velocity_term'],
    ),
    'lim_acc_cap_not_applied': (
        'linuxcnc/limits.py',
        '    if a_tilt > a_share:\n        a_tilt = a_share\n',
        '    if False:\n        a_tilt = a_share\n',
        [LIMITS + 'test_a_slider_acceleration_share_that_binds_lowers_the_a_b_acceleration_to_it'],
    ),
    'lim_share_scales_the_velocity_term': (
        'linuxcnc/limits.py',
        '        a_tilt = a_share\n',
        '        a_tilt *= share / float(np.max(np.abs(g * a_tilt + c)))\n',
        [LIMITS + 'test_where_the_share_binds_the_sliders_stay_within_it_at_full_a_b_speed'],
    ),
    'bound_tip_by_tilt_gain': (
        'bench/replay.py',
        'float(np.linalg.norm(tip_g @ lag))',
        'float(np.linalg.norm(tilt_g @ lag))',
        [JUDGE + 'test_a_steps_bound_is_the_time_optimal_followers_lag_mapped_with_its_sign'],
    ),
    'runs_gap_from_chain_first': (
        'bench/replay.py',
        'b[0] - chains[-1][-1][0] <= RUN_GAP_S',
        'b[0] - chains[-1][0][0] <= RUN_GAP_S',
        [JUDGE + 'test_a_run_chains_transitions_each_within_the_gap_of_the_one_before'],
    ),
    'runs_gap_strict': (
        'bench/replay.py',
        'b[0] - chains[-1][-1][0] <= RUN_GAP_S',
        'b[0] - chains[-1][-1][0] < RUN_GAP_S',
        [JUDGE + 'test_a_run_chains_transitions_each_within_the_gap_of_the_one_before'],
    ),
    'runs_own_bound_first': (
        'bench/replay.py',
        'return max(max(b[column] for b in chain), follower)',
        'return max(chain[0][column], follower)',
        [JUDGE + 'test_a_run_chains_transitions_each_within_the_gap_of_the_one_before'],
    ),
    'runs_kinds_first': (
        'bench/replay.py',
        "kinds = ', '.join(dict.fromkeys(b[1] for b in chain))",
        'kinds = chain[0][1]',
        [JUDGE + 'test_a_run_chains_transitions_each_within_the_gap_of_the_one_before'],
    ),
    'runs_group_tip_first': (
        'bench/replay.py',
        'else max(out[i][4] for i in group)',
        'else out[group[0]][4]',
        [JUDGE + 'test_overlapping_runs_share_the_largest_tip_bound_too'],
    ),
    'judge_worst_first': (
        'bench/replay.py',
        'worst = max(ratios, key=lambda e: e[2] / e[3], default=None)',
        'worst = ratios[0] if ratios else None',
        [JUDGE + 'test_the_runs_verdict_takes_twice_the_bound_and_names_the_worst_ratio'],
    ),
    'judge_no_late_cycles': (
        'bench/replay.py',
        'late_cycles = dict(late, late_every=LATE_EVERY)',
        'late_cycles = dict(late)',
        [JUDGE + 'test_the_judge_replays_the_five_runs_its_docstring_names'],
    ),
    'judge_limits_first_two_runs': (
        'bench/replay.py',
        '        for label, r in runs\n        for k, v in r.use.items()',
        '        for label, r in runs[:2]\n        for k, v in r.use.items()',
        [JUDGE + 'test_a_limit_exceeded_or_no_rest_in_any_run_is_a_miss_that_names_it'],
    ),
    'judge_limits_no_jerk': (
        'bench/replay.py',
        "if k in ('v', 'a', 'j') and v > 1 + 1e-9",
        "if k in ('v', 'a') and v > 1 + 1e-9",
        [JUDGE + 'test_a_limit_exceeded_or_no_rest_in_any_run_is_a_miss_that_names_it'],
    ),
    'judge_rest_dropped': (
        'bench/replay.py',
        "    bad += [f'{label}: not at rest on the end' for label, r in runs if not r.at_rest]\n",
        '',
        [JUDGE + 'test_a_limit_exceeded_or_no_rest_in_any_run_is_a_miss_that_names_it'],
    ),
    'main_exit_zero': (
        'bench/replay.py',
        '    return 1 if missed else 0\n',
        '    return 0\n',
        [JUDGE + 'test_the_judges_exit_code_is_1_where_an_aim_is_missed'],
    ),
    'events_one_period_early': (
        'bench/replay.py',
        '        t = (s + 1) * p\n',
        '        t = s * p\n',
        [
            JUDGE
            + 'test_transitions_are_found_at_the_switches_of_the_acceleration_with_their_kinds',
        ],
    ),
    'rapid_back_through_rest': (
        'bench/replay.py',
        'while begin > 0 and speed[begin - 1] < speed[begin]:',
        'while begin > 0 and speed[begin - 1] <= speed[begin]:',
        [JUDGE + 'test_in_a_program_ending_in_a_rapid_only_the_last_moves_transitions_are_rapid'],
    ),
    'rapid_g30_forgotten': (
        'bench/replay.py',
        'HOME_CODES = {28, 30}',
        'HOME_CODES = {28}',
        [JUDGE + 'test_the_home_and_setting_codes_are_read_as_linuxcnc_runs_them'],
    ),
    'rapid_g52_moves': (
        'bench/replay.py',
        'SETTING_CODES = {10, 43.1, 52, 92}',
        'SETTING_CODES = {10, 92}',
        [JUDGE + 'test_the_home_and_setting_codes_are_read_as_linuxcnc_runs_them'],
    ),
    'event_window_not_cut': (
        'bench/replay.py',
        'end = min(t + EVENT_WINDOW_S, ev_t[i + 1] if i + 1 < len(ev_t) else math.inf)',
        'end = t + EVENT_WINDOW_S',
        [JUDGE + 'test_a_run_is_measured_by_its_largest_error_and_a_transition_until_the_next'],
    ),
    'rp_estop_skipped': (
        'linuxcnc/run_program.py',
        "        self.set_state(linuxcnc.STATE_ESTOP_RESET, 'estop reset')\n",
        '',
        ['test/test_run_program.py'],
    ),
    'rp_home_one_joint': (
        'linuxcnc/run_program.py',
        'self.command.home(-1)',
        'self.command.home(0)',
        ['test/test_run_program.py'],
    ),
    'rp_no_resume': (
        'linuxcnc/run_program.py',
        'self.command.auto(linuxcnc.AUTO_RESUME)',
        'self.command.auto(linuxcnc.AUTO_STEP)',
        ['test/test_run_program.py'],
    ),
    'rp_paused_line': (
        'linuxcnc/run_program.py',
        '{s.current_line + 1}',
        '{s.current_line}',
        ['test/test_run_program.py'],
    ),
    'rp_error_exit_0': (
        'linuxcnc/run_program.py',
        '        return 1\n    axes',
        '        return 0\n    axes',
        ['test/test_run_program.py'],
    ),
    'rp_operator_error_ignored': (
        'linuxcnc/run_program.py',
        '(linuxcnc.NML_ERROR, linuxcnc.OPERATOR_ERROR)',
        '(linuxcnc.NML_ERROR,)',
        ['test/test_run_program.py'],
    ),
    'rp_no_inpos': (
        'linuxcnc/run_program.py',
        's.queue == 0 and s.inpos',
        's.queue == 0',
        ['test/test_run_program.py'],
    ),
    'rp_program_cwd': (
        'linuxcnc/run_program.py',
        'os.path.abspath(os.path.join(os.path.dirname(runner.ini_path), program))',
        'os.path.abspath(program)',
        ['test/test_run_program.py'],
    ),
    'rp_position_axes': (
        'linuxcnc/run_program.py',
        'actual_position[:5]',
        'actual_position[1:6]',
        ['test/test_run_program.py'],
    ),
    'eo_scale_inverted': (
        'linuxcnc/eoffset_feeder.py',
        'scale = args.count_m / args.linear_unit_m',
        'scale = args.linear_unit_m / args.count_m',
        ['test/test_linuxcnc_scripts.py'],
    ),
    'eo_y_reader': (
        'linuxcnc/eoffset_feeder.py',
        "['axis.y.eoffset-counts']",
        "['axis.x.eoffset-counts']",
        ['test/test_linuxcnc_scripts.py'],
    ),
    'eo_no_zero': (
        'linuxcnc/eoffset_feeder.py',
        "        comp['x-counts'] = 0\n        comp['y-counts'] = 0\n",
        '',
        ['test/test_linuxcnc_scripts.py'],
    ),
    'an_acc_period': (
        'linuxcnc/analyze.py',
        'acc = np.diff(vel, axis=0) / period_s',
        'acc = np.diff(vel, axis=0)',
        ['test/test_linuxcnc_scripts.py'],
    ),
    'rec_partial': (
        'linuxcnc/record.py',
        'if pending and arrivals is not None:',
        'if False:',
        ['test/test_linuxcnc_scripts.py'],
    ),
    'sh_frames_dropped': (
        'launch/spindle_head.launch.py',
        'parameters=[config, frames] if prefix else [config]',
        'parameters=[config]',
        ['test/test_launch_files.py'],
    ),
    'sh_managed_exe': (
        'launch/spindle_head.launch.py',
        "executable='prs3_lifecycle_node' if managed else 'prs3_node'",
        "executable='prs3_node'",
        ['test/test_launch_files.py'],
    ),
    'lx_start_from': (
        'launch/linuxcnc.launch.py',
        "overrides = {'start_from': 'joint_states'}",
        'overrides = {}',
        ['test/test_launch_files.py'],
    ),
    'lx_compensate': (
        'launch/linuxcnc.launch.py',
        "bridge_args.append('--compensate')",
        'pass',
        ['test/test_launch_files.py'],
    ),
    'lx_delay_point': (
        'launch/linuxcnc.launch.py',
        "str(delay if tracking == 'stream' else 0.0)",
        'str(delay)',
        ['test/test_launch_files.py'],
    ),
    'lx_code3_ok': (
        'launch/linuxcnc.launch.py',
        '    code = event.returncode\n    if code != 0:\n        why = {',
        '    code = event.returncode\n    if code not in (0, 3):\n        why = {',
        ['test/test_launch_files.py'],
    ),
    'lx_bridge_handler': (
        'launch/linuxcnc.launch.py',
        'on_exit=_bridge_ended)',
        'on_exit=_failed)',
        ['test/test_launch_files.py'],
    ),
    'lsh_node_fail_exit': (
        'scripts/linuxcnc.sh',
        '      unset "pids[$name]"\n      exit 1',
        '      unset "pids[$name]"\n      exit 0',
        ['test/test_linuxcnc_scripts.py'],
    ),
    'lsh_start_from': (
        'scripts/linuxcnc.sh',
        ' -p start_from:=joint_states',
        ' ',
        ['test/test_linuxcnc_scripts.py'],
    ),
    'lsh_bridge_args': (
        'scripts/linuxcnc.sh',
        '--program "$program" "${bridge_args[@]}"',
        '--program "$program"',
        ['test/test_linuxcnc_scripts.py'],
    ),
    'cal_no_readback': (
        'prs3_ros/calibrate.py',
        '    mechanism_from_params(load_parameters(out))  # the node must load it as it is\n',
        '',
        [
            'test/test_calibrate_cli.py::'
            'test_a_head_the_node_would_refuse_is_an_error_not_a_written_config',
        ],
    ),
    'cal_section_exact_key': (
        'prs3_ros/calibrate.py',
        "k.rstrip('/').endswith(NODE_NAME)]",
        'k == NODE_NAME]',
        [
            'test/test_calibrate_cli.py::'
            'test_the_written_config_replaces_the_heads_section_only_and_keeps_the_others',
        ],
    ),
    'cal_tool_offset_ignored': (
        'prs3_ros/calibrate.py',
        'return tuple(args.tool_offset) if args.tool_offset else settings.tool_offset',
        'return settings.tool_offset',
        [
            'test/test_calibrate_cli.py::'
            'test_tip_measurements_are_planned_simulated_and_fitted_with_the_tool_offset_given',
        ],
    ),
    'cal_fit_tool_for_poses': (
        'prs3_ros/calibrate.py',
        'tool = _tool(args, settings) if (~samples.is_pose).any() else None',
        'tool = _tool(args, settings) if samples.is_pose.any() else None',
        [
            'test/test_calibrate_cli.py::'
            'test_tip_measurements_are_planned_simulated_and_fitted_with_the_tool_offset_given',
        ],
    ),
    'cal_sim_mm_shown_um': (
        'prs3_ros/calibrate.py',
        '{spoiled[v] * 1e3:.2f} mm',
        '{spoiled[v] * 1e6:.2f} mm',
        [
            'test/test_calibrate_cli.py::'
            'test_simulate_reports_its_noise_kind_and_blunders_in_millimetres',
        ],
    ),
    'cal_cmp_text_mm': (
        'prs3_ros/calibrate.py',
        'f\'{v["position_max_m"] * 1e6:.2f} um, \'',
        'f\'{v["position_max_m"] * 1e3:.2f} um, \'',
        [
            'test/test_calibrate_cli.py::'
            'test_compare_over_the_whole_tilt_range_has_nothing_beyond_and_says_micrometres',
        ],
    ),
    'cal_exit_bad_1': (
        'prs3_ros/calibrate.py',
        'EXIT_BAD_INPUT = 2',
        'EXIT_BAD_INPUT = 1',
        ['test/test_calibrate_cli.py::test_a_bad_input_is_exit_code_2_and_one_line_on_stderr'],
    ),
    'cal_param_std_mm': (
        'prs3_ros/calibrate.py',
        '+- {result.std[k] * 1e6:7.2f}',
        '+- {result.std[k] * 1e3:7.2f}',
        [
            'test/test_calibrate_cli.py::'
            'test_the_text_report_has_the_json_reports_figures_in_micrometres',
        ],
    ),
    'rt_99_refused': (
        'prs3_ros/realtime.py',
        'if not 1 <= priority <= 99:',
        'if not 1 <= priority < 99:',
        [
            'test/test_realtime.py::'
            'test_the_priority_range_ends_are_granted_and_restore_normal_undoes_it',
        ],
    ),
    'rt_mcl_future_dropped': (
        'prs3_ros/realtime.py',
        'libc.mlockall(_MCL_CURRENT | _MCL_FUTURE)',
        'libc.mlockall(_MCL_CURRENT)',
        ['test/test_realtime.py::test_memory_allocated_after_the_lock_is_locked_too'],
    ),
    'rt_mlock_refusal_unreported': (
        'prs3_ros/realtime.py',
        '            if why is not None:\n                problems.append(why)\n',
        '',
        ['test/test_realtime.py::test_a_refused_memory_lock_is_reported'],
    ),
    'sig_flag_not_set': (
        'prs3_ros/signals.py',
        'def _on_signal(signum, frame) -> None:\n    STOP.set()\n',
        'def _on_signal(signum, frame) -> None:\n',
        ['test/test_runtime_start.py::test_a_signal_sets_the_stop_flag_and_raises_nothing'],
    ),
    'rt_params_file_last_index': (
        'prs3_ros/runtime.py',
        'if i + 1 >= len(args):',
        'if i + 1 > len(args):',
        [
            'test/test_runtime_start.py::'
            'test_every_params_file_is_checked_and_a_missing_path_is_a_config_error',
        ],
    ),
    'rt_on_stop_inverted': (
        'prs3_ros/runtime.py',
        'if on_stop is not None and stop.is_set() and rclpy.ok():',
        'if on_stop is not None and not stop.is_set() and rclpy.ok():',
        [
            'test/test_runtime_start.py::'
            'test_run_ends_on_until_of_its_node_without_on_stop_and_shuts_rclpy_down',
            'test/test_runtime_start.py::'
            'test_run_ends_on_sigterm_with_on_stop_while_rclpy_is_up',
        ],
    ),
    'rt_no_gc_freeze': (
        'prs3_ros/runtime.py',
        '        gc.collect()\n        gc.freeze()\n',
        '        gc.collect()\n',
        [
            'test/test_runtime_start.py::'
            'test_run_ends_on_until_of_its_node_without_on_stop_and_shuts_rclpy_down',
        ],
    ),
    'entry_node_no_catch': (
        'prs3_ros/entry.py',
        '    """Run ``prs3_node``."""\n    catch_signals()\n',
        '    """Run ``prs3_node``."""\n',
        [
            'test/test_runtime_start.py::'
            'test_each_entry_point_catches_the_signals_then_runs_its_own_executable',
        ],
    ),
    'spin_watcher_never_ends_a_slice': (
        'prs3_ros/runtime.py',
        '            future.set_result(True)\n',
        '            pass\n',
        [
            'test/test_runtime_spin.py::'
            'test_the_loop_ends_while_a_timers_callbacks_overrun_its_period',
        ],
    ),
    'bench_acc_over_vel_limit': (
        'bench/linuxcnc.py',
        'a = np.max(np.abs(acc) / np.array(limits.max_acceleration), axis=0)',
        'a = np.max(np.abs(acc) / np.array(limits.max_velocity), axis=0)',
        [
            'test/test_bench_figures.py::'
            'test_the_slider_ratios_are_each_derivative_over_its_own_limit_of_its_own_joint',
        ],
    ),
    'bench_steady_no_300ms': (
        'bench/linuxcnc.py',
        'out |= (p_ns >= a - 5_000_000) & (p_ns <= b + 300_000_000)',
        'out |= (p_ns >= a - 5_000_000) & (p_ns <= b)',
        [
            'test/test_bench_figures.py::'
            'test_clean_leaves_out_the_stalls_and_steady_also_the_holes_and_the_late_cycles',
        ],
    ),
    'bench_hole_30ms': (
        'bench/linuxcnc.py',
        'if b - a > 3_000_000]',
        'if b - a > 30_000_000]',
        [
            'test/test_bench_figures.py::'
            'test_clean_leaves_out_the_stalls_and_steady_also_the_holes_and_the_late_cycles',
        ],
    ),
    'bench_pose_gap_all_stamps': (
        'bench/linuxcnc.py',
        'gaps = np.diff(stamps[inside]) * 1e-9',
        'gaps = np.diff(stamps) * 1e-9',
        [
            'test/test_bench_figures.py::'
            'test_pose_gaps_over_3_ms_are_counted_between_the_first_and_last_sample',
        ],
    ),
    'bench_delay_sign': (
        'bench/linuxcnc.py',
        "samples['stamp_ns'] = samples['stamp_ns'] + round(delay_s * 1e9)",
        "samples['stamp_ns'] = samples['stamp_ns'] - round(delay_s * 1e9)",
        [
            'test/test_bench_figures.py::'
            'test_with_a_delay_the_setpoints_are_the_ones_that_much_earlier',
        ],
    ),
    'bench_end_at_rest_first': (
        'bench/linuxcnc.py',
        "'end_at_rest': max(map(abs, final[2])) == 0.0,",
        "'end_at_rest': max(map(abs, joints[0][2])) == 0.0,",
        [
            'test/test_bench_figures.py::'
            'test_the_stream_end_is_the_last_commands_distance_and_its_rest',
        ],
    ),
    'bench_row_lost_late_swapped': (
        'bench/linuxcnc.py',
        '{s["samples"]} / {s["lost"]} / {s["late_dropped"]}',
        '{s["samples"]} / {s["late_dropped"]} / {s["lost"]}',
        ['test/test_bench_figures.py::test_a_table_row_has_every_figure_in_its_column'],
    ),
    'bench_node_late_1_period': (
        'bench/node.py',
        "'late': int(np.sum(gaps > 1.5 / rate_hz)),",
        "'late': int(np.sum(gaps > 1.0 / rate_hz)),",
        [
            'test/test_bench_figures.py::'
            'test_over_dds_counts_a_period_over_1_5_as_late_and_takes_the_last_own_figures',
        ],
    ),
    'bench_node_own_first': (
        'bench/node.py',
        "own = [d[3] for d in diags if 'compute_p99_us' in d[3]][-1]",
        "own = [d[3] for d in diags if 'compute_p99_us' in d[3]][0]",
        [
            'test/test_bench_figures.py::'
            'test_over_dds_counts_a_period_over_1_5_as_late_and_takes_the_last_own_figures',
        ],
    ),
    'bench_flood_longest_seconds': (
        'bench/node.py',
        "'longest_periods': float(gaps.max() * rate_hz) if gaps.size else float('nan'),",
        "'longest_periods': float(gaps.max()) if gaps.size else float('nan'),",
        [
            'test/test_bench_figures.py::'
            'test_the_flood_counts_the_cycles_inside_it_its_longest_period_and_the_misses',
        ],
    ),
    'bench_flood_missed_total': (
        'bench/node.py',
        "'missed': int(loop.get('missed_cycles', 0)) - before,",
        "'missed': int(loop.get('missed_cycles', 0)),",
        [
            'test/test_bench_figures.py::'
            'test_the_flood_counts_the_cycles_inside_it_its_longest_period_and_the_misses',
        ],
    ),
    'bench_floor_ratio_no_plus1': (
        'bench/node.py',
        "late_ratio = (node['late'] + 1) / (floor['late'] + 1)",
        "late_ratio = node['late'] / max(1, floor['late'])",
        [
            'test/test_bench_figures.py::'
            'test_the_floor_comparison_gives_the_ratios_and_late_cycles_plus_one',
        ],
    ),
    'analysis_text_x_column_shows_y': (
        'prs3_ros/analysis.py',
        'f\'+-{row["range_deg"]:>3} deg | {fmt(g["x_max_mm"], "10.4f")} \'',
        'f\'+-{row["range_deg"]:>3} deg | {fmt(g["y_max_mm"], "10.4f")} \'',
        ['test/test_analysis_cli.py'],
    ),
    'analysis_text_table_names_swapped': (
        'prs3_ros/analysis.py',
        "{'pm1': 'PM I (Table 3)', 'pm2': 'PM II (Table 5)'}",
        "{'pm1': 'PM II (Table 5)', 'pm2': 'PM I (Table 3)'}",
        ['test/test_analysis_cli.py'],
    ),
    'analysis_ws_z_ignored': (
        'prs3_ros/analysis.py',
        'z = mech.home_z if args.z_m is None else args.z_m',
        'z = mech.home_z',
        ['test/test_analysis_cli.py'],
    ),
    'analysis_ws_range_one_axis': (
        'prs3_ros/analysis.py',
        'tilt_max=(limit, limit)',
        'tilt_max=(limit, mech.tilt_max[1])',
        ['test/test_analysis_cli.py'],
    ),
    'analysis_ws_text_fraction_units': (
        'prs3_ros/analysis.py',
        'fmt(public["reachable_fraction"] * 100, ".1f")} % \'',
        'fmt(public["reachable_fraction"], ".1f")} % \'',
        ['test/test_analysis_cli.py'],
    ),
    'analysis_oserror_not_caught': (
        'prs3_ros/analysis.py',
        'except (ValueError, OSError) as exc:',
        'except ValueError as exc:',
        ['test/test_analysis_cli.py'],
    ),
    'analysis_tcp_default_tool': (
        'prs3_ros/analysis.py',
        "{'machine.tool_length_m': 0.12}",
        "{'machine.tool_length_m': 0.1}",
        ['test/test_analysis_cli.py'],
    ),
    'analysis_head_config_ignored': (
        'prs3_ros/analysis.py',
        'params = load_parameters(args.config) if args.config else {}',
        'params = {}',
        ['test/test_analysis_cli.py'],
    ),
    'analysis_plot_fig16_pm1': (
        'prs3_ros/analysis.py',
        "('fig16_pm2_x.png', 'pm2', 0,",
        "('fig16_pm2_x.png', 'pm1', 0,",
        ['test/test_analysis_cli.py'],
    ),
    'analysis_optimizer_psi_bound_narrow': (
        'prs3_ros/analysis.py',
        'bounds=[(-bound, bound), (-bound, bound)]',
        'bounds=[(-0.9 * bound, 0.9 * bound), (-bound, bound)]',
        ['test/test_analysis_cli.py'],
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
