# The chapter's nonlinear CSTR (section 3.5), open loop: the MVs are held at the chapter's
# initial values (F = 0.1 m3/min, Q = 0) and the inlet concentration steps 10 -> 12 at
# t = 20 min (step 40 of 0.5 min).
/cstr/plant_sim_node:
  ros__parameters:
    model: nonlinear_cstr
    mode: free_running
    real_time_factor: 600.0    # 0.5 min per 0.05 s of wall time
    duration: 50.0             # min (100 steps)
    initial_state: [2.0, 350.0]
    initial_input: [0.1, 0.0]
    measurement_noise_std: [0.05, 0.5]
    seed: 1
    disturbance_schedule:
      variables: [C_in]
      times: [20.0]
      values: [12.0]
