"""Sensitivity sweeps and study files: the chapter's two tables against independent
recomputation, a sweep on a user's own model, and bad study files."""

from __future__ import annotations

import csv
import os
import re
import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize, minimize_scalar

from chem_apc.errors import ConfigError
from chem_apc.studies.cli import main, run_study
from chem_apc.studies.spec import load_study, study_from_dict

ROOT = Path(__file__).resolve().parents[2]
STUDIES = ROOT / "config" / "studies"


def _read_csv(path: Path) -> list[dict]:
    with open(path) as fh:
        return list(csv.DictReader(fh))


# ------------------------------------------------------------------ independent optima
def _cstr_profit(T, F, feed_price):
    """3.2 CSTR profit [$/h] and conversion at steady state, closed form, by hand."""
    k1 = 1.2e10 * np.exp(-75000 / (8.314 * T))
    k2 = 3.5e9 * np.exp(-68000 / (8.314 * T))
    tau = 10.0 / F
    c_a = 1000.0 / (1 + (k1 + k2) * tau)
    c_b, c_c = k1 * tau * c_a, k2 * tau * c_a
    heat = F * 1000 * 4.18 * (T - 298) / 3600
    profit = 150 * F * c_b + 40 * F * c_c - feed_price * F * 1000 - 0.08 * heat
    return profit, 1 - c_a / 1000


def _cstr_optimum(feed_price):
    """Best (T, F, profit): Brent's method in F (up to the conversion limit) on a T grid."""
    best = (None, None, -np.inf)
    for T in np.linspace(320, 380, 121):
        k = 1.2e10 * np.exp(-75000 / (8.314 * T)) + 3.5e9 * np.exp(-68000 / (8.314 * T))
        f_max = min(5.0, 10.0 * k / (0.85 / 0.15))  # X = k tau / (1 + k tau) >= 0.85
        if f_max < 0.5:
            continue
        r = minimize_scalar(
            lambda F: -_cstr_profit(T, F, feed_price)[0],  # noqa: B023
            bounds=(0.5, f_max),
            method="bounded",
            options={"xatol": 1e-10},
        )
        if -r.fun > best[2]:
            best = (T, r.x, -r.fun)
    return best


def _multiproduct_profit(v, price_a):
    """3.3 plant profit [$/h] with the smooth mass-balance divisor, by hand."""
    feed, T, P = v
    f_t = np.exp(-0.005 * (T - 400) ** 2)
    a, b, c = 0.35 * f_t * (1 + 0.02 * (P - 20)), 0.45 * (2 - f_t), 0.20
    total = a + b + c
    s = 0.5 * (1 + total + np.sqrt((total - 1) ** 2 + 0.02**2))
    revenue = feed * (price_a * a + 500 * b + 300 * c) / s
    steam = feed * 2.5 * (T - 298) / 2000
    power = 50 * (P / 20) ** 0.8 + 10 * feed + 15
    cooling = feed * 500 / 40
    return revenue - 200 * feed - 25 * steam - 0.10 * power - 0.5 * cooling


def _multiproduct_optimum(price_a):
    axes = np.meshgrid(
        np.linspace(40, 100, 13), np.linspace(350, 450, 101), np.linspace(10, 40, 31), indexing="ij"
    )
    grid = _multiproduct_profit(axes, price_a)
    i = np.unravel_index(np.argmax(grid), grid.shape)
    start = [a[i] for a in axes]
    r = minimize(
        lambda v: -_multiproduct_profit(v, price_a),
        start,
        method="L-BFGS-B",
        bounds=[(40, 100), (350, 450), (10, 40)],
        options={"ftol": 1e-15, "gtol": 1e-10},
    )
    return r.x, -r.fun


@pytest.fixture(scope="module")
def cstr_table(tmp_path_factory):
    out = tmp_path_factory.mktemp("cstr")
    paths = run_study(load_study(STUDIES / "cstr_feed_price.yaml"), out)
    return paths, _read_csv(paths["csv"])


