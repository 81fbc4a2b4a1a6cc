#!/usr/bin/env bash
# Mutation testing (mutmut 3) of the ROS-free modules, one module at a time, each against the
# in-process tests named for it, in a copy of the tree (the working tree stays untouched).
#   bash scripts/mutation.sh                  # every module named below (kinematics ... calibration)
#   bash scripts/mutation.sh machine kinematics   # some modules
#   MUTMUT_MAX_CHILDREN=1 bash scripts/mutation.sh tracking   # on one core, the other kept free
#   MUTMUT_ONLY='prs3_ros.tracking.xǁStreamTrackerǁ_track__mutmut_*' bash scripts/mutation.sh tracking
#                                             # some functions' mutants only (globs, space-separated);
#                                             # the others count as not checked, not killed
# Prints per module the mutants killed, the survivors scripts/mutation_equivalent.txt explains (as
# equivalent, speed only or inside the margin, each with its reason) and the rest, and writes every
# survivor's diff to mutation-report/<module>.txt (the unexplained ones marked "survived").
here="$(cd "$(dirname "$0")" && pwd)"
source "$here/env.sh"
python -m pip install -q "mutmut>=3.8,<4"
declare -A TESTS=(
  [kinematics]="test/test_kinematics.py test/test_kinematics_edges.py test/test_tcp.py"
  [trajectory]="test/test_trajectory.py test/test_controller.py test/test_five_axis.py"
  [controller]="test/test_controller.py test/test_controller_states.py test/test_five_axis_states.py"
  [five_axis]="test/test_five_axis.py test/test_five_axis_states.py"
  [machine]="test/test_tcp.py test/test_five_axis.py"
  [tracking]="test/test_tracking_fit.py test/test_tracking_units.py test/test_tracking_laws.py test/test_tracking_edges.py
    test/test_tracking.py"
  [calibration]="test/test_calibration_units.py"
  [markers]="test/test_markers.py test/test_markers_edges.py test/test_conversions_edges.py"
  [status]="test/test_status.py test/test_node_values.py"
  [parameters]="test/test_config.py test/test_config_rules.py"
  [config]="test/test_config.py test/test_config_rules.py"
  [conversions]="test/test_conversions.py test/test_conversions_edges.py test/test_markers.py
    test/test_goal_cdr.py"
  [throttle]="test/test_throttle.py"
  [timing]="test/test_realtime.py"
  [clock_sync]="test/test_clock_sync_units.py test/test_clock_sync.py"
  [linuxcnc]="test/test_linuxcnc_units.py test/test_linuxcnc.py test/test_linuxcnc_bridge_read.py
    test/test_sampler_reader.py"
  # GoalStamps' own tests (the last test of the file runs an in-process node)
  [stamps]="test/test_stamps.py::test_stamps_within_the_tolerance_are_used_as_they_are
    test/test_stamps.py::test_the_tolerance_holds_on_both_sides
    test/test_stamps.py::test_a_zero_stamp_takes_its_arrival_later_than_the_previous_goal
    test/test_stamps.py::test_a_stamp_not_later_than_the_previous_is_replaced_and_the_next_one_is_not
    test/test_stamps.py::test_a_stream_on_another_clock_is_mapped_onto_the_nodes
    test/test_stamps.py::test_back_on_the_nodes_clock_the_stamps_are_used_as_they_are_again
    test/test_stamps.py::test_fresh_goal_stamps_know_no_problem_and_learn_on_the_goal_clock
    test/test_stamps.py::test_a_goal_without_a_stamp_is_strictly_later_than_the_one_before_even_at_its_time
    test/test_stamps.py::test_a_foreign_stream_says_once_that_its_offset_is_learned_and_counts_every_goal
    test/test_stamps.py::test_a_re_anchored_stamp_half_the_tolerance_off_is_still_another_clock
    test/test_stamps.py::test_the_goal_that_finds_the_clocks_agreeing_again_keeps_its_stamp"
  # the ROS-free tests only: a forked mutmut worker can hang in an in-process node
  [inbox]="test/test_goal_intake.py::test_the_inbox_hands_over_everything_oldest_first_when_within_its_budget
    test/test_goal_intake.py::test_a_flood_is_thinned_to_the_newest_and_every_drop_counted
    test/test_goal_intake.py::test_an_inbox_needs_a_budget_it_can_hold
    test/test_goal_intake.py::test_a_take_within_the_share_defers_nothing_and_a_costlier_one_is_paid_back
    test/test_goal_intake.py::test_without_a_share_every_cycle_takes_goals_in
    test/test_goal_intake.py::test_the_inbox_defaults_and_its_bounds_are_as_documented
    test/test_goal_intake.py::test_exactly_a_takes_worth_is_taken_whole
    test/test_goal_intake.py::test_the_budget_defaults_to_half_a_period_and_takes_a_whole_one
    test/test_goal_intake.py::test_every_costly_take_is_counted_as_a_payback"
)
modules=("$@")
[ ${#modules[@]} -gt 0 ] || modules=(kinematics trajectory controller five_axis machine tracking
  status parameters config conversions markers calibration throttle inbox clock_sync linuxcnc
  stamps)
report="$PWD/mutation-report"
mkdir -p "$report"
for m in "${modules[@]}"; do
  [ -n "${TESTS[$m]:-}" ] || { echo "no tests named for $m"; exit 2; }
  tree="$report/$m.tree"
  rm -rf "$tree" && mkdir -p "$tree"
  git ls-files -co --exclude-standard | tar cf - -T - | tar xf - -C "$tree"
  {
    printf '\n[mutmut]\nsource_paths=prs3_ros/\nonly_mutate=prs3_ros/%s.py\n' "$m"
    # a forked worker that hangs (seen in DDS after an rclpy test failed) is cut after 4 times
    # its tests' time, not 15: mutation_report.py runs every timeout again in a process of its own
    printf 'timeout_multiplier=4\n'
    printf 'pytest_add_cli_args_test_selection=\n'
    for t in ${TESTS[$m]}; do printf '    %s\n' "$t"; done
    printf 'also_copy=\n    config/\n    linuxcnc/\n'
  } >> "$tree/setup.cfg"
  start=$(date +%s)
  (cd "$tree" && mutmut run ${MUTMUT_MAX_CHILDREN:+--max-children "$MUTMUT_MAX_CHILDREN"} ${MUTMUT_ONLY:-} > "$report/$m.log" 2>&1; mutmut export-cicd-stats > /dev/null 2>&1;
   mutmut results --all true > "$report/$m.results" 2>/dev/null;
   python "$here/mutation_report.py" "$m" "$here/mutation_equivalent.txt" \
     mutants/mutmut-cicd-stats.json "$report/$m.results" "$report/$m.txt" \
     "$(( $(date +%s) - start ))" ${TESTS[$m]})
done
