"""The hierarchy over ROS, every node a real process: rto_node -> mpc_node -> plant_sim_node.

1. The chapter's CSTR (section 3.2) with plant-model mismatch (config/cstr_rto_hierarchy.yaml):
   the plant ends within 1 % of its own optimum (found here independently: closed-form
   steady state on a dense grid, refined by a bounded scalar search), feasible; before the
   RTO has adapted, tracking the unadapted targets costs the plant more than 5 %.
2. A controller started late takes the current targets of its active source only (the
   RTO's), not the operator's setpoint_node that publishes at the same time.
3. Determinism in lockstep through the RTO's handshake (plant_sim_node
   rto_measurement_topic / rto_ack_topic): the short reactor + column hierarchy run twice
   by the scenario runner gives equal bags (the RTO's wall-clock solve time aside), every
   topic recorded; the RTO re-optimises on the plant's measured feed step.
"""

from __future__ import annotations

import copy
import signal

import numpy as np
import pytest
from cstr_rto_plant import plant_optimum, plant_profit
from diagnostic_msgs.msg import DiagnosticArray
from rosharness import CONFIG, REPO, diag_values, run_scenario, write_yaml
from scipy.optimize import brentq
from std_msgs.msg import Float64MultiArray

from chem_apc.bags.reader import read_bag
from chem_apc.bags.report import compare_bags
from chem_apc.ros import qos
from chem_apc.ros.messages import names_of

pytestmark = pytest.mark.ros

EVERY_TARGET = copy.copy(qos.SETPOINTS)
EVERY_TARGET.depth = 100
"""Latched like the targets, but a deep reader history: the probe, busy with a flood of
measurements, must not lose a target to its own depth-1 queue (the test counts them)."""

SCENARIO = CONFIG / "cstr_rto_hierarchy.yaml"
SIM = ["-p", "use_sim_time:=true"]


def _named(msg) -> dict[str, float]:
    return dict(zip(names_of(msg), msg.data))


def test_adapted_rto_drives_the_plant_to_its_own_optimum(launch, probe):
    f_star, p_star = plant_optimum()
    assert f_star == pytest.approx(2.52, abs=0.01) and p_star == pytest.approx(17.45e3, rel=2e-3)
    applied = probe.subscribe(Float64MultiArray, "/cstr/mv_applied", qos.MOVES)
    meas = probe.subscribe(Float64MultiArray, "/cstr/measurements", qos.MEASUREMENTS)
    # the plant waits for min_subscribers readers on each topic: the RTO's copy too
    probe.subscribe(Float64MultiArray, "/cstr/rto/measurements", qos.MEASUREMENTS)
    econ = probe.subscribe(Float64MultiArray, "/cstr/rto/economics", EVERY_TARGET)
    targets = probe.subscribe(Float64MultiArray, "/cstr/targets/rto", EVERY_TARGET)
    rto = launch("rto_node", SCENARIO, extra=SIM)
    mpc = launch("mpc_node", SCENARIO, extra=SIM)
    # two readers per topic: measurements (mpc_node, probe), rto/measurements (rto_node, probe)
    plant = launch("plant_sim_node", SCENARIO, extra=["-p", "min_subscribers:=2"])
    # spin while the plant runs: the probe's readers keep only the last 100 samples
    assert probe.spin_until(lambda: len(meas) >= 161 and len(applied) >= 161, 300.0), (
        plant.output() + rto.output() + mpc.output()
    )
    assert plant.wait(60.0) == 0, plant.output()
    u = np.array([list(m.data) for m in applied])  # [T, F] in force at each step
    # unadapted, the RTO would send the model's optimum (conversion 0.85 at 380 K): held
    # by the MPC, that costs this plant more than 5 % (closed form, bisection on F)
    f_unadapted = brentq(lambda f: plant_profit(380.0, f)[1] - 0.85, 0.5, 5.0)
    assert (p_star - plant_profit(380.0, f_unadapted)[0]) / p_star > 0.05
    # at the end: within 1 % of the plant's true optimum, and feasible on the plant
    T_end, F_end = u[-10:].mean(axis=0)
    profit_end, conversion_end = plant_profit(T_end, F_end)
    assert (p_star - profit_end) / p_star < 0.01
    assert F_end == pytest.approx(f_star, rel=0.02)
    y_end = np.array([list(m.data) for m in meas[-10:]]).mean(axis=0)
    assert y_end[0] >= 0.85 - 0.002 and conversion_end >= 0.85 - 0.002
    # the RTO adapted at a steady state, every execution optimal, and its adapted model
    # predicts the plant's optimum profit to within 3 %
    assert probe.spin_until(lambda: len(econ) >= 1 and len(targets) >= 1, 10.0)
    last = _named(econ[-1])
    assert last["status"] == 0.0 and last["steady"] == 1.0 and last["executions"] >= 2.0
    assert last["profit"] == pytest.approx(p_star, rel=0.03)
    assert _named(targets[-1])["conversion"] > 0.87  # not the model's 0.85 limit
    assert _named(targets[-1])["F"] == pytest.approx(f_star, rel=0.01)
    for node in (rto, mpc):
        assert node.signal(signal.SIGINT) == 0


