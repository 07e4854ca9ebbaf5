#!/usr/bin/env bash
# Set up, then run the whole test suite (lint, unit, ROS multi-process, install layout).
# Exits non-zero on any failure. Extra arguments go to pytest (e.g. -k nmpc).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
scripts/setup.sh
. scripts/env.sh
ruff check .
ruff format --check .
python -m pytest test --durations=15 "$@"
