#!/usr/bin/env bash
# Runs the process and launch tests with every core kept busy by a spinning loop (the tests must
# judge by stamps and conditions, never by wall-clock timing). Extra arguments go to pytest;
# STRESS_TESTS names other test files.
source "$(dirname "$0")/env.sh"
# the launch and CLI tests need the package in an ament index (a sourced colcon install, as
# .ci/run builds): without one they skip, and a green run says nothing about them
python -c "from ament_index_python.packages import get_package_share_directory as g; g('prs3_ros')" \
  2>/dev/null || echo "stress: prs3_ros is in no ament index here (source a colcon install of it" \
  "first): the launch and CLI tests will skip" >&2
cores=$(nproc)
pids=()
for _ in $(seq 1 "$cores"); do
  python -c 'while True: pass' &
  pids+=($!)
done
trap 'kill "${pids[@]}" 2>/dev/null' EXIT
echo "stress: $cores busy loops (pids ${pids[*]})"
set +e
python -m pytest ${STRESS_TESTS:-test/test_processes*.py test/test_launch_*.py test/test_cli.py} "$@"
