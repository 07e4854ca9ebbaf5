rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    chem_apc.message_digest: 
      cb502bf3650d67acb305b14be5c1a5aecd8f02f8da2d55deae00ed025f7ca36a
    chem_apc.run_status: complete
    chem_apc.scenario: "# The chapter's CSTR online optimisation (section 3.2) as
      a hierarchy over ROS:\n# rto_node -> mpc_node (nonlinear MPC, targets from the
      RTO) -> plant_sim_node.\n# The plant's kinetics differ from the RTO's and the
      MPC's model (A1 x 0.7, A2 x 0.9): the\n# plant's optimum is F = 2.52 m3/h at
      380 K (17.45 k$/h, conversion 0.879); the unadapted\n# RTO's optimum (conversion
      0.85 at 380 K) would cost the plant 6.5 % of that.\n# The RTO runs at each steady
      state the detector finds (at most every 30 steps): it first\n# estimates A1
      and A2 from the window's mean conversion and selectivity (two-step\n# adaptation),
      then optimises. The MPC holds the plant where it starts until the first\n# targets,
      then tracks conversion as a CV setpoint, with T and F as MV targets.\n/cstr/plant_sim_node:\n\
      \  ros__parameters:\n    model: cstr_rto\n    mode: lockstep\n    lockstep_timeout_s:
      20.0\n    duration: 40.0                        # h: 160 steps of 0.25 h\n \
      \   initial_state: [418.93, 112.68, 468.39]  # the plant's steady state at T
      = 350 K, F = 2\n    initial_input: [350.0, 2.0]\n    measurement_noise_std:
      [0.0005, 0.0005, 0.5, 0.5, 0.05]\n    seed: 1\n    model_parameters:\n     \
      \ A1: 8.4e9                           # 0.7 x the model's 1.2e10 1/h\n     \
      \ A2: 3.15e9                          # 0.9 x the model's 3.5e9 1/h\n\n/cstr/rto_node:\n\
      \  ros__parameters:\n    model: cstr_rto\n    target_names: [conversion, T,
      F]      # a CV setpoint and two MV targets\n    trigger: steady_state      \
      \           # adapt and optimise at each steady state,\n    min_steps_between:
      30                 # at most every 30 control cycles\n    estimated_parameters:
      [A1, A2]\n    estimation_outputs: [conversion, selectivity]\n    estimation_sigma:
      [0.001, 0.001]\n    ss_noise_floor: [2.5e-7, 2.5e-7]     # the analysers' noise
      variance (0.0005^2)\n    ss_max_drift: [0.002, 0.002]\n    ss_window: 20\n \
      \   ss_lambda2: 0.2                       # faster forgetting than 0.1: small
      noise, big moves\n    ss_lambda3: 0.2\n\n/cstr/mpc_node:\n  ros__parameters:\n\
      \    model: cstr_rto\n    controller: nonlinear\n    target_source: rto\n  \
      \  wait_for_setpoints: true\n    prediction_horizon: 16\n    control_horizon:
      4\n    cv_names: [conversion]\n    setpoints: [0.85]\n    cv_weights: [1.0]\n\
      \    move_weights: [0.01, 0.01]\n    mv_weights: [0.1, 0.1]                #
      pull towards the RTO's MV targets\n    estimator: bias\n    bias_filter: 0.2\n\
      \    initial_move: [350.0, 2.0]\n\nscenario_runner:\n  ros__parameters:\n  \
      \  timeout_s: 600.0\n"
  duration:
    nanoseconds: 144000000000000
  files:
  - duration:
      nanoseconds: 144000000000000
    message_count: 1113
    path: bag.mcap
    starting_time:
      nanoseconds_since_epoch: 0
  message_count: 1113
  relative_file_paths:
  - bag.mcap
  ros_distro: jazzy
  starting_time:
    nanoseconds_since_epoch: 0
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 4
    topic_metadata:
      name: /cstr/targets/rto
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: transient_local
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: std_msgs/msg/Float64MultiArray
      type_description_hash: 
        RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
  - message_count: 4
    topic_metadata:
      name: /cstr/rto/economics
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: transient_local
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: std_msgs/msg/Float64MultiArray
      type_description_hash: 
        RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
  - message_count: 326
    topic_metadata:
      name: /diagnostics
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: diagnostic_msgs/msg/DiagnosticArray
      type_description_hash: 
        RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e
  - message_count: 135
    topic_metadata:
      name: /cstr/mpc/prediction
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: std_msgs/msg/Float64MultiArray
      type_description_hash: 
        RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
  - message_count: 161
    topic_metadata:
      name: /cstr/mv
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: std_msgs/msg/Float64MultiArray
      type_description_hash: 
        RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
  - message_count: 161
    topic_metadata:
      name: /clock
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: rosgraph_msgs/msg/Clock
      type_description_hash: 
        RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564
  - message_count: 161
    topic_metadata:
      name: /cstr/mv_applied
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: std_msgs/msg/Float64MultiArray
      type_description_hash: 
        RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
  - message_count: 161
    topic_metadata:
      name: /cstr/measurements
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: std_msgs/msg/Float64MultiArray
      type_description_hash: 
        RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
  version: 9
