# The chapter's PPO example (section 3.7), closed loop over ROS: rl_policy_node runs the
# shipped PPO policy (chem_apc/learning/policies/cstr_ppo). The chapter's C = 3 mol/L is
# reachable only at T >= 373 K, so the scenario tracks 5.0 -> 4.5 mol/L (T of about 368 K
# at F = 0.1 m3/min; CV limit T <= 375 K) with an inlet step C_in 8.0 -> 8.5 at 45 min:
# the evaluation scenario of docs/learning.md. config/cstr_rl_mpc.yaml runs the NMPC on
# the same plant block.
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

/cstr/rl_policy_node:
  ros__parameters:
    model: rl_cstr
    policy: cstr_ppo
    setpoints: [5.0]
    target_source: schedule
    wait_for_setpoints: true
    initial_move: [0.1, 350.0]

scenario_runner:
  ros__parameters:
    timeout_s: 600.0
