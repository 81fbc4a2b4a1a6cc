#!/usr/bin/env bash
# Runs the whole test suite in the project's venv (made on first use). Extra arguments go to pytest.
source "$(dirname "$0")/env.sh"
exec python -m pytest test "$@"
