#!/usr/bin/env bash
# The main job: the spindle-head node, fed by the mock CNC's circular tilt sweep, printing the
# compensated joint commands and the predicted parasitic offsets live.
#   bash scripts/demo.sh [SECONDS] [CONFIG] [PATTERN]     (defaults: 20, config/pm1.yaml, circle; 0 s = until Ctrl-C)
source "$(dirname "$0")/env.sh"
seconds="${1:-20}"
config="${2:-config/pm1.yaml}"
pattern="${3:-circle}"
logdir="$(mktemp -d)"
pids=()
cleanup() { for p in "${pids[@]}"; do kill -INT "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; }
trap cleanup EXIT INT TERM
echo "prs3 demo: $config, mock CNC pattern '$pattern', ROS_DOMAIN_ID=$ROS_DOMAIN_ID (localhost only); logs in $logdir"
python -m prs3_ros.node --ros-args --params-file "$config" > "$logdir/node.log" 2>&1 &
pids+=($!)
python -m prs3_ros.mock_cnc --config "$config" --pattern "$pattern" --rate-hz 200 --amplitude-rad 0.2 \
  --period-s 4 --malformed-every 400 --wait-for-subscriber > "$logdir/mock_cnc.log" 2>&1 &
pids+=($!)
echo "one line every 0.2 s: commanded sliders, their velocities, parasitic x/y/phi the CNC must subtract, /diagnostics"
python -m prs3_ros.monitor --every 100 --duration-s "$seconds"
