#!/usr/bin/env bash
# A closed loop over OPC UA, recorded in a bag: mpc_node -> opcua_gateway_node -> OPC UA
# (Basic256Sha256 Sign&Encrypt, certificates made for this run in a temporary folder) ->
# the virtual DCS at a real-time factor of 60, run by the scenario runner
# (config/cstr_opcua_demo.yaml; the gateway's 'duration' ends the run).
#   scripts/opcua_demo.sh [OUT]      (default OUT: runs/cstr_opcua_demo; must be new or empty)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
out=${1:-runs/cstr_opcua_demo}
. scripts/env.sh
pki=$(mktemp -d /tmp/chem_apc_pki.XXXXXX)
dcs_pid=""
cleanup() {
  if [ -n "$dcs_pid" ]; then kill -TERM "$dcs_pid" 2>/dev/null || true; wait "$dcs_pid" 2>/dev/null || true; fi
  rm -rf "$pki"
}
trap cleanup EXIT
chem_apc_certs --out "$pki" --name dcs --uri urn:chem_apc:virtual_dcs --server > /dev/null
chem_apc_certs --out "$pki/trusted" --name gateway --uri urn:chem_apc:gateway --client > /dev/null
mv "$pki/trusted/gateway_key.pem" "$pki/gateway_key.pem"
sed "s|@PKI@|$pki|g" config/cstr_opcua_demo.yaml > "$pki/scenario.yaml"
chem_apc_virtual_dcs --config config/virtual_dcs_cstr.yaml \
  --endpoint opc.tcp://127.0.0.1:48410/chem_apc/dcs --real-time-factor 60 --scan-s 2 \
  --watchdog-scans 30 --certificate "$pki/dcs_cert.der" --private-key "$pki/dcs_key.pem" \
  --trusted-dir "$pki/trusted" > "$pki/dcs.log" 2>&1 &
dcs_pid=$!
scenario_runner "$pki/scenario.yaml" --out "$out"
