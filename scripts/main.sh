#!/usr/bin/env bash
# The main job: set up, then run the chapter's closed loops over ROS (nonlinear CSTR NMPC
# and distillation-column linear MPC) with bags, plots and KPIs under runs/.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
scripts/setup.sh
. scripts/env.sh
status=0
for scenario in cstr_nmpc distillation_mpc; do
  out="runs/$scenario/$(date -u +%Y%m%d-%H%M%S)"
  python -m chem_apc.ros.scenario_runner "config/$scenario.yaml" --out "$out" || status=1
  ln -sfn "$(basename "$out")" "runs/$scenario/latest"
done
exit $status
