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
# Run one G-code program on the LinuxCNC sim head and record every servo sample.
#
#   bash linuxcnc/run_sim.sh PROGRAM.ngc OUT.txt [ARRIVALS.txt]
#
# Starts LinuxCNC headless with linuxcnc/prs3_head.ini (as the unprivileged user $PRS3_CNC_USER,
# default prs3cnc, created when this runs as root: LinuxCNC refuses to run as root), then
# `halsampler -t` through linuxcnc/record.py as the same user. The program starts once the
# reader drains the sampler FIFO. OUT.txt gets halsampler's lines
# (`index X Y Z A B overruns`, mm and degrees), ARRIVALS.txt the same lines with the reader's
# CLOCK_MONOTONIC arrival time and a tab in front. Exit code 0 when the program has run; 1 with
# LinuxCNC's messages on stderr when anything failed. Any readable program path works (it is
# copied into a private run directory with the machine).
#
# Environment: PRS3_CNC_USER, PRS3_TIMEOUT_S (program run time allowed, default 300),
# PRS3_SETTLE_S (rest recorded before and after the program, default 0.3),
# PRS3_PAUSE_S (a program stop, M0/M1/M60, is resumed after this long, default 0.5),
# PRS3_READER_DELAY_S (attach the reader this long after the sampler exists, default 0),
# PRS3_READER (a command to read the samples instead of record.py, given its arguments),
# PRS3_KEEP_RUNDIR=1 (keep the run directory and print its path).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
if [ $# -lt 2 ] || [ $# -gt 3 ]; then
  echo "usage: $0 PROGRAM.ngc OUT.txt [ARRIVALS.txt]" >&2
  exit 2
fi
program="$1"
out="$(realpath -m "$2")"
arrivals="${3:+$(realpath -m "$3")}"
if [ ! -r "$program" ] || [ -d "$program" ]; then
  echo "run_sim: error: program $program: not a readable file" >&2
  exit 2
fi
if ! command -v linuxcnc > /dev/null || ! command -v halsampler > /dev/null; then
  echo "run_sim: error: LinuxCNC is not installed (apt-get install linuxcnc-uspace)" >&2
  exit 2
fi

# ------------------------------------------------------------------ who runs LinuxCNC
as_user=()
if [ "$(id -u)" = 0 ]; then
  user="${PRS3_CNC_USER:-prs3cnc}"
  if ! id -u "$user" > /dev/null 2>&1; then
    useradd --system --create-home --shell /usr/sbin/nologin "$user"
  fi
  # setpriv execs the command as the user (no intermediate process holding the pid)
  as_user=(setpriv --reuid="$user" --regid="$user" --init-groups --)
else
  user="$(id -un)"
fi

# ------------------------------------------------------------------ one LinuxCNC at a time
# LinuxCNC keeps one instance per machine (/tmp/linuxcnc.lock; a second start cleans up the
# first): serialise our runs, and refuse while someone else's LinuxCNC runs.
exec 9> /tmp/prs3_run_sim.lock
chmod 0666 /tmp/prs3_run_sim.lock 2> /dev/null || true
if ! flock -w "${PRS3_LOCK_WAIT_S:-600}" 9; then
  echo "run_sim: error: another run_sim.sh holds /tmp/prs3_run_sim.lock" >&2
  exit 1
fi
if [ -e /tmp/linuxcnc.lock ]; then
  if pgrep -x linuxcncsvr > /dev/null; then
    echo "run_sim: error: another LinuxCNC is running (/tmp/linuxcnc.lock)" >&2
    exit 1
  fi
  rm -f /tmp/linuxcnc.lock  # stale, from a run that was killed
fi

# ------------------------------------------------------------------ a private run directory
rundir="$(mktemp -d /tmp/prs3_cnc.XXXXXX)"
cp "$here/prs3_head.ini" "$here/prs3_sampler.hal" "$here/prs3_head.tbl" "$here/run_program.py" \
  "$rundir/"
cp "$program" "$rundir/program.ngc"
# the program's sibling .ngc files: the subroutines it may call by name (SUBROUTINE_PATH)
mkdir "$rundir/subroutines"
find "$(dirname "$(realpath "$program")")" -maxdepth 1 -type f -name '*.ngc' -readable \
  -exec cp -t "$rundir/subroutines/" {} +
chown -R "$user:" "$rundir" 2> /dev/null || true
chmod 0755 "$rundir"

cnc_pid=""
rec_pid=""
cleanup() {
  local rc=$?
  [ -n "$rec_pid" ] && kill -TERM "$rec_pid" 2> /dev/null || true
  [ -n "$cnc_pid" ] && kill -TERM "$cnc_pid" 2> /dev/null || true
  [ -n "$cnc_pid" ] && wait "$cnc_pid" 2> /dev/null || true
  [ -n "$rec_pid" ] && wait "$rec_pid" 2> /dev/null || true
  if [ "${PRS3_KEEP_RUNDIR:-0}" = 1 ]; then
    echo "run_sim: run directory kept: $rundir" >&2
  else
    rm -rf "$rundir"
  fi
  exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

user_env=(env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin HOME="$rundir" USER="$user" LOGNAME="$user"
  LANG=C.UTF-8 PRS3_PROGRAM="$rundir/program.ngc" PRS3_WAIT_READER_S=30
  PRS3_TIMEOUT_S="${PRS3_TIMEOUT_S:-300}" PRS3_SETTLE_S="${PRS3_SETTLE_S:-0.3}"
  PRS3_PAUSE_S="${PRS3_PAUSE_S:-0.5}")

t0=$(date +%s.%N)
# -r: LinuxCNC's output to linuxcnc.out (without it, a run without a tty logs to temp files)
(cd "$rundir" && exec "${as_user[@]}" "${user_env[@]}" linuxcnc -r "$rundir/prs3_head.ini" \
  > "$rundir/linuxcnc.out" 2>&1) &
cnc_pid=$!

# wait for the sampler to exist, then attach the reader
depth=""
for _ in $(seq 600); do
  if depth=$("${as_user[@]}" "${user_env[@]}" halcmd getp sampler.0.curr-depth 2> /dev/null); then
    break
  fi
  depth=""
  if ! kill -0 "$cnc_pid" 2> /dev/null; then break; fi
  sleep 0.05
done
t1=$(date +%s.%N)
if [ -z "$depth" ]; then
  echo "run_sim: error: LinuxCNC did not bring up the sampler" >&2
  tail -n 60 "$rundir/linuxcnc.out" >&2 || true
  exit 1
fi
# PRS3_READER_DELAY_S > 0 attaches the reader later: the FIFO then holds a backlog of that many
# seconds of samples, which halsampler delivers in one burst (as a reader started late would)
sleep "${PRS3_READER_DELAY_S:-0}"
rec_args=("$rundir/samples.txt")
[ -n "$arrivals" ] && rec_args+=(--arrivals "$rundir/arrivals.txt")
if [ -n "${PRS3_READER:-}" ]; then
  # another reader (e.g. eoffset_loop.py) runs as the caller, with record.py's arguments; it
  # starts its HAL processes through $PRS3_AS_USER
  # shellcheck disable=SC2086
  PRS3_AS_USER="${as_user[*]}" HOME="$rundir" $PRS3_READER "${rec_args[@]}" \
    > "$rundir/record.out" 2>&1 &
else
  "${as_user[@]}" "${user_env[@]}" /usr/bin/python3 "$here/record.py" "${rec_args[@]}" \
    > "$rundir/record.out" 2>&1 &
fi
rec_pid=$!

cnc_rc=0
wait "$cnc_pid" || cnc_rc=$?
cnc_pid=""
t2=$(date +%s.%N)
# LinuxCNC's shutdown unloads halsampler; give the reader a moment to drain, then stop it
for _ in $(seq 100); do kill -0 "$rec_pid" 2> /dev/null || break; sleep 0.05; done
kill -TERM "$rec_pid" 2> /dev/null || true
rec_rc=0
wait "$rec_pid" || rec_rc=$?
rec_pid=""

grep -h '^run_program:' "$rundir/linuxcnc.out" || true
cat "$rundir/record.out"
if [ "$cnc_rc" != 0 ] || [ "$rec_rc" != 0 ]; then
  echo "run_sim: error: LinuxCNC exit code $cnc_rc, recorder exit code $rec_rc; its output:" >&2
  tail -n 60 "$rundir/linuxcnc.out" >&2 || true
  exit 1
fi
cp "$rundir/samples.txt" "$out"
[ -n "$arrivals" ] && cp "$rundir/arrivals.txt" "$arrivals"
python3 -c "import sys; a, b, c = map(float, sys.argv[1:4]); print(f'run_sim: sampler up \
{b - a:.2f} s after start (FIFO depth then {sys.argv[4]}), LinuxCNC ran {c - a:.2f} s in all; \
$(wc -l < "$out") samples in $out')" "$t0" "$t1" "$t2" "$depth"
