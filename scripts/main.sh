#!/usr/bin/env bash
# The main job: set up, then run over ROS, each with a bag, plots and KPIs under runs/:
# first the full hierarchy (RTO -> nonlinear MPC -> PID temperature loop -> plant on the
# CSTR of section 3.2), then the chapter's two closed loops (nonlinear CSTR NMPC and
# distillation-column linear MPC). Non-zero exit when any of them fails; all run.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
scripts/setup.sh
. scripts/env.sh
status=0
for scenario in cstr_pid_hierarchy cstr_nmpc distillation_mpc; do
  out="runs/$scenario/$(date -u +%Y%m%d-%H%M%S)"
  python -m chem_apc.ros.scenario_runner "config/$scenario.yaml" --out "$out" || status=1
  ln -sfn "$(basename "$out")" "runs/$scenario/latest"
done
exit $status