OPERATOR = """
/cstr/setpoint_node:
  ros__parameters:
    names: [conversion, selectivity]
    setpoints: [0.5, 0.1]
"""

FREE_PLANT = """
/cstr/plant_sim_node:
  ros__parameters:
    model: cstr_rto
    mode: free_running
    real_time_factor: 18000.0
    startup_timeout_s: 20.0
    min_subscribers: 1                  # rto_node
    duration: 100.0
"""

LATE_MPC = """
/cstr/mpc_node:
  ros__parameters:
    model: cstr_rto
    controller: nonlinear
    target_source: rto
    wait_for_setpoints: true
    prediction_horizon: 8
    control_horizon: 2
    cv_names: [conversion, selectivity]
    setpoints: [0.9, 0.9]
    estimator: bias
"""

RTO_PERIODIC = """
/cstr/rto_node:
  ros__parameters:
    model: cstr_rto
    target_names: [conversion, selectivity]
    period_steps: 1000
"""


def test_late_controller_takes_the_active_sources_targets_only(tmp_path, launch, probe):
    launch("setpoint_node", write_yaml(tmp_path / "op.yaml", OPERATOR))
    rto = launch("rto_node", write_yaml(tmp_path / "rto.yaml", RTO_PERIODIC), extra=SIM)
    targets = probe.subscribe(Float64MultiArray, "/cstr/targets/rto", EVERY_TARGET)
    operator = probe.subscribe(Float64MultiArray, "/cstr/setpoints", EVERY_TARGET)
    launch("plant_sim_node", write_yaml(tmp_path / "plant.yaml", FREE_PLANT))
    assert probe.spin_until(lambda: targets and operator, 40.0), rto.output()
    rto_targets = _named(targets[-1])
    assert _named(operator[-1]) == {"conversion": 0.5, "selectivity": 0.1}
    diags = probe.subscribe(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
    mpc = launch(
        "mpc_node",
        write_yaml(tmp_path / "mpc.yaml", LATE_MPC),
        extra=[*SIM, "-r", "mv:=mv_late"],  # its moves do not reach the plant
    )

    def setpoints_seen() -> list[list[float]]:
        return [
            [float(v) for v in diag_values(s)["setpoints"].split(",")]
            for m in diags
            for s in m.status
            if "mpc_node" in s.name and diag_values(s).get("setpoints")
        ]

    expected = [rto_targets["conversion"], rto_targets["selectivity"]]

    def rto_taken() -> bool:
        return any(np.allclose(sp, expected, rtol=1e-5) for sp in setpoints_seen())

    assert probe.spin_until(rto_taken, 60.0), mpc.output()
    # before the RTO's targets it shows its YAML setpoints (it holds, waiting); never the
    # operator's, which setpoint_node publishes on the topic it does not read
    seen = setpoints_seen()[-1]
    assert not any(np.allclose(sp, [0.5, 0.1]) for sp in setpoints_seen())
    assert seen == pytest.approx(expected, rel=1e-5)


def test_reactor_column_rto_every_30_cycles_through_the_linear_mpc(launch, probe):
    """Section 3.9: the real MPC (not proportional control) takes the plant to the RTO's
    optimum with reactor heat costed: 373.11 K, R = 3.440 (test_economic.py checks it on a
    dense grid), the first target rate-limited to 2 K from where the plant was."""
    scenario = CONFIG / "reactor_column_hierarchy.yaml"
    meas = probe.subscribe(Float64MultiArray, "/unit/measurements", qos.MEASUREMENTS)
    probe.subscribe(Float64MultiArray, "/unit/rto/measurements", qos.MEASUREMENTS)
    targets = probe.subscribe(Float64MultiArray, "/unit/targets/rto", EVERY_TARGET)
    econ = probe.subscribe(Float64MultiArray, "/unit/rto/economics", EVERY_TARGET)
    rto = launch("rto_node", scenario, namespace="/unit", extra=SIM)
    mpc = launch("mpc_node", scenario, namespace="/unit", extra=SIM)
    # The probe must know the RTO's writers before the first execution: a latched topic
    # discovered late delivers only its last sample.
    assert probe.spin_until(
        lambda: (
            probe.node.count_publishers("/unit/targets/rto") >= 1
            and probe.node.count_publishers("/unit/rto/economics") >= 1
        ),
        60.0,
    ), rto.output()
    probe.spin_for(0.5)
    plant = launch(
        "plant_sim_node", scenario, namespace="/unit", extra=["-p", "min_subscribers:=2"]
    )
    assert probe.spin_until(lambda: len(meas) >= 121, 300.0), plant.output() + rto.output()
    assert plant.wait(60.0) == 0
    assert probe.spin_until(lambda: len(targets) >= 5 and len(econ) >= 5, 20.0), (
        len(targets),
        len(econ),
        rto.output()[-2000:],
    )
    first = _named(targets[0])
    assert first["T_reactor"] == pytest.approx(370.0 + 2.0, abs=0.2)  # limited move
    assert first["reflux_ratio"] == pytest.approx(3.44, abs=0.001)  # within its 0.2
    final = _named(targets[-1])
    assert final == pytest.approx({"T_reactor": 373.109, "reflux_ratio": 3.440}, abs=2e-3)
    assert all(_named(e)["status"] == 0.0 for e in econ)
    assert _named(econ[-1])["executions"] == 5.0  # steps 0, 30, 60, 90, 120
    y = np.array([list(m.data) for m in meas[-30:]])
    assert y[:, 0].mean() == pytest.approx(373.109, abs=0.1)  # T_reactor (noise 0.05)
    assert y[:, 1].mean() == pytest.approx(3.440, abs=0.01)
    assert y[:, 3].min() >= 0.95  # purity constraint holds on the plant
    for node in (rto, mpc):
        assert node.signal(signal.SIGINT) == 0


FULL_TOPICS = (  # deep reader histories: the probe takes one callback at a time
    ("/cstr/plant/measurements", Float64MultiArray, qos.for_recording(qos.MEASUREMENTS)),
    ("/cstr/plant/mv", Float64MultiArray, qos.for_recording(qos.MOVES)),
    ("/cstr/mv", Float64MultiArray, qos.for_recording(qos.MOVES)),
    ("/diagnostics", DiagnosticArray, qos.for_recording(qos.DIAGNOSTICS)),
)


def _run_full_hierarchy(launch, probe, box: dict):
    scenario = CONFIG / "cstr_pid_hierarchy.yaml"
    for lst in box.values():
        lst.clear()
    nodes = [launch(n, scenario, extra=SIM) for n in ("rto_node", "mpc_node", "pid_node")]
    # the plant waits for its own reader (pid_node); the upper readers must be there too
    assert probe.spin_until(lambda: probe.node.count_subscribers("/cstr/measurements") >= 1, 60.0)
    assert probe.spin_until(
        lambda: probe.node.count_subscribers("/cstr/rto/measurements") >= 1, 60.0
    )
    probe.spin_for(0.5)
    plant = launch(
        "plant_sim_node", scenario, namespace="/cstr/plant", extra=["-p", "min_subscribers:=2"]
    )
    meas = box["/cstr/plant/measurements"]
    assert probe.spin_until(lambda: len(meas) >= 801, 300.0), plant.output() + "".join(
        n.output() for n in nodes
    )
    assert plant.wait(60.0) == 0
    assert probe.spin_until(lambda: len(box["/cstr/plant/mv"]) >= 801, 30.0)
    probe.spin_for(0.5)
    for node in nodes:
        assert node.signal(signal.SIGINT) == 0
    return {k: list(v) for k, v in box.items()}


def test_full_hierarchy_rto_mpc_pid_plant(launch, probe):
    """RTO -> MPC -> PID (temperature loop on the heating duty) -> plant with the heating
    dynamics (config/cstr_pid_hierarchy.yaml): the plant reaches the RTO's optimum, 380 K
    and 3.81 m3/h (the closed form of test_rto_node.py), the loop saturates on the way up
    and leaves saturation without windup (T does not overshoot the 380 K limit); lockstep
    through every layer makes a second run give the same moves."""
    box = {t: probe.subscribe(msgtype, t, q) for t, msgtype, q in FULL_TOPICS}
    first = _run_full_hierarchy(launch, probe, box)
    meas, upper = first["/cstr/plant/measurements"], first["/cstr/mv"]
    names = names_of(meas[0])
    y = np.array([list(m.data) for m in meas])
    T, Q = y[:, names.index("T")], y[:, names.index("Q")]
    assert len(upper) >= 80  # the MPC answered every 10th plant step
    end = y[-40:].mean(axis=0)
    F_end = float(np.mean([_named(m)["F"] for m in upper[-4:]]))
    T_end = end[names.index("T")]
    assert T_end == pytest.approx(380.0, abs=0.1)
    assert end[names.index("conversion")] == pytest.approx(0.85, abs=0.003)
    assert F_end == pytest.approx(3.812, rel=0.01)
    p_end = float(plant_profit(T_end, F_end, 1.2e10, 3.5e9)[0])
    assert (35993.2 - p_end) / 35993.2 < 0.01
    assert Q.max() == pytest.approx(1000.0)  # saturated on the way up...
    assert T.max() < 380.0 + 1.0  # ...and no windup overshoot past the limit
    pid_status = [s for m in first["/diagnostics"] for s in m.status if "pid_node" in s.name]
    assert any(diag_values(s).get("saturated") == "T" for s in pid_status)
    assert all(s.level == b"\x00" for s in pid_status[-50:])
    second = _run_full_hierarchy(launch, probe, box)
    moves = [np.array([list(m.data) for m in run["/cstr/plant/mv"]]) for run in (first, second)]
    assert moves[0].shape == moves[1].shape == (801, 2)
    assert np.array_equal(moves[0], moves[1])  # bit for bit


def test_multiproduct_rto_to_plant(launch, probe):
    """Section 3.3 as RTO-to-plant (config/multiproduct_rto.yaml): rto_node writes the
    steady-state plant's inputs, rate-limited, and ends on the optimum that
    test_economic.py checks on a dense grid (100 t/h, 400 K, 40 bar, 38.3 k$/h)."""
    scenario = CONFIG / "multiproduct_rto.yaml"
    mv = probe.subscribe(Float64MultiArray, "/plant/mv", qos.MOVES)
    meas = probe.subscribe(Float64MultiArray, "/plant/measurements", qos.MEASUREMENTS)
    rto = launch("rto_node", scenario, namespace="/plant", extra=SIM)
    # the whole run takes well under a second: the probe must read rto_node's moves first
    assert probe.spin_until(lambda: probe.node.count_publishers("/plant/mv") >= 1, 60.0)
    probe.spin_for(1.0)
    plant = launch(
        "plant_sim_node", scenario, namespace="/plant", extra=["-p", "min_subscribers:=2"]
    )
    assert probe.spin_until(lambda: len(mv) >= 9 and len(meas) >= 9, 60.0), (
        len(mv),
        len(meas),
        rto.output(),
    )
    assert plant.wait(60.0) == 0
    feed = [_named(m)["feed_rate"] for m in mv]
    assert feed[:4] == pytest.approx([70.0, 80.0, 90.0, 100.0])  # 10 t/h per execution
    last = _named(mv[-1])
    assert last["feed_rate"] == pytest.approx(100.0, abs=1e-6)
    assert last["pressure"] == pytest.approx(40.0, abs=1e-6)
    T = np.linspace(350.0, 450.0, 20001)  # independent: the yield model on a dense grid
    from chem_apc.models import create_model

    model = create_model("multiproduct")
    n = T.size
    U = np.stack([np.full(n, 100.0), T, np.full(n, 40.0)])
    profit = np.asarray(model.profit.map(n)(np.zeros((0, n)), U, np.zeros((0, n)))).ravel()
    assert last["temperature"] == pytest.approx(T[np.argmax(profit)], abs=0.01)
    assert rto.signal(signal.SIGINT) == 0


SHORT = REPO / "test" / "data" / "scenarios" / "reactor_column_hierarchy_short.yaml"


@pytest.fixture(scope="module")
def two_short_runs(tmp_path_factory):
    """The short hierarchy (RTO -> linear MPC -> plant, RTO handshake, a measured feed
    step) run twice through the scenario runner."""
    out = tmp_path_factory.mktemp("short")
    runs = [run_scenario(SHORT, out / f"run{i}", "--no-report") for i in (1, 2)]
    return out, runs


def test_the_rto_handshake_makes_a_hierarchy_run_deterministic(two_short_runs):
    out, runs = two_short_runs
    for proc in runs:
        assert proc.returncode == 0, proc.stdout + proc.stderr  # every topic recorded
    bags = [read_bag(out / f"run{i}" / "bag") for i in (1, 2)]
    for bag in bags:
        steps = len(bag.clock)
        assert steps == 41
        for topic in ("measurements", "rto/measurements", "rto/ack", "mv", "disturbances"):
            assert bag.topics[f"/unit/{topic}"].count == steps, topic
        plant = [r for r in bag.diagnostics if r.name.endswith(": plant")]
        assert plant[-1].values["rto_ack_timeouts"] == "0"
        assert plant[-1].values["rto_acknowledged"] == str(steps)
    # the RTO's solve_time_s (wall clock) is the one value the runs do not share: compare skips it
    comparison = compare_bags(out / "run1" / "bag", out / "run2" / "bag")
    assert comparison.problems == [], comparison.problems


def test_the_rto_reoptimises_on_the_measured_feed_step(two_short_runs):
    out, _ = two_short_runs
    bag = read_bag(out / "run1" / "bag")
    targets = bag.series["/unit/targets/rto"]
    # executions every 10 min, and one more on the measured feed step at 15 min
    assert [t / 60e9 for t in targets.t_ns] == [0.0, 10.0, 15.0, 20.0, 30.0, 40.0]
    rto = [r for r in bag.diagnostics if "rto_node" in r.name]
    at_step = [r for r in rto if r.t_s == pytest.approx(15 * 60.0)]
    assert at_step and "measured disturbance change ['feed_rate 10 -> 12']" in at_step[0].message
    assert at_step[0].values["measured_disturbances"] == "feed_rate=12"
    econ = bag.series["/unit/rto/economics"]
    profit = dict(zip([t / 60e9 for t in econ.t_ns], econ.values[:, econ.names.index("profit")]))
    assert profit[15.0] > profit[10.0] + 50.0  # 2 t/h more feed: a better optimum
