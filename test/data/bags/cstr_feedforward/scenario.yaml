# Feedforward of a measured disturbance on the chapter's CSTR (section 3.5's model).
# The reactor holds the open-loop-unstable middle steady state C = 5 kmol/m3, T = 360 K.
# The feed temperature T_in steps 300 -> 308 K at t = 10 min (step 20). The plant measures
# T_in and publishes it on 'disturbances' just before each measurement; the nonlinear MPC
# takes it as feedforward (its EKF estimates only the unmeasured inlet concentration C_in):
# the steady-state target and the prediction move at the step, so the duty Q starts to
# fall at 10 min, before T has moved. The new steady state needs Q = 105 - 4180 F x 8 K,
# about -4280 kJ/min, within the duty's -5000 limit. Noise: a tenth of the chapter's.
/cstr/plant_sim_node:
  ros__parameters:
    model: nonlinear_cstr
    mode: lockstep
    lockstep_timeout_s: 10.0
    duration: 40.0                        # min: 80 steps of 0.5 min
    measurement_noise_std: [0.005, 0.05]
    seed: 3
    measured_disturbances: [T_in]         # published on 'disturbances'
    disturbance_schedule:
      variables: [T_in]
      times: [10.0]
      values: [308.0]

/cstr/mpc_node:
  ros__parameters:
    model: nonlinear_cstr
    controller: nonlinear
    prediction_horizon: 20
    control_horizon: 10
    measured_disturbances: [T_in]         # feedforward from the plant's 'disturbances'
    estimated_disturbances: [C_in]        # the EKF estimates only the unmeasured one
    process_noise: [0.005, 0.05]
    measurement_noise: [0.005, 0.05]
    disturbance_noise: [0.05]
    setpoints: [5.0, 360.0]
    cv_weights: [1.0, 78.125]             # the chapter's raw-unit diag(10, 5) on C/20, T/250
    move_weights: [0.01, 0.25]

scenario_runner:
  ros__parameters:
    timeout_s: 300.0
