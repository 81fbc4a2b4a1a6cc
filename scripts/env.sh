# Sourced by the other scripts: makes the venv (once) with requirements.txt and the package itself
# (editable, so prs3-analyze, prs3_node and the tools are commands in it), keeps DDS traffic on
# this machine. PRS3_VENV overrides the venv location.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${PRS3_VENV:-$repo/.venv}"
python="${PYTHON:-python3}"
if [ ! -x "$venv/bin/python" ]; then
  echo "setting up $venv (first run, about a minute) ..." >&2
  "$python" -m venv "$venv"
fi
stamp="$venv/.prs3-requirements"
if ! cat "$repo/requirements.txt" "$repo/setup.py" | cmp -s - "$stamp"; then
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$repo/requirements.txt"
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps -e "$repo"
  cat "$repo/requirements.txt" "$repo/setup.py" > "$stamp"
fi
export PATH="$venv/bin:$PATH"
export PYTHONPATH="$repo${PYTHONPATH:+:$PYTHONPATH}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-42}"
export MPLBACKEND=Agg
cd "$repo"
