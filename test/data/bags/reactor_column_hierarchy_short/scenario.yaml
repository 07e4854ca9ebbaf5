# A short deterministic hierarchy for the golden bag: the reactor + column of section 3.9,
# rto_node -> mpc_node (linear MPC) -> plant_sim_node, in lockstep through the RTO (the
# plant gives the RTO each measurement first and waits for its acknowledgement).
# 40 APC cycles of 1 min; the RTO runs every 10 cycles (5 executions). The plant measures
# its feed rate; at t = 15 min the feed steps from 10 to 12 t/h, and the RTO, taking the
# measured value, re-optimises on that step (beyond its 0.1 t/h tolerance).
/unit/plant_sim_node:
  ros__parameters:
    model: reactor_column
    mode: lockstep
    lockstep_timeout_s: 20.0
    rto_measurement_topic: rto/measurements
    rto_ack_topic: rto/ack
    rto_ack_timeout_s: 20.0
    duration: 40.0                      # min: 40 APC cycles of 1 min
    initial_state: [370.0, 3.5]
    initial_input: [0.0, 0.0]
    measurement_noise_std: [0.05, 0.005, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    seed: 4
    measured_disturbances: [feed_rate]
    disturbance_schedule:
      variables: [feed_rate]
      times: [15.0]
      kinds: [step]
      values: [12.0]
      durations: [0.0]

/unit/rto_node:
  ros__parameters:
    model: reactor_column
    target_names: [T_reactor, reflux_ratio]
    max_target_move: [2.0, 0.2]
    trigger: period
    period_steps: 10
    measurement_topic: rto/measurements
    ack_topic: rto/ack
    measured_disturbances: [feed_rate]
    disturbance_tolerance: [0.1]        # t/h

/unit/mpc_node:
  ros__parameters:
    model: reactor_column
    controller: linear
    target_source: rto
    wait_for_setpoints: true
    prediction_horizon: 10
    control_horizon: 5
    cv_names: [T_reactor, reflux_ratio]
    setpoints: [370.0, 3.5]
    cv_weights: [1.0, 1.0]
    move_weights: [0.1, 0.1]
    measurement_noise: [0.05, 0.005, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01]

scenario_runner:
  ros__parameters:
    timeout_s: 300.0
