# The nonlinear CSTR behind a DCS: mpc_node -> opcua_gateway_node -> OPC UA -> DCS
# (the virtual DCS of config/virtual_dcs_cstr.yaml for tests and demos). The gateway plays
# the plant role (measurements, mv_applied, disturbances, /clock from the DCS's time).
# docs/plant_connection.md says how to start it and what each handshake does.
/cstr/opcua_gateway_node:
  ros__parameters:
    model: nonlinear_cstr
    tag_map: tagmap_cstr.yaml            # config/tagmap_cstr.yaml
    endpoint: opc.tcp://127.0.0.1:4840/chem_apc/dcs
    security.certificate: ""             # chem_apc_certs --client ... (docs/plant_connection.md)
    security.private_key: ""
    security.server_certificate: ""
    allow_insecure_connection: false
    controller_node: mpc_node
    stale_after_cycles: 3
    confirm_timeout_s: 2.0
    failed_writes_to_shed: 3
    reengage: operator
    reengage_after_good_cycles: 5
    use_sim_time: true

/cstr/mpc_node:
  ros__parameters:
    model: nonlinear_cstr
    controller: nonlinear
    prediction_horizon: 20
    control_horizon: 10
    estimated_disturbances: [C_in]
    measurement_noise: [0.05, 0.5]
    setpoints: [5.0, 360.0]
    cv_weights: [1.0, 78.125]
    move_weights: [0.1, 0.25]
    initial_move: [0.131, 105.0]
    measurement_timeout_s: 5.0
    use_sim_time: true
