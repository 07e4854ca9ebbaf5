# A long version of config/distillation_mpc.yaml for the runner signal tests: the run is
# cut short by a signal long before its end.
/column/plant_sim_node:
  ros__parameters:
    model: distillation_column
    mode: lockstep
    lockstep_timeout_s: 10.0
    duration: 100000.0                  # min: long enough to be cut short
    process_noise_std: [0.05, 0.05]
    seed: 2
    setpoint_schedule:
      names: [T_top, T_bottom]
      initial: [0.0, 0.0]
      variables: [T_top, T_bottom]
      times: [10.0, 30.0]
      values: [-1.5, 1.0]

/column/mpc_node:
  ros__parameters:
    model: distillation_column
    controller: linear
    prediction_horizon: 10
    control_horizon: 5
    process_noise: [0.05, 0.05]
    measurement_noise: [0.01, 0.01]
    setpoints: [0.0, 0.0]
    wait_for_setpoints: true            # act only on the published targets
    cv_weights: [10.0, 8.0]
    move_weights: [1.0, 1.0]

scenario_runner:
  ros__parameters:
    timeout_s: 300.0
