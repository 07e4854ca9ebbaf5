# Tag map of the RTO's CSTR (model cstr_rto) on the virtual DCS of
# config/virtual_dcs_cstr_rto.yaml.
model: cstr_rto
sampling_interval_ms: 1000
publishing_interval_ms: 20
clock: ns=2;s=DCS.SIM_TIME
apc:
  heartbeat: ns=2;s=APC.HEARTBEAT
  status: ns=2;s=APC.STATUS
  reason: ns=2;s=APC.REASON
  on_request: ns=2;s=APC.ON_REQUEST
cvs:
  - {name: conversion, node: ns=2;s=AI201.PV, unit: "-"}
  - {name: selectivity, node: ns=2;s=AI202.PV, unit: "-"}
  - {name: product_rate, node: ns=2;s=FI203.PV, unit: kg/h}
  - {name: byproduct_rate, node: ns=2;s=FI204.PV, unit: kg/h}
  - {name: heating_power, node: ns=2;s=JI205.PV, unit: kW}
mvs:
  - {name: T, setpoint: ns=2;s=TIC201.RSP, readback: ns=2;s=TIC201.SP, mode: ns=2;s=TIC201.MODE, unit: K}
  - {name: F, setpoint: ns=2;s=FIC201.RSP, readback: ns=2;s=FIC201.SP, mode: ns=2;s=FIC201.MODE, unit: m3/h}
disturbances:
  - {name: C_A_in, node: ns=2;s=AI200.PV, unit: kg/m3}
  - {name: T_feed, node: ns=2;s=TI200.PV, unit: K}
