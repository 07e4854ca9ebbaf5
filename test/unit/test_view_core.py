"""The operator view's core (no ROS): what the tables say, what a request becomes, the token,
and the HTTP server (a real one on a free port of 127.0.0.1)."""

from __future__ import annotations

import http.client
import json
import math
import re
from importlib import resources

import pytest

from chem_apc.errors import ConfigError
from chem_apc.models.registry import create_model
from chem_apc.view.actions import plan
from chem_apc.view.server import TOKEN_HEADER, ActionResult, ViewServer, load_token
from chem_apc.view.state import ModelInfo, UnitView, ViewState

CONTROLLER = "/cstr/mpc_node: mpc"


def _unit(target_source: str = "operator") -> UnitView:
    unit = UnitView("/cstr")
    unit.model = ModelInfo.of(create_model("nonlinear_cstr"))
    unit.set_parameters(
        {
            "cv_names": ["C", "T"],
            "target_source": target_source,
            "enabled": True,
            "mv_lower": [],
            "cv_upper": [math.inf, 365.0],
            "mv_out_of_service": ["F"],
            "sample_time": 0.5,
        }
    )
    unit.add_samples("measurements", 60 * 10**9, ["C", "T"], [4.9, 359.5])
    unit.add_samples("mv_applied", 60 * 10**9, ["F", "Q"], [0.13, -5000.0])
    unit.add_status(
        60 * 10**9,
        CONTROLLER,
        1,
        "optimal; setpoint not reachable",
        {
            "status": "optimal",
            "setpoints": "5,360",
            "y_target": "4.95,359.9",
            "u_target": "0.131,-5000",
            "mv_targets": "nan,nan",
            "active_constraints": "Q:lower",
            "target_source": target_source,
        },
    )
    unit.add_prediction(60 * 10**9, ["C", "T"], [[4.9, 359.5], [4.93, 359.8], [4.95, 359.9]])
    return unit


def test_the_tables_show_value_setpoint_target_limits_prediction_and_status():
    snap = _unit().snapshot()
    c, t = snap["cvs"]
    assert (t["value"], t["setpoint"], t["target"], t["upper"]) == (359.5, 360.0, 359.9, 365.0)
    assert t["prediction_end"] == 359.9 and t["t_ns"] == 60 * 10**9 and t["unit"] == "K"
    assert c["upper"] is None and c["status"] == "in objective"
    f, q = snap["mvs"]
    assert f["status"] == "out of service" and not f["in_service"]
    assert q["status"] == "at lower limit" and q["lower"] == -5000.0  # the model's bound
    assert q["steady_state_target"] == -5000.0 and q["target"] is None
    ctl = snap["controller"]
    assert (ctl["node"], ctl["level"], ctl["target_source"]) == (
        "/cstr/mpc_node",
        "WARN",
        "operator",
    )
    pred = snap["trends"]["prediction"]
    assert pred["t_ns"] == [60 * 10**9, 90 * 10**9, 120 * 10**9]  # k x 0.5 min
    json.dumps(ViewState(["/cstr"]).snapshot())  # JSON-ready before anything arrived


def test_trends_keep_the_history_and_start_anew_when_sim_time_goes_back():
    unit = UnitView("/cstr", history_s=60.0)
    for k in range(10):
        unit.add_samples("measurements", k * 30 * 10**9, ["C", "T"], [1.0, float(k)])
    assert unit.snapshot()["trends"]["measurements"]["t_ns"] == [
        210 * 10**9,
        240 * 10**9,
        270 * 10**9,
    ]
    unit.add_samples("measurements", 0, ["C", "T"], [2.0, 350.0])
    assert unit.snapshot()["trends"]["measurements"]["t_ns"] == [0]


