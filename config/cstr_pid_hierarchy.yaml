# The full hierarchy of section 3.1 on the CSTR of section 3.2:
# rto_node (hours) -> mpc_node (the nonlinear MPC, every 0.25 h) -> pid_node (the reactor
# temperature loop, every 0.025 h = 1.5 min) -> plant_sim_node.
# The MPC's model is cstr_rto (T is its MV: the temperature loop's setpoint); the plant is
# cstr_rto_jacket, where T is a state heated by a duty Q that the PID loop manipulates
# (anti-windup by back-calculation: Q saturates at 1000 kW on the way up from 350 K).
# The RTO runs every 30 MPC steps and takes the plant from T = 350 K, F = 2 m3/h to the
# economic optimum, 380 K and 3.81 m3/h (36.0 k$/h, conversion 0.85 active).
# Lockstep through every layer: on each MPC step pid_node gives the RTO the measurement
# first and waits for its answer, then the MPC, then answers the plant: the same run twice
# gives the same moves.
/cstr/plant/plant_sim_node:
  ros__parameters:
    model: cstr_rto_jacket
    mode: lockstep
    lockstep_timeout_s: 20.0
    duration: 20.0                         # h: 800 steps of 1.5 min
    initial_state: [380.73, 146.29, 472.98, 350.0]
    initial_input: [120.76, 2.0]           # Q [kW] holding 350 K at F = 2 m3/h
    measurement_noise_std: [0.0005, 0.0005, 0.5, 0.5, 0.5, 0.05, 0.0]
    seed: 5

/cstr/pid_node:
  ros__parameters:
    model: cstr_rto_jacket
    plant_prefix: plant/
    loop_setpoints: [T]                    # the MPC's MV T is the loop's setpoint
    loop_measurements: [T]
    loop_outputs: [Q]
    pass_through: [F]
    upper_outputs: [conversion, selectivity, product_rate, byproduct_rate, heating_power]
    upper_every: 10                        # 10 x 1.5 min = the MPC's 0.25 h
    rto_measurement_topic: rto/measurements  # the RTO answers each step first:
    rto_ack_topic: rto/ack                 # deterministic lockstep through every layer
    kp: [230.0]                            # kW/K: closed loop about 3 min
    ti: [2.6]                              # h: the residence time
    u_min: [0.0]
    u_max: [1000.0]

/cstr/mpc_node:
  ros__parameters:
    model: cstr_rto
    controller: nonlinear
    target_source: rto
    wait_for_setpoints: true
    prediction_horizon: 16
    control_horizon: 4
    cv_names: [conversion]                 # the active constraint, held by feedback
    setpoints: [0.85]
    cv_weights: [1.0]
    move_weights: [0.01, 0.01]
    mv_weights: [0.1, 0.1]                 # pull towards the RTO's MV targets
    mv_rate_limits: [5.0, 1.0]             # K and m3/h per 0.25 h
    estimator: bias
    bias_filter: 0.2                       # smooth the analysers' noise out of the bias
    target_tolerance: 0.0                  # solve the steady-state target every step
    initial_move: [350.0, 2.0]

/cstr/rto_node:
  ros__parameters:
    model: cstr_rto
    target_names: [conversion, T, F]       # a CV setpoint and two MV targets
    trigger: period
    period_steps: 30
    measurement_topic: rto/measurements    # from pid_node, before the MPC's
    ack_topic: rto/ack

scenario_runner:
  ros__parameters:
    timeout_s: 600.0
