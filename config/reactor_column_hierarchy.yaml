# The chapter's integrated RTO + APC example (section 3.9) over ROS:
# rto_node -> mpc_node (the real linear MPC on the reactor + column model, not the
# chapter's proportional control) -> plant_sim_node.
# The RTO runs every 30 MPC cycles (30 min), with the reactor heat costed: its optimum is
# T_reactor = 373.1 K, reflux ratio = 3.44 (the chapter's, uncosted, sits on the 390 K
# bound). Each execution moves a target by at most 2 K and 0.2 (max_target_move), so the
# plant walks there from the chapter's operating point (370 K, 3.5) in two executions.
/unit/plant_sim_node:
  ros__parameters:
    model: reactor_column
    mode: lockstep
    lockstep_timeout_s: 20.0
    rto_measurement_topic: rto/measurements  # the RTO answers each step first:
    rto_ack_topic: rto/ack                # deterministic lockstep (plant_sim_node)
    duration: 120.0                     # min: 120 APC cycles of 1 min
    initial_state: [370.0, 3.5]
    initial_input: [0.0, 0.0]
    measurement_noise_std: [0.05, 0.005, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    seed: 4

/unit/rto_node:
  ros__parameters:
    model: reactor_column
    target_names: [T_reactor, reflux_ratio]
    max_target_move: [2.0, 0.2]
    trigger: period
    period_steps: 30                    # the chapter: every 30 APC cycles
    measurement_topic: rto/measurements  # from the plant, before the MPC's
    ack_topic: rto/ack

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
    timeout_s: 600.0
