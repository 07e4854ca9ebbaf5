# The virtual DCS of the nonlinear CSTR (chem_apc_virtual_dcs --config this file).
# Starts at the middle (open-loop unstable) steady state C = 5 kmol/m3, T = 360 K with the
# nominal inputs F = 0.131 m3/min, Q = 105 kJ/min; loops in auto, APC off.
model: nonlinear_cstr
endpoint: opc.tcp://127.0.0.1:4840/chem_apc/dcs
real_time_factor: 1.0          # simulated s per wall s (tests: 60 or more)
scan_s: 1.0                    # DCS scan period [simulated s]
watchdog_scans: 45             # heartbeat unchanged for 45 scans (1.5 control intervals): shed
initial_state: [5.0, 360.0]
initial_input: [0.131, 105.0]
measurement_noise_std: [0.0, 0.0]
seed: 0
loops:
  - {name: F, tag: FIC101, tau_s: 4.0, lambda_s: 3.0}
  - {name: Q, tag: QIC101, tau_s: 4.0, lambda_s: 3.0}
cvs:
  - {name: C, tag: AI101}
  - {name: T, tag: TI101}
disturbances:
  - {name: C_in, tag: AI100}
  - {name: T_in, tag: TI100}
security:
  certificate: ""              # chem_apc_certs --server ... ; see docs/plant_connection.md
  private_key: ""
  trusted_dir: ""
  users: {}
  allow_insecure_connection: false
