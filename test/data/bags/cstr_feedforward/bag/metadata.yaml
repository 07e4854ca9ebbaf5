rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    chem_apc.message_digest: 
      e6bc35fb3f5aa9947f47ba97b2d1039077ddcaf143ed1f3aa1530b284eab8659
    chem_apc.run_status: complete
    chem_apc.scenario: "# Feedforward of a measured disturbance on the chapter's CSTR
      (section 3.5's model).\n# The reactor holds the open-loop-unstable middle steady
      state C = 5 kmol/m3, T = 360 K.\n# The feed temperature T_in steps 300 -> 308
      K at t = 10 min (step 20). The plant measures\n# T_in and publishes it on 'disturbances'
      just before each measurement; the nonlinear MPC\n# takes it as feedforward (its
      EKF estimates only the unmeasured inlet concentration C_in):\n# the steady-state
      target and the prediction move at the step, so the duty Q starts to\n# fall
      at 10 min, before T has moved. The new steady state needs Q = 105 - 4180 F x
      8 K,\n# about -4280 kJ/min, within the duty's -5000 limit. Noise: a tenth of
      the chapter's.\n/cstr/plant_sim_node:\n  ros__parameters:\n    model: nonlinear_cstr\n\
      \    mode: lockstep\n    lockstep_timeout_s: 10.0\n    duration: 40.0      \
      \                  # min: 80 steps of 0.5 min\n    measurement_noise_std: [0.005,
      0.05]\n    seed: 3\n    measured_disturbances: [T_in]         # published on
      'disturbances'\n    disturbance_schedule:\n      variables: [T_in]\n      times:
      [10.0]\n      values: [308.0]\n\n/cstr/mpc_node:\n  ros__parameters:\n    model:
      nonlinear_cstr\n    controller: nonlinear\n    prediction_horizon: 20\n    control_horizon:
      10\n    measured_disturbances: [T_in]         # feedforward from the plant's
      'disturbances'\n    estimated_disturbances: [C_in]        # the EKF estimates
      only the unmeasured one\n    process_noise: [0.005, 0.05]\n    measurement_noise:
      [0.005, 0.05]\n    disturbance_noise: [0.05]\n    setpoints: [5.0, 360.0]\n\
      \    cv_weights: [1.0, 78.125]             # the chapter's raw-unit diag(10,
      5) on C/20, T/250\n    move_weights: [0.01, 0.25]\n\nscenario_runner:\n  ros__parameters:\n\
      \    timeout_s: 300.0\n"
  duration:
    nanoseconds: 2400000000000
  files:
  - duration:
      nanoseconds: 2400000000000
    message_count: 674
    path: bag.mcap
    starting_time:
      nanoseconds_since_epoch: 0
  message_count: 674
  relative_file_paths:
  - bag.mcap
  ros_distro: jazzy
  starting_time:
    nanoseconds_since_epoch: 0
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 4
    topic_metadata:
      name: /cstr/mpc_node/transition_event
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
      type: lifecycle_msgs/msg/TransitionEvent
      type_description_hash: 
        RIHS01_d5f8873a2f0146498f812d7885c7327ce27e463d36811d8792f35ee38c0d6c38
  - message_count: 4
    topic_metadata:
      name: /cstr/plant_sim_node/transition_event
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
      type: lifecycle_msgs/msg/TransitionEvent
      type_description_hash: 
        RIHS01_d5f8873a2f0146498f812d7885c7327ce27e463d36811d8792f35ee38c0d6c38
  - message_count: 81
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
  - message_count: 81
    topic_metadata:
      name: /cstr/mpc_node/status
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
  - message_count: 81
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
  - message_count: 18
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
  - message_count: 81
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
  - message_count: 81
    topic_metadata:
      name: /cstr/disturbances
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
  - message_count: 81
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
  - message_count: 81
    topic_metadata:
      name: /cstr/plant_sim_node/status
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
  - message_count: 81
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
