# Run the user's heated tank in plant_sim_node (free-running, 10 min simulated).
# model_module is resolved relative to the working directory; give an absolute path
# when you start the node from elsewhere.
/tank/plant_sim_node:
  ros__parameters:
    model: heated_tank
    model_module: heated_tank.py
    model_parameters:
      A: 2.5
    mode: free_running
    real_time_factor: 600.0
    duration: 10.0
    initial_state: [0.8, 310.0]
    measurement_noise_std: [0.002, 0.1]
    disturbance_schedule:
      variables: [T_in]
      times: [5.0]
      values: [290.0]
