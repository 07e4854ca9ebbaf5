# The chapter's multi-product economic optimisation (section 3.3) over ROS, as an
# RTO-to-plant scenario: the plant is steady-state only (no dynamics for an MPC to act
# on), so rto_node writes its inputs directly (drive_plant), one RTO execution per plant
# hour, each input moved at most 10 t/h, 10 K, 5 bar per hour (max_target_move). From the
# chapter's start (60 t/h, 400 K, 20 bar) the plant walks to the optimum on the capacity
# and pressure bounds: 100 t/h, 400 K, 40 bar, 38.3 k$/h (steam, power and cooling paid).
/plant/plant_sim_node:
  ros__parameters:
    model: multiproduct
    mode: lockstep
    lockstep_timeout_s: 20.0
    duration: 8.0                       # h: 8 steps of 1 h
    initial_input: [60.0, 400.0, 20.0]

/plant/rto_node:
  ros__parameters:
    model: multiproduct
    target_names: [feed_rate, temperature, pressure]
    max_target_move: [10.0, 10.0, 5.0]
    trigger: period
    period_steps: 1
    drive_plant: true

scenario_runner:
  ros__parameters:
    timeout_s: 300.0
