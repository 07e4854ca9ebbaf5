"""mpc_node -> opcua_gateway_node -> OPC UA (Basic256Sha256 Sign&Encrypt) -> the virtual
DCS, each in its own process, at a real-time factor of 60 (a 30 s control interval in
0.5 s; a DCS scan of 2 simulated s). One loop per module, driven through its handshakes
and faults in order, recorded into a bag by a recorder node in this process:

tracking a setpoint change (the bag against the model's steady state), a loop taken out
of cascade and back (bumpless), the heartbeat lost (shed counted in DCS scans) and the
operator's APC-on request, Bad / Uncertain / stale CVs, refused and unconfirmed writes
(repeated: a shed), a tag removed, the DCS restarted mid-run (reconnect, hold, bumpless).
"""

from __future__ import annotations

import signal
import threading
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from opcua_harness import Console, DcsProcess, dcs_args, free_port, make_pki
from rosharness import CONFIG, NodeProc, Probe, diag_values, write_yaml
from scipy.optimize import fsolve
from std_msgs.msg import Float64MultiArray

from chem_apc.models.registry import create_model
from chem_apc.ros import qos

pytestmark = pytest.mark.ros

WATCHDOG_SCANS = 30
RATE = (0.02, 500.0)  # the gateway's rate limits per interval [m3/min, kJ/min]
SETPOINT = (4.5, 365.0)
GATEWAY = """
/cstr/opcua_gateway_node:
  ros__parameters:
    model: nonlinear_cstr
    tag_map: {tagmap}
    endpoint: {endpoint}
    security.certificate: {pki[gateway_cert]}
    security.private_key: {pki[gateway_key]}
    security.server_certificate: {pki[dcs_cert]}
    security.username: apc
    security.password_file: {pki[password]}
    reengage: auto
    reengage_after_good_cycles: 3
    confirm_timeout_s: 1.0
    mv_rate: [{rate[0]}, {rate[1]}]
    use_sim_time: true
"""


