# Pareto front of the yield/energy reactor (section 3.8): productivity against operating
# cost (energy plus the amortised catalyst), where catalyst is a real trade-off.
# Run: chem_apc_study run config/studies/yield_energy_productivity_cost.yaml
study: pareto
title: "Yield/energy reactor (3.8): productivity against operating cost"
model: yield_energy
executor: inprocess
pareto:
  objectives: [productivity, operating_cost]
  exact_points: 201          # epsilon-constraint grid of the exact front (IPOPT)
  nsga2: {population: 200, generations: 200, seed: 1}
  refine: true               # also report NSGA-II + local IPOPT refinement
  reference_margin: 0.1      # reference = exact nadir + 10 % of the exact front's range
  choose: knee               # or {weights: {productivity: 1, operating_cost: 1}}
