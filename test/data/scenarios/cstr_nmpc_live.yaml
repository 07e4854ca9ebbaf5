# config/cstr_nmpc.yaml running free, as a live plant does: the plant steps every 0.5 min
# of sim time at a real-time factor of 60 (0.5 s of wall time a step), whatever the
# controller does; no disturbance step. For the operator view's browser test.
/cstr/plant_sim_node:
  ros__parameters:
    model: nonlinear_cstr
    mode: free_running
    real_time_factor: 60.0
    duration: 40.0                      # min: 80 steps, 40 s of wall time
    initial_state: [2.0, 350.0]
    initial_input: [0.1, 0.0]
    measurement_noise_std: [0.05, 0.5]
    seed: 1

/cstr/mpc_node:
  ros__parameters:
    model: nonlinear_cstr
    controller: nonlinear
    prediction_horizon: 20
    control_horizon: 10
    estimated_disturbances: [C_in]
    measurement_noise: [0.05, 0.5]
    setpoints: [5.0, 360.0]
    target_source: operator
    wait_for_setpoints: true
    cv_weights: [1.0, 78.125]
    move_weights: [0.1, 0.25]
    initial_move: [0.1, 0.0]

/cstr/setpoint_node:
  ros__parameters:
    topic: targets/operator
    names: [C, T]
    setpoints: [5.0, 360.0]

scenario_runner:
  ros__parameters:
    timeout_s: 300.0
