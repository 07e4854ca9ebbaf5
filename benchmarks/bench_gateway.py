"""The OPC UA gateway's cycle times on the loopback, a closed loop at a 1 s sampling interval.

Starts the virtual DCS (Basic256Sha256 Sign&Encrypt, certificates in a temporary folder)
at a real-time factor of 30 with a 1 s scan (33 ms of wall time), so the 30 s control
interval of the nonlinear CSTR is one wall-clock second: the gateway publishes one
sample a second; ``opcua_gateway_node`` and ``mpc_node`` in their own processes, this
script as a subscriber in a third. It measures, per cycle:

* sample -> measurement: from the OPC UA source timestamp the DCS gave the CV sample to
  the ``measurements`` message's arrival here (its source timestamps travel in
  ``measurements_quality``, published just before it; one host clock). It contains the
  server's publishing interval (``publishing_interval_ms`` of the tag map, 20 ms), the
  gateway's poll (5 ms) and one DDS hop;
* mv -> confirmed write: from the gateway's OPC UA Write of a setpoint to the loop's
  working setpoint coming back equal (the gateway's ``write_latency_ms``); it contains
  up to one DCS scan (33 ms), in which the DCS takes the remote setpoint.

Run after ``. scripts/env.sh``: ``python -m benchmarks.bench_gateway [--cycles 60]
[--write-docs]`` (figures go into docs/benchmarks.md only with ``--write-docs``).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.report import machine_line, write_section

REPO = Path(__file__).resolve().parents[1]


def _start(cmd: list[str], log: Path, env: dict) -> subprocess.Popen:
    return subprocess.Popen(cmd, stdout=log.open("w"), stderr=subprocess.STDOUT, env=env)


def _pki(root: Path) -> dict[str, Path]:
    sys.path.insert(0, str(REPO / "test" / "ros"))
    from opcua_harness import make_pki

    return make_pki(root)


def run(cycles: int, publishing_ms: float) -> dict[str, np.ndarray]:
    from chem_apc.ros.isolation import DomainLease, default_env

    lease = DomainLease()
    os.environ["ROS_DOMAIN_ID"] = str(lease.acquire())
    os.environ.update(default_env())
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64MultiArray

    from chem_apc.ros import qos

    tmp = Path(tempfile.mkdtemp(prefix="bench_gateway_"))
    pki = _pki(tmp / "pki")
    endpoint = "opc.tcp://127.0.0.1:48430/chem_apc/dcs"
    tagmap = tmp / "tagmap.yaml"
    text = (REPO / "config" / "tagmap_cstr.yaml").read_text()
    tagmap.write_text(
        text.replace("publishing_interval_ms: 20", f"publishing_interval_ms: {publishing_ms:g}")
    )
    gw = tmp / "gateway.yaml"
    gw.write_text(
        "/cstr/opcua_gateway_node:\n  ros__parameters:\n    model: nonlinear_cstr\n"
        f"    tag_map: {tagmap}\n    endpoint: {endpoint}\n"
        f"    security.certificate: {pki['gateway_cert']}\n"
        f"    security.private_key: {pki['gateway_key']}\n"
        f"    security.server_certificate: {pki['dcs_cert']}\n"
        "    security.username: apc\n"
        f"    security.password_file: {pki['password']}\n"
        "    reengage: auto\n    reengage_after_good_cycles: 3\n    use_sim_time: true\n"
    )
    lib = REPO / "install" / "chem_apc" / "lib" / "chem_apc"
    env = dict(os.environ)
    ros = ["--ros-args", "-r", "__ns:=/cstr", "--params-file"]
    procs = [
        _start([str(lib / "mpc_node"), *ros, str(REPO / "config" / "cstr_opcua.yaml")],
               tmp / "mpc.log", env),
        _start([str(lib / "opcua_gateway_node"), *ros, str(gw)], tmp / "gw.log", env),
    ]  # fmt: skip
    rclpy.init()
    node = rclpy.create_node("bench_gateway")
    sample_ms: list[float] = []
    write_ms: list[float] = []
    quality: list = []

    def on_quality(msg):
        names = msg.layout.dim[0].label.split(",")
        quality.append(dict(zip(names, msg.data)))

    def on_measurement(_msg):
        if quality:
            t = max(quality[-1]["C.source_time"], quality[-1]["T.source_time"])
            sample_ms.append((time.time() - t) * 1e3)

    def on_diag(msg):
        for s in msg.status:
            if s.name.endswith(": gateway"):
                v = {kv.key: kv.value for kv in s.values}
                write_ms.extend(float(x) for x in v.get("write_latency_ms", "").split(",") if x)

    node.create_subscription(
        Float64MultiArray, "/cstr/measurements_quality", on_quality, qos.MEASUREMENTS
    )
    node.create_subscription(
        Float64MultiArray, "/cstr/measurements", on_measurement, qos.MEASUREMENTS
    )
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, qos.DIAGNOSTICS)
    try:
        deadline = time.monotonic() + 90.0
        while node.count_publishers("/cstr/mv") < 1 and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
        dcs = [sys.executable, "-m", "chem_apc.plant_io.virtual_dcs", "--config",
               str(REPO / "config" / "virtual_dcs_cstr.yaml"), "--endpoint", endpoint,
               "--real-time-factor", "30", "--scan-s", "1", "--watchdog-scans", "60",
               "--certificate", str(pki["dcs_cert"]), "--private-key", str(pki["dcs_key"]),
               "--trusted-dir", str(pki["trusted"]), "--user", "apc:s3cret"]  # fmt: skip
        procs.append(_start(dcs, tmp / "dcs.log", env))
        deadline = time.monotonic() + 60.0 + 2.0 * cycles
        while len(sample_ms) < cycles + 5 and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        for p in procs:
            p.terminate()
            p.wait(20)
        node.destroy_node()
        rclpy.try_shutdown()
        lease.release()
    return {"sample": np.array(sample_ms[5:]), "write": np.array(write_ms[5:])}


def table(runs: dict[float, dict[str, np.ndarray]]) -> str:
    rows = [
        "| publishing interval [ms] | path | samples | median [ms] | p99 [ms] | max [ms] |",
        "|---|---|---|---|---|---|",
    ]
    for interval, results in runs.items():
        rows += _rows(interval, results)
    return "\n".join(rows)


def _rows(interval: float, results: dict[str, np.ndarray]) -> list[str]:
    rows = []
    for key, label in (
        ("sample", "OPC UA sample (source timestamp) -> `measurements` received"),
        ("write", "`mv` -> setpoint write confirmed by its readback"),
    ):
        v = results[key]
        if v.size:
            rows.append(
                f"| {interval:g} | {label} | {v.size} | {np.median(v):.1f} | "
                f"{np.percentile(v, 99):.1f} | {v.max():.1f} |"
            )
        else:
            rows.append(f"| {interval:g} | {label} | 0 | - | - | - |")
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=60, help="measured cycles (1 s each)")
    parser.add_argument(
        "--publishing-interval-ms",
        type=float,
        nargs="+",
        default=[20.0, 5.0],
        help="publishing intervals to run, one after the other (the shipped tag map: 20)",
    )
    parser.add_argument(
        "--write-docs", action="store_true", help="write the figures into docs/benchmarks.md"
    )
    args = parser.parse_args(argv)
    runs = {ms: run(args.cycles, ms) for ms in args.publishing_interval_ms}
    text = (
        "## OPC UA gateway cycle times (`benchmarks/bench_gateway.py`)\n\n"
        f"{machine_line()}. Loopback, Basic256Sha256 Sign&Encrypt, 1 s sampling "
        "(one published sample per wall-clock second: the virtual DCS at a real-time "
        "factor of 30, a 1 s scan), mpc_node in the loop, one run per publishing "
        "interval of the subscription. The write path waits for the DCS's next scan (33 "
        "ms apart) to take the remote setpoint.\n\n" + table(runs) + "\n"
    )
    print(text)
    if args.write_docs:
        write_section("bench_gateway", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
