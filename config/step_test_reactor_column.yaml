# Plant step test of the reactor + column unit (section 3.9's plant): generalised binary
# noise on both APC moves, uncorrelated, reproducible from the seed; the test backs off an
# MV whenever T_reactor or reflux_ratio comes within 10 % of its range of a limit.
# Identify the bag afterwards:
#   chem_apc_ident runs/step_test/bag --namespace /unit --out ident/ --settling-time 100
/unit/plant_sim_node:
  ros__parameters:
    model: reactor_column
    mode: lockstep
    lockstep_timeout_s: 20.0
    duration: 1200.0                    # min: 1200 steps of 1 min (12 settling times)
    measurement_noise_std: [0.05, 0.005, 0.0005, 0.0005, 0.005, 0.5, 0.01, 0.05]
    seed: 1

/unit/step_test_node:
  ros__parameters:
    model: reactor_column
    test_mvs: [jacket_offset, reflux_offset]
    amplitudes: [2.0, 0.3]              # K, -: +- around the MVs in force at the start
    settling_time: 100.0                # min: mean switching time 33 min, duration 1000 min
    duration: 1200.0
    seed: 11
    watch_cvs: [T_reactor, reflux_ratio]
    cv_margin: 0.1                      # back off within 10 % of a CV's range of a limit

scenario_runner:
  ros__parameters:
    timeout_s: 1500.0