def test_requests_become_parameter_changes_or_targets_or_a_refusal():
    unit = _unit()
    assert plan(unit, {"action": "enable", "value": False}).parameters == {"enabled": False}
    assert plan(unit, {"action": "mv_mode", "name": "F", "in_service": True}).parameters == {
        "mv_out_of_service": []
    }
    assert plan(unit, {"action": "cv_mode", "name": "T", "in_objective": False}).parameters == {
        "cv_out_of_objective": ["T"]
    }
    low = plan(unit, {"action": "limit", "kind": "mv_lower", "name": "Q", "value": -4000})
    assert low.parameters == {"mv_lower": [0.02, -4000.0]}  # filled from the model's bounds
    high = plan(unit, {"action": "limit", "kind": "cv_upper", "name": "C", "value": 6})
    assert high.parameters == {"cv_upper": [6.0, 365.0]}
    assert plan(unit, {"action": "setpoint", "name": "T", "value": 355}).targets == {"T": 355.0}
    owned = plan(_unit("rto"), {"action": "setpoint", "name": "T", "value": 355})
    assert not owned.targets and "come from 'rto'" in owned.refusal
    for bad in (
        {"action": "reboot"},
        {"action": "enable", "value": "yes"},
        {"action": "limit", "kind": "mv_lower", "name": "X", "value": 1},
        {"action": "limit", "kind": "mv_lower", "name": "Q", "value": True},
        {"action": "setpoint", "name": "T", "value": float("nan")},
    ):
        with pytest.raises(ValueError):
            plan(unit, bad)


def test_the_token_is_new_or_read_from_the_users_file(tmp_path):
    assert len(load_token("")) >= 32 and load_token("") != load_token("")
    good = tmp_path / "token"
    good.write_text("a-long-enough-secret-token\n")
    assert load_token(str(good)) == "a-long-enough-secret-token"
    (tmp_path / "short").write_text("abc\n")
    with pytest.raises(ConfigError, match="at least 16"):
        load_token(str(tmp_path / "short"))
    with pytest.raises(ConfigError, match="cannot be read"):
        load_token(str(tmp_path / "missing"))


def _request(server: ViewServer, method: str, path: str, body=None, headers=None):
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=10)
    data = json.dumps(body).encode() if body is not None else None
    conn.request(
        method, path, body=data, headers={"Content-Type": "application/json", **(headers or {})}
    )
    response = conn.getresponse()
    payload = response.read()
    conn.close()
    return response.status, payload


def test_the_server_serves_the_page_and_changes_only_with_the_token():
    done = []

    def act(request):
        done.append(request)
        return ActionResult(False, "refused by the node: because")

    server = ViewServer(lambda: {"units": []}, act, "s" * 24, "127.0.0.1", 0)
    server.start()
    try:
        status, page = _request(server, "GET", "/")
        assert status == 200 and b'<script src="app.js"' in page
        assert _request(server, "GET", "/api/state")[1] == b'{"units": []}'
        request = {"unit": "/cstr", "action": "enable", "value": False}
        status, body = _request(server, "POST", "/api/action", request)
        assert status == 403 and not done and "no valid token" in json.loads(body)["message"]
        status, _ = _request(server, "POST", "/api/action", request, {TOKEN_HEADER: "s" * 23})
        assert status == 403 and not done
        status, body = _request(server, "POST", "/api/action", request, {TOKEN_HEADER: "s" * 24})
        assert status == 409 and done == [request]
        assert json.loads(body) == {"ok": False, "message": "refused by the node: because"}
        status, _ = _request(server, "GET", "/api/state", headers={"Host": "attacker.example"})
        assert status == 421
    finally:
        server.close()


def test_the_page_loads_nothing_from_outside_the_package():
    static = resources.files("chem_apc.view").joinpath("static")
    for name in ("index.html", "app.js", "style.css"):
        text = static.joinpath(name).read_text()
        urls = set(re.findall(r"https?://[^\s\"'`]+", text))
        assert urls <= {"http://www.w3.org/2000/svg"}, (name, urls)  # SVG's namespace only


def test_the_docs_parameter_table_is_the_schemas():
    from pathlib import Path

    from chem_apc.config.docs import markdown_table
    from chem_apc.view.config import VIEW_SCHEMA

    text = (Path(__file__).resolve().parents[2] / "docs" / "operator_view.md").read_text()
    table = text.split("<!-- view-parameters -->\n")[1].split("<!-- /view-parameters -->")[0]
    assert table.strip() == markdown_table(VIEW_SCHEMA).strip()
