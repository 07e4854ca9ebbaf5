# The PPO policy of config/cstr_rl.yaml with a fallback: the operator asks for C = 7.2
# mol/L, outside the setpoints the policy was trained on (4.5-6.5 mol/L, its artifact's
# setpoint_range). Without a fallback the node would hold the move (ERROR after
# max_consecutive_holds); here the NMPC of config/cstr_rl_mpc.yaml (C as its only CV)
# takes over in the same node, started from the move in force, and hands back to the
# policy when the setpoint returns to 6.0 mol/L. /diagnostics 'in_charge' says which one
# moved. docs/learning.md, "Outside the training range".
/cstr/plant_sim_node:
  ros__parameters:
    model: rl_cstr
    mode: lockstep
    lockstep_timeout_s: 10.0
    duration: 30.0                      # min: 60 steps of 0.5 min
    initial_state: [6.78]
    initial_input: [0.1, 350.0]
    measurement_noise_std: [0.05, 0.5]
    seed: 1000
    setpoint_schedule:
      topic: targets/schedule
      names: [C]
      initial: [5.0]
      variables: [C, C]
      times: [10.0, 20.0]
      values: [7.2, 6.0]

/cstr/rl_policy_node:
  ros__parameters:
    model: rl_cstr
    policy: cstr_ppo
    setpoints: [5.0]
    target_source: schedule
    wait_for_setpoints: true
    initial_move: [0.1, 350.0]
    max_consecutive_holds: 3
    fallback:                           # mpc_node's parameters, for the fallback
      controller: nonlinear
      nlp_solver: ipopt
      prediction_horizon: 20
      control_horizon: 10
      cv_names: [C]
      estimated_disturbances: [C_in]
      measurement_noise: [0.05, 0.5]
      move_weights: [0.1, 0.1]
      mv_upper: [0.15, 375.0]           # T_measured = T: the CV limit is an MV limit

scenario_runner:
  ros__parameters:
    timeout_s: 600.0