class Loop:
    """The running processes and what the probe sees of them."""

    def __init__(self, tmp, pki, endpoint):
        self.tmp, self.pki, self.endpoint = tmp, pki, endpoint
        text = GATEWAY.format(
            tagmap=CONFIG / "tagmap_cstr.yaml", endpoint=endpoint, pki=pki, rate=RATE
        )
        params = write_yaml(tmp / "gateway.yaml", text)
        self.gateway = NodeProc("opcua_gateway_node", params, log_dir=tmp)
        self.mpc = NodeProc("mpc_node", CONFIG / "cstr_opcua.yaml", log_dir=tmp)
        self.probe = Probe()
        # the gateway's statuses (on /diagnostics, every cycle) and the controller's
        # (every step on its own status topic; /diagnostics has them at a bounded rate)
        self.diag = self.probe.subscribe(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        self.probe.node.create_subscription(
            DiagnosticArray, "/cstr/mpc_node/status", self.diag.append, qos.MEASUREMENTS
        )
        self.quality = self.probe.subscribe(
            Float64MultiArray, "/cstr/measurements_quality", qos.MEASUREMENTS
        )
        self.marks: dict[str, float] = {}
        # The reactor is open-loop unstable (growth 0.28/min: 3.5 s of wall time here):
        # the DCS starts once the controller listens, so the APC engages before it drifts.
        node = self.probe.node
        ready = self.probe.spin_until(
            lambda: (
                "mpc_node"
                in [i.node_name for i in node.get_subscriptions_info_by_topic("/cstr/measurements")]
                and node.count_publishers("/cstr/measurements") >= 1
            ),
            90.0,
        )
        assert ready, (self.mpc.output()[-2000:], self.gateway.output()[-2000:])
        self.dcs = DcsProcess(endpoint, dcs_args(pki, watchdog=WATCHDOG_SCANS), tmp / "dcs.log")
        self.console = Console(endpoint, pki)

    def statuses(self, suffix: str, start: int = 0) -> list[tuple[str, dict]]:
        return [
            (s.message, diag_values(s))
            for m in self.diag[start:]
            for s in m.status
            if s.name.endswith(suffix)
        ]

    def wait(self, suffix: str, predicate, timeout: float = 30.0, start: int | None = None):
        """The first status of ``suffix`` (': gateway' / ': mpc') after ``start`` for which
        ``predicate(message, values)`` holds."""
        begin = len(self.diag) if start is None else start
        found = []

        def check() -> bool:
            found[:] = [s for s in self.statuses(suffix, begin) if predicate(*s)][:1]
            return bool(found)

        if not self.probe.spin_until(check, timeout):
            last = self.statuses(suffix, begin)[-3:]
            pytest.fail(f"no {suffix} status as wanted within {timeout} s; last: {last}")
        return found[0]

    def wait_dcs(self, tag: str, wanted, timeout: float = 30.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.probe.spin_for(0.1)
            value = self.console.read(tag)
            if value == wanted:
                return value
        pytest.fail(f"DCS tag {tag} did not become {wanted!r} within {timeout} s")

    def set_param(self, node: str, name: str, value) -> None:
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        client = self.probe.node.create_client(SetParameters, f"/cstr/{node}/set_parameters")
        assert client.wait_for_service(timeout_sec=20.0)
        req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        result = self.probe.call(client.call_async(req)).results[0]
        assert result.successful, result.reason

    def close(self) -> None:
        self.console.close()
        for proc in (self.mpc, self.gateway):
            proc.close()
        self.dcs.stop()


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    from rclpy.executors import SingleThreadedExecutor

    from chem_apc.ros.recorder import BagRecorder

    tmp = tmp_path_factory.mktemp("opcua")
    pki = make_pki(tmp / "pki")
    rclpy.init(args=[])
    recorder = BagRecorder(tmp / "bag", ["/cstr"])
    executor = SingleThreadedExecutor()
    executor.add_node(recorder)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    plant = Loop(tmp, pki, f"opc.tcp://127.0.0.1:{free_port()}/chem_apc/dcs")
    plant.recorder, plant.bag = recorder, tmp / "bag"
    plant.recorder_executor, plant.recorder_thread = executor, spinner
    yield plant
    plant.close()
    executor.shutdown(timeout_sec=5.0)
    plant.probe.node.destroy_node()
    rclpy.try_shutdown()


def _written(values: dict) -> dict[str, tuple[float, float]]:
    """``written`` of a gateway status: name -> (the loop's setpoint, the write)."""
    out = {}
    for item in values.get("written", "").split():
        name, _, pair = item.partition(":")
        start, _, end = pair.partition("->")
        out.setdefault(name, (float(start), float(end)))
    return out


def _on_and_writing(msg, v):
    return v["apc_status"] == "on" and "F" in _written(v)


def test_closed_loop_engages_and_tracks_a_setpoint_change(loop):
    loop.wait(": gateway", _on_and_writing, timeout=90.0, start=0)
    loop.wait(": mpc", lambda m, v: v["status"] == "optimal", timeout=30.0)
    loop.set_param("mpc_node", "setpoints", list(SETPOINT))
    meas = loop.probe.subscribe(Float64MultiArray, "/cstr/measurements", qos.MEASUREMENTS)
    start = len(meas)

    def settled() -> bool:  # 6 intervals on the setpoint, T moving by < 0.005 K in them
        last = np.array([m.data for m in meas[start:]][-6:])
        return (
            len(last) == 6
            and np.all(np.abs(last - SETPOINT) < [0.003, 0.03])
            and np.ptp(last[:, 1]) < 0.005
            and np.ptp(last[:, 0]) < 0.001
        )

    assert loop.probe.spin_until(settled, 90.0), [list(m.data) for m in meas[-3:]]
    _, values = loop.wait(": gateway", lambda m, v: True)
    loop.marks["settled"] = float(values["sim_time_s"])


def test_loop_out_of_cascade_is_out_of_service_and_returns_bumplessly(loop):
    loop.console.write("FIC101.MODE", 1, "Int32")  # the operator takes the loop to auto
    loop.wait(": mpc", lambda m, v: v["mv_out_of_service"] == "F")
    sp = float(loop.console.read("FIC101.SP")) - 0.01
    loop.console.write("FIC101.SP", sp, "Double")  # and moves its local setpoint
    loop.wait(": gateway", lambda m, v: abs(float(v["u"].split(",")[0]) - sp) < 1e-5)
    loop.console.write("FIC101.MODE", 2, "Int32")  # back to cascade
    _, values = loop.wait(": gateway", lambda m, v: "F" in _written(v), timeout=20.0)
    start, first = _written(values)["F"]
    assert start == pytest.approx(sp, abs=1e-8)
    assert abs(first - sp) <= RATE[0] * (1 + 1e-9), (sp, first)
    loop.wait(": mpc", lambda m, v: v["mv_out_of_service"] == "" and v["enabled"] == "True")


def test_heartbeat_lost_sheds_after_the_watchdog_and_the_operator_brings_it_back(loop):
    loop.set_param("opcua_gateway_node", "reengage", "operator")
    sheds = int(loop.console.read("APC.SHED_COUNT"))
    loop.gateway.proc.send_signal(signal.SIGSTOP)  # the APC host freezes
    try:
        time.sleep(0.3)  # a write already sent lands
        before = [float(loop.console.read(t)) for t in ("FIC101.SP", "QIC101.SP")]
        loop.wait_dcs("APC.STATUS", 2, timeout=30.0)
        assert int(loop.console.read("APC.SHED_COUNT")) == sheds + 1
        assert int(loop.console.read("APC.SHED_AFTER_SCANS")) == WATCHDOG_SCANS
        assert "heartbeat lost" in loop.console.read("APC.REASON")
        assert [loop.console.read(t) for t in ("FIC101.MODE", "QIC101.MODE")] == [1, 1]
        after = [float(loop.console.read(t)) for t in ("FIC101.SP", "QIC101.SP")]
        assert after == before  # local setpoints where the APC left them: bumpless
    finally:
        loop.gateway.proc.send_signal(signal.SIGCONT)
    mark = len(loop.diag)
    loop.wait(": gateway", lambda m, v: v["apc_status"] == "shed", timeout=20.0)
    for _ in range(5):  # 'reengage: operator': good cycles do not bring it back
        _, v = loop.wait(": gateway", lambda m, v: True)
        assert v["apc_status"] == "shed" and v["enabled"] == "False"
    assert any(v["enabled"] == "False" for _, v in loop.statuses(": mpc", mark))
    loop.console.write("APC.ON_REQUEST", True, "Boolean")
    _, values = loop.wait(": gateway", _on_and_writing, timeout=20.0)
    for name, rate in zip(("F", "Q"), RATE):
        if name in _written(values):
            start, first = _written(values)[name]
            assert abs(first - start) <= rate * (1 + 1e-9)
    loop.set_param("opcua_gateway_node", "reengage", "auto")


@pytest.mark.parametrize(
    "tag, kind, cv, why",
    [
        ("TI101.PV", "bad", "T", "bad quality"),
        ("AI101.PV", "uncertain", "C", "uncertain quality"),
        ("TI101.PV", "frozen", "T", "stale"),
    ],
)
def test_a_bad_uncertain_or_stale_cv_leaves_the_objective_and_the_others_go_on(
    loop, tag, kind, cv, why
):
    loop.console.inject(tag, kind)
    msg, _ = loop.wait(": gateway", lambda m, v: v["cv_out_of_objective"] == cv)
    assert why in msg
    loop.wait(": mpc", lambda m, v: v["cv_out_of_objective"] == cv and v["status"] == "optimal")
    quality = dict(zip(loop.quality[-1].layout.dim[0].label.split(","), loop.quality[-1].data))
    assert quality[f"{cv}.valid"] == 0.0
    loop.console.inject(tag, "clear")
    loop.wait(": mpc", lambda m, v: v["cv_out_of_objective"] == "", timeout=20.0)


def test_no_valid_cv_holds_the_controller(loop):
    loop.console.inject("TI101.PV", "bad")
    loop.console.inject("AI101.PV", "bad")
    msg, _ = loop.wait(": mpc", lambda m, v: v["status"] == "not_solved" and "refused" in m)
    loop.console.inject("TI101.PV", "clear")
    loop.wait(": mpc", lambda m, v: v["status"] == "optimal", timeout=20.0)


@pytest.mark.parametrize("tag, kind, counter", [
    ("FIC101.RSP", "refuse_write", "writes_refused"),
    ("FIC101", "ignore_write", "writes_unconfirmed"),
])  # fmt: skip
def test_repeatedly_failed_writes_shed_and_auto_reengage(loop, tag, kind, counter):
    _, before = loop.wait(": gateway", lambda m, v: v["apc_status"] == "on")
    sheds = int(loop.console.read("APC.SHED_COUNT"))
    loop.console.inject(tag, kind)
    loop.set_param(
        "mpc_node", "setpoints", [4.8, 362.0] if kind == "ignore_write" else [4.5, 365.0]
    )
    msg, v = loop.wait(": gateway", lambda m, v: v["shed_requests"] != before["shed_requests"])
    assert int(v[counter]) > int(before[counter]) and "heartbeat stopped" in msg
    loop.wait_dcs("APC.SHED_COUNT", sheds + 1, timeout=20.0)
    loop.console.inject(tag, "clear")
    loop.set_param("mpc_node", "setpoints", list(SETPOINT))
    loop.wait(": gateway", _on_and_writing, timeout=30.0)


def test_a_removed_tag_is_stale(loop):
    loop.console.inject("TI101.PV", "remove")
    msg, _ = loop.wait(": gateway", lambda m, v: v["cv_out_of_objective"] == "T")
    assert "stale" in msg or "status" in msg


def test_dcs_restarted_mid_run_reconnects_holds_and_restarts_bumplessly(loop):
    loop.console.close()
    loop.dcs.proc.kill()
    loop.dcs.proc.wait()
    loop.wait(": gateway", lambda m, v: v["connected"] == "False", timeout=20.0)
    loop.wait(": mpc", lambda m, v: "plant silent" in m, timeout=30.0)
    loop.dcs = DcsProcess(
        loop.endpoint, dcs_args(loop.pki, watchdog=WATCHDOG_SCANS), loop.tmp / "dcs2.log"
    )
    loop.console = Console(loop.endpoint, loop.pki)
    _, values = loop.wait(": gateway", _on_and_writing, timeout=60.0)
    assert int(values["connections"]) == 2
    start, first = _written(values)["F"]
    assert start == pytest.approx(0.131, abs=1e-6)  # the restarted DCS's own setpoint
    assert abs(first - start) <= RATE[0] * (1 + 1e-9)
    loop.wait(": mpc", lambda m, v: v["status"] == "optimal", timeout=30.0)


def test_the_bag_holds_the_run_and_its_steady_state_is_the_models(loop):
    from chem_apc.bags.reader import read_bag

    loop.recorder_executor.shutdown(timeout_sec=5.0)
    loop.recorder_thread.join(10.0)
    loop.recorder.close("complete")
    bag = read_bag(loop.bag)
    y, u = bag["/cstr/measurements"], bag["/cstr/mv_applied"]
    t = loop.marks["settled"]
    y_end = y.hold_at(np.array([t]))[0]
    u_end = u.hold_at(np.array([t]))[0]
    model = create_model("nonlinear_cstr")
    d = model.nominal_disturbance()
    # The recorded state and inputs satisfy the model's steady-state equations
    # f(y, u, d) = 0 (the DCS integrates the model behind its loops; the bag carries what
    # the gateway read): |dC/dt| < 1e-3 kmol/m3/min, |dT/dt| < 1e-2 K/min. The inputs that
    # hold the setpoint exactly, solved independently, give the recorded feed flow.
    rates = np.asarray(model.f(y_end, u_end, d), float).ravel()
    assert np.all(np.abs(rates) < [1e-3, 1e-2]), (y_end, u_end, rates)
    assert np.allclose(y_end, SETPOINT, atol=[0.003, 0.03])
    u_ss = fsolve(lambda uu: np.asarray(model.f(SETPOINT, uu, d), float).ravel(), u_end)
    assert abs(u_end[0] - u_ss[0]) < 1e-3, (u_end, u_ss)  # F; Q is as sensitive as dT/dt
    quality = bag["/cstr/measurements_quality"]
    assert (quality.column("T.valid") == 0).any() and (quality.column("T.valid") == 1).any()
    assert (quality.column("T.status") >= 0x80000000).any()  # the Bad samples, as served
    messages = " ".join(r.message for r in bag.diagnostics)
    for text in ("bad quality", "refused", "unconfirmed", "lost or refused", "stale"):
        assert text in messages, text
