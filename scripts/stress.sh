#!/usr/bin/env bash
# Runs the process and launch tests with every core kept busy by a spinning loop (the tests must
# judge by stamps and conditions, never by wall-clock timing). Extra arguments go to pytest;
# STRESS_TESTS names other test files.
source "$(dirname "$0")/env.sh"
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
