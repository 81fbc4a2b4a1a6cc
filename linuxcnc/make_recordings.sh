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
# Re-record test/data/linuxcnc/: each program of linuxcnc/programs/ run once on the sim head,
# every servo sample with its arrival time, gzipped, and a JSON beside it saying what made it.
#
#   bash linuxcnc/make_recordings.sh [PROGRAM ...]        (default: the nine programs there)
#
# The reader attaches PRS3_READER_DELAY_S (default 1.5) after the sampler exists, so each
# recording starts with a backlog burst, as a bridge started late would see it.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(dirname "$here")"
dest="$repo/test/data/linuxcnc"
mkdir -p "$dest"
programs=("$@")
[ ${#programs[@]} -gt 0 ] || programs=(cone lines rtcp chamfer steps helix indexing corners pocket)
export PRS3_READER_DELAY_S="${PRS3_READER_DELAY_S:-1.5}"
version="$(dpkg-query -W -f '${Version}' linuxcnc-uspace 2> /dev/null || echo unknown)"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
for name in "${programs[@]}"; do
  program="$here/programs/$name.ngc"
  log="$tmp/$name.log"
  bash "$here/run_sim.sh" "$program" "$tmp/$name.raw.txt" "$tmp/$name.txt" | tee "$log"
  gzip -9 -n -c "$tmp/$name.txt" > "$dest/$name.txt.gz"
  /usr/bin/python3 - "$name" "$program" "$here/prs3_head.ini" "$version" "$log" \
    "$dest/$name.json" "$tmp/$name.txt" << 'EOF'
import configparser, datetime, hashlib, json, os, platform, re, sys

name, program, ini_path, version, log, out, data = sys.argv[1:8]
ini = configparser.ConfigParser(strict=False, inline_comment_prefixes=('#',))
ini.optionxform = str
ini.read(ini_path)
axes = {
    f'AXIS_{a}': {k: float(ini[f'AXIS_{a}'][k]) for k in ini[f'AXIS_{a}']}
    for a in 'XYZAB'
}
text = open(log).read()
up = re.search(r'sampler up ([0-9.]+) s after start \(FIFO depth then (\d+)\), LinuxCNC ran '
               r'([0-9.]+) s', text)
ran = re.search(r'ran in ([0-9.]+) s', text)
lines = sum(1 for _ in open(data))
meta = {
    'what': 'halsampler -t output of linuxcnc/prs3_sampler.hal, one line per servo period, '
            'each prefixed with the reader\'s time.monotonic() at arrival and a tab: '
            '"<arrival_s>\\t<index> <X> <Y> <Z> <A> <B> <overruns>" (mm, degrees)',
    'program': f'linuxcnc/programs/{name}.ngc',
    'program_sha256': hashlib.sha256(open(program, 'rb').read()).hexdigest(),
    'ini': 'linuxcnc/prs3_head.ini',
    'servo_period_s': int(ini['EMCMOT']['SERVO_PERIOD']) * 1e-9,
    'axes': axes,
    'linuxcnc_version': version,
    'kernel': platform.release(),
    'realtime': False,
    'date_utc': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
    'reader': 'linuxcnc/record.py: stdbuf -oL halsampler -t, os.read chunks, '
              'time.monotonic() per chunk',
    'reader_delay_s': float(os.environ.get('PRS3_READER_DELAY_S', '0')),
    'lines': lines,
    'program_run_s': float(ran.group(1)) if ran else None,
    'sampler_up_after_start_s': float(up.group(1)) if up else None,
    'linuxcnc_total_s': float(up.group(3)) if up else None,
}
with open(out, 'w') as f:
    json.dump(meta, f, indent=2)
    f.write('\n')
EOF
  ls -l "$dest/$name.txt.gz"
done
