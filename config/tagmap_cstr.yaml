# Tag map of the nonlinear CSTR on the virtual DCS (config/virtual_dcs_cstr.yaml).
model: nonlinear_cstr
sampling_interval_ms: 1000
publishing_interval_ms: 20
clock: ns=2;s=DCS.SIM_TIME
apc:
  heartbeat: ns=2;s=APC.HEARTBEAT
  status: ns=2;s=APC.STATUS
  reason: ns=2;s=APC.REASON
  on_request: ns=2;s=APC.ON_REQUEST
cvs:
  - {name: C, node: ns=2;s=AI101.PV, unit: kmol/m3}
  - {name: T, node: ns=2;s=TI101.PV, unit: K}
mvs:
  - {name: F, setpoint: ns=2;s=FIC101.RSP, readback: ns=2;s=FIC101.SP, mode: ns=2;s=FIC101.MODE, unit: m3/min}
  - {name: Q, setpoint: ns=2;s=QIC101.RSP, readback: ns=2;s=QIC101.SP, mode: ns=2;s=QIC101.MODE, unit: kJ/min}
disturbances:
  - {name: C_in, node: ns=2;s=AI100.PV, unit: kmol/m3}
  - {name: T_in, node: ns=2;s=TI100.PV, unit: K}
