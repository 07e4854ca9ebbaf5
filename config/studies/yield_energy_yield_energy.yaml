# Pareto front of the yield/energy reactor (section 3.8): yield fraction against energy,
# the chapter's trade-off with a physically bounded yield.
# Run: chem_apc_study run config/studies/yield_energy_yield_energy.yaml
study: pareto
title: "Yield/energy reactor (3.8): yield fraction against energy"
model: yield_energy
executor: inprocess
pareto:
  objectives: [yield_fraction, energy]
  exact_points: 201
  nsga2: {population: 200, generations: 200, seed: 1}
  refine: true
  reference_margin: 0.1
  choose: knee
