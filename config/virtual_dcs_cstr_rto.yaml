# The virtual DCS of the chapter's CSTR for online optimisation (model cstr_rto), with the
# plant's kinetics off the model's as in config/cstr_rto_hierarchy.yaml (A1 x 0.7, A2 x 0.9):
# the plant's own optimum is F = 2.52 m3/h at 380 K (17.45 k$/h), which the RTO must find by
# adapting A1 and A2 (chem_apc_virtual_dcs --config this file; config/cstr_rto_opcua.yaml is
# the APC side). Starts at the plant's steady state at T = 350 K, F = 2 m3/h; APC off.
model: cstr_rto
endpoint: opc.tcp://127.0.0.1:4840/chem_apc/dcs
real_time_factor: 1.0          # simulated s per wall s (tests and demos: 3600 or more)
scan_s: 1.0                    # DCS scan period [simulated s]
watchdog_scans: 1350           # heartbeat unchanged for 1350 scans (1.5 control intervals): shed
model_parameters:
  A1: 8.4e9                    # 0.7 x the model's 1.2e10 1/h
  A2: 3.15e9                   # 0.9 x the model's 3.5e9 1/h
initial_state: [418.93, 112.68, 468.39]
initial_input: [350.0, 2.0]
measurement_noise_std: [0.0005, 0.0005, 0.5, 0.5, 0.05]
seed: 1
loops:
  - {name: T, tag: TIC201, tau_s: 120.0, lambda_s: 120.0}  # reactor temperature
  - {name: F, tag: FIC201, tau_s: 60.0, lambda_s: 60.0}    # feed flow
cvs:
  - {name: conversion, tag: AI201}
  - {name: selectivity, tag: AI202}
  - {name: product_rate, tag: FI203}
  - {name: byproduct_rate, tag: FI204}
  - {name: heating_power, tag: JI205}
disturbances:
  - {name: C_A_in, tag: AI200}
  - {name: T_feed, tag: TI200}
security:
  certificate: ""              # chem_apc_certs --server ... ; see docs/plant_connection.md
  private_key: ""
  trusted_dir: ""
  users: {}
  allow_insecure_connection: false
