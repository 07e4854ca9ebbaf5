"""Studies on the model core: sensitivity sweeps of the economic optimum and Pareto fronts.

- :mod:`chem_apc.studies.sweep`: the optimum against one parameter, price or disturbance;
- :mod:`chem_apc.studies.pareto`: NSGA-II, NSGA-II + IPOPT and the exact front of two
  declared objectives, compared by hypervolume (:mod:`chem_apc.studies.hypervolume`);
- :mod:`chem_apc.studies.spec`: study YAML files; :mod:`chem_apc.studies.cli`: the
  ``chem_apc_study`` command.

Every study hands its solves to one executor (:mod:`chem_apc.optimization.executor`).
See docs/studies.md.
"""
