# The chapter's DQN example (section 3.6), closed loop over ROS: rl_policy_node runs the
# shipped DQN policy (chem_apc/learning/policies/batch_dqn) on a 120-min batch from
# C_A = 10 mol/L at 340 K, moves of -2 / 0 / +2 K a minute, CV limit T <= 375 K. The batch
# starts when the policy is switched on (its clock counts steps). Oracle and gap:
# docs/learning.md.
/reactor/plant_sim_node:
  ros__parameters:
    model: batch_reactor
    mode: lockstep
    lockstep_timeout_s: 10.0
    duration: 120.0                     # min: 120 steps of 1 min
    initial_state: [10.0, 0.0, 0.0]
    initial_input: [340.0]
    measurement_noise_std: [0.02, 0.02, 0.02, 0.1]
    seed: 1000

/reactor/rl_policy_node:
  ros__parameters:
    model: batch_reactor
    policy: batch_dqn
    initial_move: [340.0]

scenario_runner:
  ros__parameters:
    timeout_s: 600.0
