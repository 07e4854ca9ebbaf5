# The chapter's nonlinear MPC example (section 3.5), closed loop over ROS.
# Start C = 2 kmol/m3, T = 350 K; setpoint C = 5, T = 360 K (the open-loop-unstable
# middle steady state); inlet concentration 10 -> 12 at t = 20 min (step 40). After the
# disturbance the setpoint is unreachable (Q would have to be about -9285 kJ/min): the loop
# settles at the best reachable steady state, Q at its -5000 kJ/min limit.
/cstr/plant_sim_node:
  ros__parameters:
    model: nonlinear_cstr
    mode: lockstep
    lockstep_timeout_s: 10.0
    duration: 50.0                      # min: 100 steps of 0.5 min
    initial_state: [2.0, 350.0]
    initial_input: [0.1, 0.0]
    measurement_noise_std: [0.05, 0.5]  # the chapter's noise, applied to the measurements
    seed: 1
    disturbance_schedule:
      variables: [C_in]
      times: [20.0]
      values: [12.0]

/cstr/mpc_node:
  ros__parameters:
    model: nonlinear_cstr
    controller: nonlinear
    prediction_horizon: 20
    control_horizon: 10
    estimated_disturbances: [C_in]      # the controller estimates C_in from C and T
    measurement_noise: [0.05, 0.5]
    setpoints: [5.0, 360.0]
    target_source: operator             # the setpoint_node owns this controller's targets
    wait_for_setpoints: true            # act only on the setpoint_node's current targets
    cv_weights: [1.0, 78.125]           # = the chapter's raw-unit diag(10, 5) on C/20, T/250

    move_weights: [0.1, 0.25]
    initial_move: [0.1, 0.0]

/cstr/setpoint_node:
  ros__parameters:
    topic: targets/operator             # latched; read by the controller whose source it is
    names: [C, T]
    setpoints: [5.0, 360.0]

scenario_runner:
  ros__parameters:
    timeout_s: 600.0
