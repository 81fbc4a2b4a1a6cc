#!/usr/bin/env bash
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
#
# The LinuxCNC chain on the pip-only path (no colcon install): the node, the mock drive and the
# bridge, which runs LinuxCNC's sim machine with the program and ends with it.
#   bash scripts/linuxcnc.sh PROGRAM.ngc [CONFIG.yaml] [-- BRIDGE OPTIONS...]
#     (default config/pm1.yaml: head programs; rtcp.ngc and chamfer.ngc need config/pm1_xy.yaml;
#      bridge options e.g. --compensate, --record run.npz)
# Exits with the bridge's code (0: the program ran) after its summary line; non-zero with the
# failing process's last words when the node, the drive or the bridge fails (3: the program ran,
# but the node refused some of its goals, as beyond the head's reach). ROS_DOMAIN_ID is
# honoured (42 by default, from scripts/env.sh). LinuxCNC must be installed
# (apt-get install --no-install-recommends linuxcnc-uspace).
set -euo pipefail
if [ $# -lt 1 ]; then
  echo "usage: $0 PROGRAM.ngc [CONFIG.yaml] [-- BRIDGE OPTIONS...]" >&2
  exit 2
fi
# paths as the caller means them: env.sh changes to the repository
program="$(realpath -m -- "$1")"
shift
config=""
if [ $# -gt 0 ] && [ "$1" != "--" ]; then
  config="$(realpath -m -- "$1")"
  shift
fi
[ "${1:-}" = "--" ] && shift
bridge_args=("$@")
if [ ! -r "$program" ] || [ -d "$program" ]; then
  echo "prs3 linuxcnc: error: program $program: not a readable file" >&2
  exit 2
fi
source "$(dirname "$0")/env.sh"
config="${config:-$PWD/config/pm1.yaml}"
logdir="$(mktemp -d /tmp/prs3_linuxcnc_logs.XXXXXX)"
names=(node mock_drive bridge)
declare -A pids=()
cleanup() {
  local rc=$?
  # the bridge first (it stops LinuxCNC), then the rest; KILL what is left after 10 s
  for name in bridge node mock_drive; do
    [ -n "${pids[$name]:-}" ] && kill -TERM "${pids[$name]}" 2>/dev/null || true
  done
  for _ in $(seq 100); do
    alive=0; for p in "${pids[@]}"; do kill -0 "$p" 2>/dev/null && alive=1; done
    [ "$alive" = 0 ] && break; sleep 0.1
  done
  for p in "${pids[@]}"; do kill -KILL "$p" 2>/dev/null || true; done
  if [ "$rc" = 0 ] || [ "${PRS3_KEEP_LOGS:-0}" != 1 ]; then rm -rf "$logdir"; fi
  exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT TERM
echo "prs3 linuxcnc: $program with $config, ROS_DOMAIN_ID=$ROS_DOMAIN_ID (localhost only)"
python -m prs3_ros.node --ros-args --params-file "$config" -p start_from:=joint_states \
  > "$logdir/node.log" 2>&1 &
pids[node]=$!
python -m prs3_ros.mock_drive --config "$config" > "$logdir/mock_drive.log" 2>&1 &
pids[mock_drive]=$!
python -m prs3_ros.linuxcnc_bridge --config "$config" --program "$program" "${bridge_args[@]}" \
  > "$logdir/bridge.log" 2>&1 &
pids[bridge]=$!
# the first process to end decides: the bridge at the end of the program, or a failure
while true; do
  wait -n "${pids[@]}" 2>/dev/null || true
  if ! kill -0 "${pids[bridge]}" 2>/dev/null; then
    rc=0
    wait "${pids[bridge]}" || rc=$?
    unset 'pids[bridge]'
    if [ "$rc" = 0 ]; then
      grep '^prs3_linuxcnc: ' "$logdir/bridge.log" | tail -n 1
    else
      echo "prs3 linuxcnc: the bridge failed (exit code $rc):" >&2
      grep -v '^\[INFO\]' "$logdir/bridge.log" | tail -n 12 >&2 || true
    fi
    exit "$rc"
  fi
  for name in node mock_drive; do
    if ! kill -0 "${pids[$name]}" 2>/dev/null; then
      rc=0
      wait "${pids[$name]}" || rc=$?
      echo "prs3 linuxcnc: $name stopped (exit code $rc) before the program ended:" >&2
      tail -n 8 "$logdir/$name.log" >&2
      unset "pids[$name]"
      exit 1
    fi
  done
done
