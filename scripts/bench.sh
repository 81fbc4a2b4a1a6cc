#!/usr/bin/env bash
# Runs the benchmarks in the project's venv and prints their ratios.
source "$(dirname "$0")/env.sh"
python bench/kinematics.py "$@"
python bench/node.py
python bench/stream.py
python bench/calibration.py
