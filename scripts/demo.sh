#!/usr/bin/env bash
# The main job: the spindle-head node with a mock drive (it publishes joint_states as a drive does,
# so the node starts where the drive is) and the mock CNC's circular tilt sweep, printing the
# compensated joint commands and the predicted parasitic offsets live.
#   bash scripts/demo.sh [SECONDS] [CONFIG] [PATTERN]     (defaults: 20, config/pm1.yaml, circle; 0 s = until Ctrl-C)
# Exits non-zero, with the failing process's own words, when the node, the drive or the mock dies.
source "$(dirname "$0")/env.sh"
seconds="${1:-20}"
config="${2:-config/pm1.yaml}"
pattern="${3:-circle}"
logdir="$(mktemp -d -t prs3-demo.XXXXXX)"
keep_logs=0
names=(node mock_drive mock_cnc)
declare -A pids=()
# Background jobs of a script ignore SIGINT until they install their own handler, so a process
# still starting would miss it: stop them with SIGTERM, and KILL what is left after 10 s.
cleanup() {
  for p in "${pids[@]}" ${monitor:-}; do kill -TERM "$p" 2>/dev/null || true; done
  for _ in $(seq 100); do
    alive=0; for p in "${pids[@]}" ${monitor:-}; do kill -0 "$p" 2>/dev/null && alive=1; done
    [ "$alive" = 0 ] && break; sleep 0.1
  done
  for p in "${pids[@]}" ${monitor:-}; do kill -KILL "$p" 2>/dev/null || true; done
  if [ "$keep_logs" = 1 ]; then echo "prs3 demo: logs kept in $logdir" >&2; else rm -rf "$logdir"; fi
}
failed() {  # report every process that has died, with its own last words
  keep_logs=1
  sleep 0.5
  for name in "${names[@]}"; do
    [ -n "${pids[$name]:-}" ] || continue  # not started yet
    if ! kill -0 "${pids[$name]}" 2>/dev/null; then
      echo "prs3 demo: $name stopped:" >&2; tail -n 5 "$logdir/$name.log" >&2
    fi
  done
  exit 1
}
trap cleanup EXIT
trap 'exit 130' INT TERM
echo "prs3 demo: $config, mock CNC pattern '$pattern', ROS_DOMAIN_ID=$ROS_DOMAIN_ID (localhost only)"
echo "the mock CNC breaks every 400th goal on purpose (NaN, a wrong frame, an unreachable tilt...): the"
echo "node refuses each with its reason on /diagnostics ('refused N' counts them) and keeps moving"
python -m prs3_ros.node --ros-args --params-file "$config" > "$logdir/node.log" 2>&1 &
pids[node]=$!
python -m prs3_ros.mock_drive --config "$config" > "$logdir/mock_drive.log" 2>&1 &
pids[mock_drive]=$!
# the mock CNC starts streaming once the node commands (it refuses goals while it waits for the
# drive's first joint_states, which on a loaded machine can take a second or two)
for _ in $(seq 300); do
  grep -q "started at the measured joints\|commanding home" "$logdir/node.log" && break
  for name in node mock_drive; do kill -0 "${pids[$name]}" 2>/dev/null || failed; done
  sleep 0.1
done
python -m prs3_ros.mock_cnc --config "$config" --pattern "$pattern" --rate-hz 200 --amplitude-rad 0.2 \
  --period-s 4 --malformed-every 400 --wait-for-subscriber > "$logdir/mock_cnc.log" 2>&1 &
pids[mock_cnc]=$!
echo "one line every 0.2 s: commanded sliders, their velocities, parasitic x/y/phi the CNC must subtract,"
echo "goals refused so far, /diagnostics (a loaded machine may show 'loop WARN: ... cycles late')"
python -m prs3_ros.echo --every 100 --duration-s "$seconds" &
monitor=$!
# the first process to end decides: the monitor at the end of the run, or a failure
while true; do
  wait -n "${pids[@]}" "$monitor" 2>/dev/null || true
  for name in "${names[@]}"; do kill -0 "${pids[$name]}" 2>/dev/null || failed; done
  if ! kill -0 "$monitor" 2>/dev/null; then
    wait "$monitor"; exit $?
  fi
done
