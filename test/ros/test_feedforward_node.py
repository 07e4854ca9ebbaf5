"""Measured disturbances as feedforward over ROS (issue 12, point 7): plant_sim_node
publishes the feed temperature on ``disturbances``, mpc_node (nonlinear) takes it as
feedforward, in lockstep, through the scenario runner with the shipped
``config/cstr_feedforward.yaml``; and mpc_node alone against a probe that publishes good,
absurd, misnamed and missing disturbance messages."""

from __future__ import annotations

import signal

import numpy as np
import pytest
from rosharness import CONFIG, diag_values, run_scenario
from std_msgs.msg import Float64MultiArray

from chem_apc.bags.reader import read_bag
from chem_apc.ros import qos
from chem_apc.ros.messages import named_array

pytestmark = pytest.mark.ros

SCENARIO = CONFIG / "cstr_feedforward.yaml"
STEP_S = 600.0  # T_in 300 -> 308 K at t = 10 min
DT_S = 30.0


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("feedforward")
    proc = run_scenario(SCENARIO, out, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return read_bag(out / "bag")


def k_rate(T):
    return 1.0e10 * np.exp(-75000.0 / (8.314 * T))


def test_the_bag_holds_the_disturbances_of_every_step(bag):
    dist, meas = bag["/cstr/disturbances"], bag["/cstr/measurements"]
    assert dist.names == ("T_in",)
    assert len(dist) == len(meas) == 81
    assert np.array_equal(dist.t_s, meas.t_s)  # each published with its step
    t_in = dist.column("T_in")
    assert np.all(t_in[dist.t_s < STEP_S] == 300.0) and np.all(t_in[dist.t_s >= STEP_S] == 308.0)


def test_the_move_reacts_at_the_step_of_the_disturbance(bag):
    """At 10 min the plant's T has not moved yet (the step acts over the coming interval):
    feedback knows nothing; the feedforward move cuts the duty at that very step."""
    mv, meas = bag["/cstr/mv"], bag["/cstr/measurements"]
    assert np.array_equal(mv.t_s, meas.t_s)  # lockstep: each move answers its step
    q = dict(zip(mv.t_s, mv.column("Q")))
    T_at_step = meas.column("T")[meas.t_s == STEP_S][0]
    assert abs(T_at_step - 360.0) < 0.3  # nothing for feedback to see (noise 0.05 K)
    cut = q[STEP_S - DT_S] - q[STEP_S]
    assert cut > 200.0, cut
    assert abs(q[STEP_S - DT_S] - q[STEP_S - 2 * DT_S]) < 0.25 * cut
    ds = [r for r in bag.diagnostics if r.name.endswith(": mpc")]
    at = [r for r in ds if r.t_s == STEP_S]
    before = [r for r in ds if r.t_s == STEP_S - DT_S]
    assert at and before
    assert at[-1].values["measured_disturbance_names"] == "T_in"
    assert float(at[-1].values["measured_disturbances"]) == 308.0
    assert float(before[-1].values["measured_disturbances"]) == 300.0
    q_target = [float(r.values["u_target"].split(",")[1]) for r in (before[-1], at[-1])]
    assert q_target[0] - q_target[1] > 0.8 * 4180.0 * 0.131 * 8.0  # the target jumps
    assert all(r.level == 0 for r in ds), {r.message for r in ds}


def test_offset_free_at_the_balances_steady_state(bag):
    """The last 5 min: T and C on their setpoints, and the duty closes the energy balance
    at the new feed temperature (computed here from the measured C, T and F)."""
    meas, mv = bag["/cstr/measurements"], bag["/cstr/mv"]
    end_y, end_u = meas.t_s >= 2100.0, mv.t_s >= 2100.0
    C, T = meas.column("C")[end_y].mean(), meas.column("T")[end_y].mean()
    F, Q = mv.column("F")[end_u].mean(), mv.column("Q")[end_u].mean()
    assert abs(C - 5.0) < 0.02 and abs(T - 360.0) < 0.2
    Q_balance = -4180.0 * F * (308.0 - T) - 50000.0 * k_rate(T) * C
    assert abs(Q - Q_balance) < 150.0, (Q, Q_balance)  # 150 kJ/min ~ 0.04 K/min
    assert Q < -3500.0


# ---------------------------------------------------------------------- bad disturbances
class FakePlant:
    """The probe as the plant: measurements, MV readback and disturbances."""

    def __init__(self, probe, ns="/cstr"):
        self.probe = probe
        node = probe.node
        self.meas = node.create_publisher(Float64MultiArray, f"{ns}/measurements", qos.MEASUREMENTS)
        self.dist = node.create_publisher(Float64MultiArray, f"{ns}/disturbances", qos.MEASUREMENTS)
        self.readback = node.create_publisher(Float64MultiArray, f"{ns}/mv_applied", qos.MOVES)
        self.mv = probe.subscribe(Float64MultiArray, f"{ns}/mv", qos.MOVES)
        self.diag = probe.subscribe_status(f"{ns}/mpc_node")  # every step's status

    def connect(self):
        pubs = (self.meas, self.dist, self.readback)
        assert self.probe.spin_until(
            lambda: all(p.get_subscription_count() > 0 for p in pubs), 30.0
        )
        self.probe.spin_for(0.3)
        self.readback.publish(named_array(("F", "Q"), (0.131, 105.0)))
        self.probe.spin_for(0.1)

    def step(self, disturbance=None, names=("T_in",), y=(5.0, 360.0)):
        """Publish (disturbance,) measurement; the move and the mpc status of its step."""
        n = len(self.mv)
        if disturbance is not None:
            self.dist.publish(named_array(names, disturbance))
        self.meas.publish(named_array(("C", "T"), y))
        assert self.probe.spin_until(lambda: len(self.mv) > n, 10.0), "no move"
        return np.array(self.mv[-1].data), self.status()

    def status(self):
        """The latest mpc status (after the move; diagnostics go out just before it)."""
        self.probe.spin_for(0.1)
        return [s for m in self.diag for s in m.status if s.name.endswith(": mpc")][-1]


def used(status) -> float:
    return float(diag_values(status)["measured_disturbances"])


def test_bad_missing_and_late_disturbances_never_stop_the_node(launch, probe):
    node = launch("mpc_node", SCENARIO, namespace="/cstr")
    plant = FakePlant(probe)
    plant.connect()
    _, status = plant.step([300.0])
    assert used(status) == 300.0 and status.level == b"\x00", status.message
    # the measurement first, its disturbances later: the step waits for them
    n = len(plant.mv)
    plant.meas.publish(named_array(("C", "T"), (5.0, 360.0)))
    probe.spin_for(0.3)
    assert len(plant.mv) == n  # deferred, not stepped on the old value
    plant.dist.publish(named_array(("T_in",), (304.0,)))
    assert probe.spin_until(lambda: len(plant.mv) > n, 10.0)
    assert used(plant.status()) == 304.0
    # absurd: refused like a NaN, the last good value used, WARN
    _, status = plant.step([1.0e300])
    assert status.level == b"\x01" and "refused" in status.message, status.message
    assert used(status) == 304.0
    # misnamed: a diagnostic naming both lists, the last good value used
    _, status = plant.step([10.0], names=("C_in",))
    assert "configured for" in status.message and used(status) == 304.0
    # none at all: after a bounded wait the step goes on with the last values (stale)
    _, status = plant.step(None)
    assert "stale input" in status.message and status.level == b"\x01", status.message
    _, status = plant.step(None)  # silent now: no more waiting, still reported
    assert "stale input" in status.message
    _, status = plant.step([306.0])
    assert "resumed" in status.message and used(status) == 306.0
    assert node.proc.poll() is None
    assert node.signal(signal.SIGINT) == 0


def test_disturbance_input_waits_refuses_and_goes_stale():
    """The node's bookkeeping (chem_apc.ros.feedforward) without processes: the lockstep
    wait, plausibility, a misnamed message, and the timer trigger's stale rule."""
    from chem_apc.models import create_model
    from chem_apc.ros.feedforward import DisturbanceInput

    model = create_model("nonlinear_cstr")
    ff = DisturbanceInput(("T_in",), [model.disturbances[1]])
    assert ff.should_wait()  # nothing yet: a measurement waits
    assert ff.receive(named_array(("T_in",), (305.0,))) == []
    assert not ff.should_wait()
    values, note = ff.for_step(True, 10.0)
    assert values.tolist() == [305.0] and note is None
    assert ff.should_wait()  # taken: the next measurement waits for the next message
    ff.time_out()
    assert not ff.should_wait()  # silent: no more waiting
    values, note = ff.for_step(True, 10.0)
    assert "stale input" in note and values.tolist() == [305.0]
    notes = ff.receive(named_array(("T_in",), (1.0e300,)))
    assert any("resumed" in n for n in notes) and any("refused" in n for n in notes)
    assert np.isnan(ff.for_step(True, 10.0)[0][0])  # NaN: the controller keeps the last good
    notes = ff.receive(named_array(("T_in", "C_in"), (300.0, 10.0)))
    assert any("configured for" in n for n in notes) and np.isnan(ff.take()[0])
    ff.receive(named_array(("T_in",), (302.0,)))
    ff.take()
    assert ff.for_step(False, 10.0)[1] is None  # timer: not stale within the timeout
    ff.last_wall -= 11.0
    assert "stale input" in ff.for_step(False, 10.0)[1]
