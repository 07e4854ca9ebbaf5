# A closed loop over OPC UA, run by the scenario runner: mpc_node -> opcua_gateway_node ->
# OPC UA (Basic256Sha256 Sign&Encrypt) -> the virtual DCS (started by scripts/opcua_demo.sh,
# which also makes the certificates and fills in @PKI@). No plant_sim_node: the gateway is
# the plant role, its 'duration' ends the run, /clock comes from the DCS's simulated time.
# The DCS starts at C = 5, T = 360; the operator's targets are C = 4.5, T = 365.
/cstr/opcua_gateway_node:
  ros__parameters:
    model: nonlinear_cstr
    tag_map: tagmap_cstr.yaml
    endpoint: opc.tcp://127.0.0.1:48410/chem_apc/dcs
    security.certificate: "@PKI@/trusted/gateway_cert.der"
    security.private_key: "@PKI@/gateway_key.pem"
    security.server_certificate: "@PKI@/dcs_cert.der"
    reengage: auto
    reengage_after_good_cycles: 3
    duration: 1200.0                    # s of the DCS's clock: 40 intervals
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
    target_source: operator
    wait_for_setpoints: true
    cv_weights: [1.0, 78.125]
    move_weights: [0.1, 0.25]
    initial_move: [0.131, 105.0]

/cstr/setpoint_node:
  ros__parameters:
    topic: targets/operator
    names: [C, T]
    setpoints: [4.5, 365.0]

scenario_runner:
  ros__parameters:
    timeout_s: 300.0
