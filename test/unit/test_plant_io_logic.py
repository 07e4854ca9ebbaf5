"""The plant connection's logic without a server: tag map checks, OPC UA quality, the
virtual DCS's loops and APC supervisor (counted in scans), the gateway's cycle verdicts
and its safety filter on writes."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from chem_apc.control.safety import SafetyFilter
from chem_apc.errors import ConfigError
from chem_apc.models.registry import create_model
from chem_apc.plant_io.dcs_config import dcs_config_from_dict, load_dcs_config
from chem_apc.plant_io.dcs_logic import ApcSupervisor, RegulatoryLoop
from chem_apc.plant_io.gateway_logic import GatewayLogic
from chem_apc.plant_io.quality import (
    STATUS_BAD,
    STATUS_UNCERTAIN,
    QualityTracker,
    Sample,
    WriteOutcome,
    severity,
)
from chem_apc.plant_io.tagmap import (
    APC_ON,
    APC_SHED,
    LOOP_AUTO,
    LOOP_CASCADE,
    load_tag_map,
    tag_map_from_dict,
)

CONFIG = Path(__file__).resolve().parents[2] / "config"


@pytest.fixture(scope="module")
def model():
    return create_model("nonlinear_cstr")


@pytest.fixture(scope="module")
def tags():
    return load_tag_map(CONFIG / "tagmap_cstr.yaml")


def test_shipped_tag_map_and_dcs_config_fit_the_model(model, tags):
    tags.check_against(model)
    load_dcs_config(CONFIG / "virtual_dcs_cstr.yaml").check_against(model)
    assert set(tags.read_nodes()) >= {"cv:C", "cv:T", "mv:F", "mv_mode:Q", "apc:status", "clock"}


def test_the_rto_plant_behind_the_dcs_fits_its_model_with_the_plants_own_kinetics():
    rto_model = create_model("cstr_rto")
    load_tag_map(CONFIG / "tagmap_cstr_rto.yaml").check_against(rto_model)
    cfg = load_dcs_config(CONFIG / "virtual_dcs_cstr_rto.yaml")
    cfg.check_against(rto_model)
    plant = create_model(cfg.model, cfg.model_parameters)  # as the DCS builds it
    assert plant.p["A1"] == pytest.approx(0.7 * rto_model.p["A1"])
    assert plant.p["A2"] == pytest.approx(0.9 * rto_model.p["A2"])
    # the initial state is that plant's steady state at the initial input (to 1e-3 relative)
    x0, u0 = np.array(cfg.initial_state), np.array(cfg.initial_input)
    rate = np.array(plant.f(x0, u0, plant.nominal_disturbance())).ravel()  # [kg/(m3 h)]
    assert np.max(np.abs(rate) * plant.sample_time / np.abs(x0)) < 1e-3
    with pytest.raises(ConfigError, match="give numbers"):
        dcs_config_from_dict({"model": "cstr_rto", "model_parameters": {"A1": "fast"}})
    with pytest.raises(ConfigError, match="no parameter"):
        create_model(
            "cstr_rto",
            dcs_config_from_dict(
                {"model": "cstr_rto", "model_parameters": {"A9": 1.0}}
            ).model_parameters,
        )


def test_tag_map_refuses_a_wrong_unit_a_missing_mv_and_unknown_keys(model, tags):
    import yaml

    data = yaml.safe_load((CONFIG / "tagmap_cstr.yaml").read_text())
    data["cvs"][1]["unit"] = "degC"
    with pytest.raises(ConfigError, match="unit 'degC' but the model's unit is 'K'"):
        tag_map_from_dict(data).check_against(model)
    data = yaml.safe_load((CONFIG / "tagmap_cstr.yaml").read_text())
    data["mvs"] = data["mvs"][:1]
    with pytest.raises(ConfigError, match="needs each of"):
        tag_map_from_dict(data).check_against(model)
    with pytest.raises(ConfigError, match="unknown keys"):
        tag_map_from_dict({**data, "samplng": 1})


def test_scaling_round_trips():
    t = tag_map_from_dict(
        {
            "model": "m",
            "apc": {"heartbeat": "a", "status": "b", "reason": "c", "on_request": "d"},
            "cvs": [{"name": "x", "node": "n", "unit": "u", "scale": 0.001, "offset": 2.0}],
            "mvs": [{"name": "u", "setpoint": "a", "readback": "b", "mode": "c", "unit": "u"}],
        }
    )
    s = t.cvs[0].scaling
    assert s.to_model(1500.0) == pytest.approx(3.5)
    assert s.to_tag(3.5) == pytest.approx(1500.0)


def test_quality_bad_uncertain_and_stale():
    assert [severity(0), severity(STATUS_UNCERTAIN), severity(STATUS_BAD)] == [
        "good",
        "uncertain",
        "bad",
    ]
    q = QualityTracker(stale_after_cycles=2)
    assert not q.judge("T", None).valid
    assert not q.judge("T", Sample(1.0, STATUS_BAD | 0x00310000, 1.0)).valid
    assert "uncertain" in q.judge("T", Sample(1.0, STATUS_UNCERTAIN, 2.0)).reason
    assert q.judge("T", Sample(1.0, 0, 3.0)).valid
    assert q.judge("T", Sample(1.0, 0, 3.0)).valid  # unchanged once
    stale = q.judge("T", Sample(1.0, 0, 3.0))  # unchanged twice: stale
    assert not stale.valid and "stale" in stale.reason
    assert q.judge("T", Sample(1.0, 0, 4.0)).valid  # advancing again


def test_loop_follows_its_setpoint_and_cascade_is_bumpless():
    loop = RegulatoryLoop("F", 0.02, 0.2, 0.131, tau_s=4.0, lambda_s=3.0)
    loop.sp = 0.15
    for _ in range(60):
        loop.scan(1.0)
    assert loop.pv == pytest.approx(0.15, abs=1e-6)
    assert loop.rsp == loop.sp  # auto: the remote setpoint tracks the local one
    loop.mode = LOOP_CASCADE
    op = loop.op
    loop.scan(1.0)
    assert loop.sp == 0.15 and loop.op == pytest.approx(op, abs=1e-6)


def test_supervisor_sheds_after_exactly_watchdog_scans_without_moving_setpoints():
    loops = [RegulatoryLoop("F", 0.02, 0.2, 0.131), RegulatoryLoop("Q", -5e3, 5e3, 105.0)]
    apc = ApcSupervisor(loops, watchdog_scans=5)
    assert apc.scan(None, on_request=True).refused_request  # no heartbeat yet: refused
    apc.scan(1, on_request=True)
    assert apc.status == APC_ON and all(lp.mode == LOOP_CASCADE for lp in loops)
    loops[0].rsp = 0.14
    for lp in loops:
        lp.scan(1.0)
    sp_before = [lp.sp for lp in loops]
    shed_scan = None
    for k in range(10):  # heartbeat stays at 1
        if apc.scan(1, False).shed_now:
            shed_scan = k + 1
            break
    assert shed_scan == 5 and apc.status == APC_SHED and apc.shed_after_scans == 5
    assert "heartbeat lost" in apc.reason
    assert all(lp.mode == LOOP_AUTO for lp in loops)
    for lp in loops:
        lp.scan(1.0)
    assert [lp.sp for lp in loops] == sp_before  # back to local on the same setpoint


def _samples(model, t: float, status=0, modes=LOOP_CASCADE, apc=APC_ON, y=(5.0, 360.0)):
    out = {f"cv:{n}": Sample(v, status, t) for n, v in zip(model.output_names, y)}
    out.update({"mv:F": Sample(0.131, 0, t), "mv:Q": Sample(105.0, 0, t)})
    out.update({f"mv_mode:{n}": Sample(float(modes), 0, t) for n in model.input_names})
    out["apc:status"] = Sample(float(apc), 0, t)
    return out


def _logic(model, tags, rate=(0.005, 50.0), **kw):
    lo, hi = model.bounds("inputs")
    return GatewayLogic(model, tags, SafetyFilter(lo, hi, rate, model.input_names, lo, hi), **kw)


def test_gateway_cycle_maps_quality_and_modes(model, tags):
    logic = _logic(model, tags)
    view = logic.cycle(_samples(model, 1.0), True)
    assert view.enabled and view.cv_out == () and view.mv_out == () and view.heartbeat == 1
    bad_t = _samples(model, 2.0)
    bad_t["cv:T"] = Sample(math.nan, STATUS_BAD, 2.0)
    view = logic.cycle(bad_t, True)
    assert view.cv_out == ("T",) and view.y[1] == 360.0  # last valid value, out of objective
    both = _samples(model, 3.0, status=STATUS_UNCERTAIN)
    view = logic.cycle(both, True)
    assert np.isnan(view.y).all()  # no valid CV: the controller holds
    auto_f = _samples(model, 4.0)
    auto_f["mv_mode:F"] = Sample(float(LOOP_AUTO), 0, 4.0)
    view = logic.cycle(auto_f, True)
    assert view.mv_out == ("F",) and view.enabled
    view = logic.cycle(_samples(model, 5.0, apc=APC_SHED), True)
    assert not view.enabled and not any(view.mv_in_service)


def test_gateway_writes_only_in_service_mvs_within_one_rate_limit(model, tags):
    logic = _logic(model, tags)
    auto_f = _samples(model, 1.0)
    auto_f["mv_mode:F"] = Sample(float(LOOP_AUTO), 0, 1.0)
    logic.cycle(auto_f, True)
    writes, _ = logic.setpoints([0.2, 1000.0])
    assert writes == {"Q": pytest.approx(155.0)}  # F not written; Q by one rate limit
    logic.cycle(_samples(model, 2.0), True)
    writes, notes = logic.setpoints([0.19, 105.0])
    assert writes["F"] == pytest.approx(0.136) and any("rate" in n for n in notes)


def test_failed_writes_latch_a_shed_and_auto_reengage_counts_good_cycles(model, tags):
    logic = _logic(
        model, tags, failed_writes_to_shed=2, reengage="auto", reengage_after_good_cycles=3
    )
    logic.cycle(_samples(model, 1.0), True)
    logic.record([WriteOutcome("F", 0.14, "refused", "BadNotWritable")])
    assert not logic.shed_latched
    notes = logic.record([WriteOutcome("F", 0.14, "unconfirmed", "late")])
    assert logic.shed_latched and any("heartbeat stopped" in n for n in notes)
    assert logic.cycle(_samples(model, 2.0), True).heartbeat is None  # no heartbeat: shed
    requests = [logic.cycle(_samples(model, 3.0 + k, apc=APC_SHED), True) for k in range(4)]
    assert requests[0].heartbeat is not None  # DCS shed: the heartbeat lives again
    assert [v.request_on for v in requests] == [False, False, True, False]


def test_insecure_connection_needs_the_plainly_named_key(tags):
    from chem_apc.plant_io.client import ClientSecurity, PlantClient

    with pytest.raises(ConfigError, match="allow_insecure_connection: true"):
        PlantClient("opc.tcp://127.0.0.1:1/x", tags, ClientSecurity())
    from chem_apc.plant_io.dcs_config import DcsSecurity

    with pytest.raises(ConfigError, match="allow_insecure_connection: true"):
        DcsSecurity().check()


def test_the_runner_takes_the_gateway_as_the_plant_role():
    from chem_apc.ros.runner_scenario import is_plant, parse_scenario

    scenario = parse_scenario(CONFIG / "cstr_opcua_demo.yaml")
    plants = [n.executable for n in scenario.nodes if is_plant(n)]
    assert plants == ["opcua_gateway_node"] and scenario.nodes[-1].executable == plants[0]


def test_asyncua_is_imported_only_in_plant_io():
    root = CONFIG.parent / "chem_apc"
    users = sorted(
        str(p.relative_to(root))
        for p in root.rglob("*.py")
        if "import asyncua" in p.read_text() or "from asyncua" in p.read_text()
    )
    assert users and all(u.startswith("plant_io/") for u in users), users


def test_static_peers_profile_lists_the_peers_and_no_multicast():
    import xml.etree.ElementTree as ET

    from chem_apc.ros.dds_profiles import static_peers_profile_text

    text = static_peers_profile_text("10.77.3.2", ["10.77.3.1"])
    root = ET.fromstring(text)
    addresses = [e.text for e in root.iter("{http://www.eprosima.com}address")]
    assert {"10.77.3.1", "10.77.3.2", "127.0.0.1"} <= set(addresses)
    assert "Multicast" not in text and "SHM" not in text
    with pytest.raises(ConfigError, match="not an IPv4 address"):
        static_peers_profile_text("plant-host", ["10.0.0.1"])