def test_cstr_feed_price_end_points_match_an_independent_optimum(cstr_table):
    paths, rows = cstr_table
    assert [float(r["feed_price"]) for r in rows] == list(np.linspace(40, 70, 31))
    assert all(r["status"] == "optimal" for r in rows)
    for row in (rows[0], rows[-1], rows[10], rows[20]):  # 40 and 70 $/kg, and 50, 60
        T, F, profit = _cstr_optimum(float(row["feed_price"]))
        assert float(row["profit"]) == pytest.approx(profit, rel=1e-6, abs=1e-3)
        assert float(row["T"]) == pytest.approx(T, abs=1e-3)
        assert float(row["F"]) == pytest.approx(F, abs=1e-4)
    # At 40 $/kg the conversion limit is active, at 70 $/kg the flow's lower bound.
    assert "conversion" in rows[0]["active"].split(";")
    assert "F" in rows[-1]["active"].split(";") and float(rows[-1]["profit"]) < 0
    assert paths["png"].read_bytes()[:4] == b"\x89PNG"
    assert "Active-set changes" in paths["md"].read_text()


def test_multiproduct_price_end_points_match_an_independent_optimum(tmp_path):
    paths = run_study(load_study(STUDIES / "multiproduct_price_a.yaml"), tmp_path)
    rows = _read_csv(paths["csv"])
    assert [float(r["price_A"]) for r in rows] == list(np.linspace(600, 1000, 9))
    for row in (rows[0], rows[-1]):
        v, profit = _multiproduct_optimum(float(row["price_A"]))
        assert float(row["profit"]) == pytest.approx(profit, rel=1e-7)
        assert float(row["feed_rate"]) == pytest.approx(v[0], abs=1e-4)
        assert float(row["temperature"]) == pytest.approx(v[1], abs=1e-2)
        assert float(row["pressure"]) == pytest.approx(v[2], abs=1e-4)
        assert set(row["active"].split(";")) == {"feed_rate", "pressure"}


# ------------------------------------------------------------------ a user's own model
USER_MODEL = '''
import casadi as ca
from chem_apc.models.base import Parameter, ProcessModel, Variable
from chem_apc.models.registry import register_model


@register_model
class StudyTestTank(ProcessModel):
    """A tank whose level follows the inflow q; product value grows as sqrt(level)."""

    name = "study_test_tank"
    states = (Variable("level", "m", 0.0, 20.0, 5.0),)
    inputs = (Variable("q", "m3/h", 0.0, 10.0, 5.0),)
    outputs = (Variable("level_out", "m", 0.0, 20.0, 5.0),)
    parameters = (Parameter("price", 1.0, "$/m3", "cost of the inflow"),)
    time_unit = "h"

    def dynamics(self, x, u, d):
        return [u["q"] - x["level"]]

    def measurement(self, x, u, d):
        return [x["level"]]

    def economics(self, x, u, d):
        return 10.0 * ca.sqrt(x["level"] + 1e-12) - self.p["price"] * u["q"]
'''


def test_sweep_on_a_users_own_model(tmp_path, capsys):
    module = tmp_path / "study_test_tank.py"
    module.write_text(textwrap.dedent(USER_MODEL))
    argv = [
        "sweep",
        "--model",
        "study_test_tank",
        "--model-module",
        str(module),
        "--parameter",
        "price",
        "--values",
        "1",
        "2",
        "3",
        "4",
        "--out",
        str(tmp_path),
    ]
    assert main(argv) == 0
    rows = _read_csv(tmp_path / "sweep_price.csv")
    for row in rows:
        p = float(row["price"])
        q = min((5.0 / p) ** 2, 10.0)  # d/dq (10 sqrt(q) - p q) = 0, clipped at 10
        assert float(row["q"]) == pytest.approx(q, rel=1e-6)
        assert float(row["level"]) == pytest.approx(q, rel=1e-6)
        assert float(row["profit"]) == pytest.approx(10 * np.sqrt(q) - p * q, rel=1e-6)
    assert rows[0]["active"] == "q" and rows[1]["active"] == ""


# ------------------------------------------------------------------ bad study files
GOOD_SWEEP = {
    "study": "sweep",
    "model": "cstr_rto",
    "sweep": {"parameter": "feed_price", "values": [40, 50]},
}
GOOD_PARETO = {
    "study": "pareto",
    "model": "yield_energy",
    "pareto": {"objectives": ["productivity", "energy"]},
}


