#!/usr/bin/env bash
# Set up everything chem_apc needs, from the repository's own files; quick when done before.
#   1. .venv with the pinned requirements (reinstalled only when requirements change)
#   2. colcon build of the package into install/
# Source it (". scripts/setup.sh") or call it; scripts/main.sh and scripts/test.sh call it.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
PYTHON=${PYTHON:-python3.11}
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $PYTHON"
  "$PYTHON" -m venv .venv
fi
touch .venv/COLCON_IGNORE
want=$(cat requirements.txt constraints.txt | sha256sum | cut -d' ' -f1)
if [ "$(cat .venv/.chem_apc_requirements 2>/dev/null)" != "$want" ]; then
  echo "setup: installing pinned requirements into .venv"
  .venv/bin/pip install --quiet --disable-pip-version-check -r requirements.txt -c constraints.txt
  echo "$want" > .venv/.chem_apc_requirements
fi
# Debian's Chromium for the operator view's browser tests (Playwright drives /usr/bin/chromium;
# playwright's own browser download cannot be fetched here). As root, install it once.
if ! command -v chromium > /dev/null 2>&1; then
  if [ "$(id -u)" = 0 ]; then
    echo "setup: installing Debian's chromium (browser tests)"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium > /tmp/chem_apc-apt-chromium.txt 2>&1 \
      || { cat /tmp/chem_apc-apt-chromium.txt; echo "setup: apt-get install chromium failed" >&2; exit 1; }
    rm -f /tmp/chem_apc-apt-chromium.txt
  else
    echo "setup: chromium is missing and this is not root: run 'apt-get install chromium' as root" >&2
  fi
fi
echo "setup: colcon build"
mkdir -p log
if ! env -u AMENT_PREFIX_PATH .venv/bin/colcon --log-base log build --base-paths . \
    --build-base build --install-base install > log/colcon-build.txt 2>&1; then
  cat log/colcon-build.txt
  echo "setup: colcon build failed" >&2
  exit 1
fi
echo "setup: done"
