#!/usr/bin/env bash
# Set up, then run the whole test suite (lint, unit, ROS multi-process, install layout).
# Exits non-zero on any failure. Extra arguments go to pytest (e.g. -k nmpc).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
scripts/setup.sh
. scripts/env.sh
ruff check .
ruff format --check .
if [ "$#" = 0 ]; then
  # The unit tests are CPU-bound and independent: two workers (pytest-xdist). The ROS tests
  # run one at a time: they time real processes and share the machine's ports.
  python -m pytest test/unit -n 2 --durations=15
  python -m pytest test --ignore=test/unit --durations=15
else
  python -m pytest test --durations=15 "$@"
fi
if [ "$#" = 0 ]; then
  # Portability: the golden replays again on another torch kernel path (the portable default
  # instead of AVX2/AVX-512) and another BLAS thread count, the test of the test included.
  echo "test: golden replays on a second kernel path (ATEN_CPU_CAPABILITY=default CHEM_APC_BLAS_THREADS=2)"
  ATEN_CPU_CAPABILITY=default CHEM_APC_BLAS_THREADS=2 \
    python -m pytest test/ros/test_bag_regression.py test/unit/test_regression_tolerances.py -q
fi
