# The chapter's linear MPC example (section 3.4), closed loop over ROS: top temperature
# setpoint -1.5 K at 10 min, bottom +1.0 K at 30 min, process noise 0.05 K per step as in
# the chapter. The plant plays the operator's setpoint steps in step with its time: the
# controller sees each change at the step it takes effect, never before.
/column/plant_sim_node:
  ros__parameters:
    model: distillation_column
    mode: lockstep
    lockstep_timeout_s: 10.0
    duration: 50.0                      # min: 50 steps of 1 min
    process_noise_std: [0.05, 0.05]
    seed: 2
    setpoint_schedule:
      topic: targets/schedule           # latched; read by the controller whose source it is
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
    target_source: schedule             # the plant's scenario schedule owns the targets
    wait_for_setpoints: true            # act only on the published targets
    cv_weights: [10.0, 8.0]
    move_weights: [1.0, 1.0]

scenario_runner:
  ros__parameters:
    timeout_s: 300.0