def _with(doc: dict, section: str | None, **changes) -> dict:
    doc = {k: (dict(v) if isinstance(v, dict) else v) for k, v in doc.items()}
    (doc[section] if section else doc).update(changes)
    return doc


BAD = [
    (_with(GOOD_SWEEP, None, model="no_such_model"), "model:", "no_such_model"),
    (_with(GOOD_SWEEP, "sweep", parameter="no_such_price"), "sweep.parameter:", "no_such_price"),
    (_with(GOOD_SWEEP, "sweep", values=[]), "sweep:", "empty"),
    (
        _with(
            GOOD_SWEEP,
            None,
            sweep={"parameter": "feed_price", "start": 40, "stop": 40, "points": 5},
        ),
        "sweep:",
        "empty",
    ),
    (
        _with(GOOD_PARETO, "pareto", objectives=["productivity", "profit"]),
        "pareto.objectives:",
        "profit",
    ),
    (_with(GOOD_PARETO, None, model="cstr_rto"), "pareto.objectives:", "declares no objective"),
    (_with(GOOD_SWEEP, None, parameters={"no_such": 1.0}), "parameters:", "no_such"),
    (_with(GOOD_SWEEP, None, executor="cluster"), "executor:", "cluster"),
    (_with(GOOD_SWEEP, None, sweeep={}), "sweeep:", "unknown key"),
    (_with(GOOD_SWEEP, "sweep", values=["forty"]), "sweep.values[0]:", "number"),
    (_with(GOOD_SWEEP, "sweep", limits={"no_such": [0, 1]}), "sweep.limits:", "no_such"),
    # malformed values: strings, nulls, quoted booleans, each one line naming the key
    (_with(GOOD_SWEEP, "sweep", limits={"T": ["low", 370]}), "sweep.limits.T[0]:", "'low'"),
    (_with(GOOD_SWEEP, "sweep", limits={"T": [None, 370]}), "sweep.limits.T[0]:", ".inf"),
    (_with(GOOD_SWEEP, "sweep", limits={"T": [330, "high"]}), "sweep.limits.T[1]:", "number"),
    (_with(GOOD_SWEEP, "sweep", limits={"T": [370, 330]}), "sweep.limits.T:", "lower <="),
    (_with(GOOD_SWEEP, "sweep", limits={"T": 370}), "sweep.limits.T:", "[lower, upper]"),
    (_with(GOOD_SWEEP, "sweep", values=[40, None]), "sweep.values[1]:", "number"),
    (_with(GOOD_SWEEP, "sweep", values="40, 50"), "sweep.values:", "list"),
    (_with(GOOD_SWEEP, "sweep", multistart="2"), "sweep.multistart:", "number"),
    (_with(GOOD_SWEEP, "sweep", parameter=None), "sweep.parameter:", "name"),
    (_with(GOOD_SWEEP, None, parameters={"feed_price": "60"}), "parameters.feed_price:", "60"),
    (_with(GOOD_SWEEP, None, workers="2"), "workers:", "number"),
    (_with(GOOD_SWEEP, None, title=5), "title:", "string"),
    (_with(GOOD_SWEEP, None, model=None), "model:", "registry name"),
    (_with(GOOD_SWEEP, None, study=None), "study:", "sweep"),
    (_with(GOOD_PARETO, "pareto", refine="false"), "pareto.refine:", "true or false"),
    (_with(GOOD_PARETO, "pareto", refine=None), "pareto.refine:", "true or false"),
    (_with(GOOD_PARETO, "pareto", exact_points="201"), "pareto.exact_points:", "number"),
    (_with(GOOD_PARETO, "pareto", objectives=["productivity", 5]), "pareto.objectives:", "two"),
    (
        _with(GOOD_PARETO, "pareto", choose={"weights": {"productivity": "1", "energy": 1}}),
        "pareto.choose.weights:",
        "numbers",
    ),
    (_with(GOOD_PARETO, "pareto", nsga2={"seed": None}), "pareto.nsga2.seed:", "number"),
    # a swept disturbance outside the range its model declares (T_feed: 273-340 K)
    (
        _with(GOOD_SWEEP, None, sweep={"parameter": "T_feed", "values": [300, 400]}),
        "sweep.values:",
        "[273, 340]",
    ),
    (
        _with(
            GOOD_SWEEP,
            None,
            sweep={"parameter": "T_feed", "start": 250, "stop": 330, "points": 3},
        ),
        "sweep.values:",
        "250 K",
    ),
]


