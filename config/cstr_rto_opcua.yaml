# The chapter's CSTR hierarchy behind a DCS: rto_node -> mpc_node -> opcua_gateway_node ->
# OPC UA -> DCS (the virtual DCS of config/virtual_dcs_cstr_rto.yaml, whose kinetics are
# off the model's: the plant's optimum is F = 2.52 m3/h at 380 K). The RTO reads the
# gateway's measurements free-running (no lockstep handshake: a DCS does not wait), adapts
# A1 and A2 at each steady state and sends its targets to the MPC; rto_node and mpc_node
# may run on another host than the gateway (docs/plant_connection.md, "Two hosts").
/cstr/opcua_gateway_node:
  ros__parameters:
    model: cstr_rto
    tag_map: tagmap_cstr_rto.yaml        # config/tagmap_cstr_rto.yaml
    endpoint: opc.tcp://127.0.0.1:4840/chem_apc/dcs
    security.certificate: ""             # chem_apc_certs --client ... (docs/plant_connection.md)
    security.private_key: ""
    security.server_certificate: ""
    allow_insecure_connection: false
    controller_node: mpc_node
    reengage: operator
    use_sim_time: true

/cstr/rto_node:
  ros__parameters:
    model: cstr_rto
    target_names: [conversion, T, F]      # a CV setpoint and two MV targets
    trigger: steady_state                 # adapt and optimise at each steady state,
    min_steps_between: 30                 # at most every 30 control intervals
    estimated_parameters: [A1, A2]
    estimation_outputs: [conversion, selectivity]
    estimation_sigma: [0.001, 0.001]
    ss_noise_floor: [2.5e-7, 2.5e-7]     # the analysers' noise variance (0.0005^2)
    ss_max_drift: [0.002, 0.002]
    ss_window: 20
    use_sim_time: true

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
    measurement_timeout_s: 10.0
    use_sim_time: true
