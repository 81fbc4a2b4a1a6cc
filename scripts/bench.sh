#!/usr/bin/env bash
# Runs the benchmarks in the project's venv and prints their ratios.
source "$(dirname "$0")/env.sh"
python bench/kinematics.py "$@"
if [ -f bench/node.py ]; then python bench/node.py; fi
