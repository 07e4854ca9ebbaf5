# The chapter's CSTR online optimisation (section 3.2) as a hierarchy over ROS:
# rto_node -> mpc_node (nonlinear MPC, targets from the RTO) -> plant_sim_node.
# The plant's kinetics differ from the RTO's and the MPC's model (A1 x 0.7, A2 x 0.9): the
# plant's optimum is F = 2.52 m3/h at 380 K (17.45 k$/h, conversion 0.879); the unadapted
# RTO's optimum (conversion 0.85 at 380 K) would cost the plant 6.5 % of that.
# The RTO runs at each steady state the detector finds (at most every 30 steps): it first
# estimates A1 and A2 from the window's mean conversion and selectivity (two-step
# adaptation), then optimises. The MPC holds the plant where it starts until the first
# targets, then tracks conversion as a CV setpoint, with T and F as MV targets.
/cstr/plant_sim_node:
  ros__parameters:
    model: cstr_rto
    mode: lockstep
    lockstep_timeout_s: 20.0
    rto_measurement_topic: rto/measurements  # the RTO answers each step first:
    rto_ack_topic: rto/ack                # deterministic lockstep (plant_sim_node)
    duration: 40.0                        # h: 160 steps of 0.25 h
    initial_state: [418.93, 112.68, 468.39]  # the plant's steady state at T = 350 K, F = 2
    initial_input: [350.0, 2.0]
    measurement_noise_std: [0.0005, 0.0005, 0.5, 0.5, 0.05]
    seed: 1
    model_parameters:
      A1: 8.4e9                           # 0.7 x the model's 1.2e10 1/h
      A2: 3.15e9                          # 0.9 x the model's 3.5e9 1/h

/cstr/rto_node:
  ros__parameters:
    model: cstr_rto
    target_names: [conversion, T, F]      # a CV setpoint and two MV targets
    trigger: steady_state                 # adapt and optimise at each steady state,
    min_steps_between: 30                 # at most every 30 control cycles
    estimated_parameters: [A1, A2]
    estimation_outputs: [conversion, selectivity]
    estimation_sigma: [0.001, 0.001]
    ss_noise_floor: [2.5e-7, 2.5e-7]     # the analysers' noise variance (0.0005^2)
    ss_max_drift: [0.002, 0.002]
    ss_window: 20
    ss_lambda2: 0.2                       # (the default) fast forgetting: small noise, big moves
    ss_lambda3: 0.2
    measurement_topic: rto/measurements  # from the plant, before the MPC's
    ack_topic: rto/ack

/cstr/mpc_node:
  ros__parameters:
    model: cstr_rto
    controller: nonlinear
    target_source: rto
    wait_for_setpoints: true
    prediction_horizon: 16
    control_horizon: 4
    cv_names: [conversion]
    setpoints: [0.85]
    cv_weights: [1.0]
    move_weights: [0.01, 0.01]
    mv_weights: [0.1, 0.1]                # pull towards the RTO's MV targets
    estimator: bias
    bias_filter: 0.2
    initial_move: [350.0, 2.0]

scenario_runner:
  ros__parameters:
    timeout_s: 600.0