@pytest.mark.parametrize("doc,key,detail", BAD)
def test_bad_study_file_stops_with_the_key_and_exit_2(doc, key, detail, tmp_path, capsys):
    import yaml

    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    assert main(["run", str(path), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert f"error: {key}" in err and detail in err
    assert not list(tmp_path.glob("bad*.csv"))
    with pytest.raises(ConfigError, match=re.escape(key)):
        study_from_dict(doc)


def test_a_quoted_name_is_the_fix_for_a_yaml_boolean_word(tmp_path, capsys):
    """An unquoted ``on`` is refused from the text (PyYAML would make it True)."""
    text = "study: sweep\nmodel: cstr_rto\nsweep: {parameter: feed_price, values: [40]}\n"
    bad = tmp_path / "bool.yaml"
    bad.write_text(text.replace("values: [40]", "values: [40], limits: {on: [0, 1]}"))
    assert main(["run", str(bad), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'on'" in err[0] and "quote" in err[0]
    good = tmp_path / "quoted.yaml"
    good.write_text(text.replace("values: [40]", "values: [40], limits: {'on': [0, 1]}"))
    with pytest.raises(ConfigError, match="sweep.limits: .*'on'"):  # now the model's check
        load_study(good)


def test_a_sweep_with_no_usable_point_exits_1_and_keeps_its_table(tmp_path, capsys):
    doc = _with(GOOD_SWEEP, "sweep", limits={"conversion": [0.999, 1.0], "T": [320.0, 321.0]})
    path = tmp_path / "nothing.yaml"
    import yaml

    path.write_text(yaml.safe_dump(doc))
    assert main(["run", str(path), "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "no point of the sweep is usable" in err and "infeasible" in err
    with open(tmp_path / "nothing.csv") as fh:
        statuses = [row["status"] for row in csv.DictReader(fh)]
    assert statuses == ["infeasible", "infeasible"]


def test_an_infinite_limit_is_how_to_say_no_limit():
    """The fix the null's message gives: ``-.inf`` (YAML) loads as no lower limit."""
    import yaml

    doc = yaml.safe_load(
        "study: sweep\nmodel: cstr_rto\n"
        "sweep: {parameter: feed_price, values: [40], limits: {T: [-.inf, 370]}}\n"
    )
    assert study_from_dict(doc).sweep.limits == (("T", (-np.inf, 370.0)),)


def test_good_study_files_load():
    for path in STUDIES.glob("*.yaml"):
        config = load_study(path)
        assert config.kind in ("sweep", "pareto")
        if config.kind == "pareto":
            assert config.pareto.exact_points >= 200


def test_the_installed_command_exits_non_zero_in_its_own_process(tmp_path):
    from ament_index_python.packages import get_package_prefix

    exe = Path(get_package_prefix("chem_apc")) / "lib" / "chem_apc" / "chem_apc_study"
    assert exe.is_file(), f"{exe} missing: rebuild with scripts/setup.sh"
    path = tmp_path / "bad.yaml"
    path.write_text("study: sweep\nmodel: no_such_model\n")
    proc = subprocess.run(
        [str(exe), "run", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env=dict(os.environ),
    )
    assert proc.returncode == 2, proc.stderr
    assert "error: model:" in proc.stderr and "no_such_model" in proc.stderr


def test_a_disturbance_can_be_swept():
    doc = {
        "study": "sweep",
        "model": "cstr_rto",
        "sweep": {"parameter": "C_A_in", "values": [900.0, 1000.0]},
    }
    from chem_apc.studies.sweep import run_sweep

    rows = run_sweep(study_from_dict(doc).sweep).rows
    assert [r["status"] for r in rows] == ["optimal", "optimal"]
    T, F, profit = _cstr_optimum(50.0)  # C_A_in = 1000 is the nominal feed
    assert rows[1]["profit"] == pytest.approx(profit, rel=1e-6)
    assert rows[0]["profit"] < rows[1]["profit"]
    assert rows[0]["conversion"] == pytest.approx(0.85, abs=1e-6)  # still the active limit
