# The NMPC on the plant block of config/cstr_rl.yaml (identical, checked by
# test/ros/test_rl_policy_node.py): the oracle the PPO policy is measured against
# (chem_apc.learning.evaluate.CSTR_MPC_CONFIG).
/cstr/plant_sim_node:
  ros__parameters:
    model: rl_cstr
    mode: lockstep
    lockstep_timeout_s: 10.0
    duration: 60.0                      # min: 120 steps of 0.5 min
    initial_state: [6.78]
    initial_input: [0.1, 350.0]
    measurement_noise_std: [0.05, 0.5]
    seed: 1000
    disturbance_schedule:
      variables: [C_in]
      times: [45.0]
      values: [8.5]
    setpoint_schedule:
      topic: targets/schedule           # any subset of a controller's CVs
      names: [C]
      initial: [5.0]
      variables: [C]
      times: [30.0]
      values: [4.5]

/cstr/mpc_node:
  ros__parameters:
    model: rl_cstr
    controller: nonlinear
    nlp_solver: ipopt                   # the full NLP to convergence: the oracle
    prediction_horizon: 20
    control_horizon: 10
    cv_names: [C, T_measured]           # T_measured unweighted: predicted, not tracked; [C] alone builds and moves the same (evaluate.CSTR_MPC_CONFIG)
    setpoints: [5.0, 368.0]
    cv_weights: [1.0, 0.0]
    estimated_disturbances: [C_in]
    measurement_noise: [0.05, 0.5]
    move_weights: [0.1, 0.1]
    mv_upper: [0.15, 375.0]             # T_measured = T: the CV limit is an MV limit here
    target_source: schedule
    wait_for_setpoints: true
    initial_move: [0.1, 350.0]

scenario_runner:
  ros__parameters:
    timeout_s: 600.0
