"""chem_apc.bags: recording, reading, corruption handling, KPIs and regression comparison.

Bags are checked independently with the ``mcap`` + ``mcap_ros2`` readers; KPIs against
hand computations and a closed-form integral.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from chem_apc.bags import BagError, BagWriter, read_bag, topics
from chem_apc.bags.reader import typestore
from chem_apc.bags.report import compare_bags, compute_kpis, write_report
from chem_apc.bags.writer import (
    array2d_msg,
    clock_msg,
    diagnostic_array_msg,
    named_array_msg,
    serialize,
)
from chem_apc.errors import ChemApcError, ConfigError

F64 = "std_msgs/msg/Float64MultiArray"
CLOCK = "rosgraph_msgs/msg/Clock"
DIAG = "diagnostic_msgs/msg/DiagnosticArray"
NS = 500_000_000  # 0.5 s steps, in ns
MEAS = ("T", "C_A")


def _content(n: int = 12, seed: int = 0) -> dict:
    """Seeded content of a small closed-loop-like run."""
    rng = np.random.default_rng(seed)
    return {
        "stamps": [k * NS + 17 for k in range(n)],  # odd ns: stamps must survive exactly
        "y": rng.normal(size=(n, 2)) * [5.0, 0.1] + [350.0, 0.5],
        "u": rng.uniform(90.0, 110.0, size=(n, 1)),
        "pred": rng.normal(size=(n, 4, 2)),
        "levels": [int(x) for x in rng.integers(0, 4, size=n)],
    }


def _write(path: Path, content: dict, storage: str = "mcap") -> BagWriter:
    with BagWriter(path, storage=storage) as bag:
        for topic, msgtype in [
            ("/clock", CLOCK),
            ("/cstr/measurements", F64),
            ("/cstr/mv", F64),
            ("/cstr/setpoints", F64),
            ("/cstr/disturbances", F64),
            ("/cstr/mpc/prediction", F64),
            ("/diagnostics", DIAG),
        ]:
            bag.add_topic(topic, msgtype)
        for k, t in enumerate(content["stamps"]):
            bag.write_message("/clock", t, clock_msg(t))
            bag.write_message("/cstr/measurements", t, named_array_msg(MEAS, content["y"][k]))
            bag.write_message("/cstr/mv", t, named_array_msg(["F"], content["u"][k]))
            if k % 5 == 0:
                bag.write_message("/cstr/setpoints", t, named_array_msg(["T"], [350.0 + k]))
            bag.write_message("/cstr/disturbances", t, named_array_msg([], []))  # empty data
            bag.write_message("/cstr/mpc/prediction", t, array2d_msg(MEAS, content["pred"][k]))
            status = {
                "name": "mpc_node",
                "level": content["levels"][k],
                "message": f"step {k}",
                "values": {"solve_time_s": 0.001 * k, "iterations": k},
            }
            bag.write_message("/diagnostics", t, diagnostic_array_msg(t, [status]))
    return bag


def _check_content(data, content: dict) -> None:
    stamps = np.asarray(content["stamps"], dtype=np.int64)
    meas = data["/cstr/measurements"]
    assert meas.names == MEAS
    assert np.array_equal(meas.t_ns, stamps)
    assert np.array_equal(meas.t_s, stamps * 1e-9)
    assert np.array_equal(meas.values, content["y"])  # bit-exact float64
    assert np.array_equal(data["/cstr/mv"].values, content["u"])
    sp = data["/cstr/setpoints"]
    assert np.array_equal(sp.t_ns, stamps[::5])
    assert np.array_equal(sp.column("T"), 350.0 + np.arange(len(stamps))[::5])
    dist = data["/cstr/disturbances"]
    assert dist.names == () and dist.values.shape == (len(stamps), 0)
    preds = data.predictions["/cstr/mpc/prediction"]
    assert [p.names for p in preds] == [MEAS] * len(stamps)
    assert all(np.array_equal(p.values, v) for p, v in zip(preds, content["pred"]))
    assert np.array_equal(data.clock.values[:, 0], stamps * 1e-9)
    assert [(d.name, d.level, d.message) for d in data.diagnostics] == [
        ("mpc_node", lvl, f"step {k}") for k, lvl in enumerate(content["levels"])
    ]
    assert float(data.diagnostics[3].values["solve_time_s"]) == 0.003
    assert data.problems == [] and data.left_out == {}


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_round_trip_values_names_stamps_exact(tmp_path, storage):
    content = _content()
    _write(tmp_path / "run", content, storage)
    suffix = ".mcap" if storage == "mcap" else ".db3"
    assert (tmp_path / "run" / f"run{suffix}").is_file()
    _check_content(read_bag(tmp_path / "run"), content)
    listed = {s.topic: (s.msgtype, s.count) for s in topics(tmp_path / "run")}
    assert listed["/cstr/setpoints"] == (F64, 3)
    assert listed["/diagnostics"] == (DIAG, 12)
    assert len(listed) == 7


def test_mcap_and_sqlite3_bags_compare_equal(tmp_path):
    content = _content()
    _write(tmp_path / "a", content, "mcap")
    _write(tmp_path / "b", content, "sqlite3")
    result = compare_bags(tmp_path / "a", tmp_path / "b", rtol=0.0, atol=0.0)
    assert result.passed, result.summary()
    assert result.max_abs_diff["/cstr/measurements"] == {"T": 0.0, "C_A": 0.0}


def test_mcap_read_independently_with_mcap_ros2(tmp_path):
    content = _content()
    _write(tmp_path / "run", content)
    meta = (tmp_path / "run" / "metadata.yaml").read_text()
    assert "version: 9" in meta and "storage_identifier: mcap" in meta
    assert meta.count("RIHS01_") == 7
    seen: dict[str, list] = {}
    with open(tmp_path / "run" / "run.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        schemas = {s.name: s.encoding for s in reader.get_summary().schemas.values()}
        assert schemas == {F64: "ros2msg", CLOCK: "ros2msg", DIAG: "ros2msg"}
        for _schema, channel, message, msg in reader.iter_decoded_messages():
            seen.setdefault(channel.topic, []).append((message.log_time, msg))
    stamps = content["stamps"]
    meas = seen["/cstr/measurements"]
    assert [t for t, _ in meas] == stamps
    assert all(
        m.layout.dim[0].label == "T,C_A"
        and m.layout.dim[0].size == 2
        and m.layout.dim[0].stride == 2
        for _, m in meas
    )
    assert np.array_equal([list(m.data) for _, m in meas], content["y"])
    pred = seen["/cstr/mpc/prediction"][2][1]
    assert [(d.label, d.size, d.stride) for d in pred.layout.dim] == [
        ("steps", 4, 8),
        ("T,C_A", 2, 2),
    ]
    assert np.array_equal(np.reshape(pred.data, (4, 2)), content["pred"][2])
    assert [len(m.data) for _, m in seen["/cstr/disturbances"]] == [0] * len(stamps)
    clock = seen["/clock"][3][1].clock
    assert clock.sec * 10**9 + clock.nanosec == stamps[3]
    status = seen["/diagnostics"][5][1].status[0]
    assert (status.name, status.level) == ("mpc_node", content["levels"][5])
    assert {kv.key: kv.value for kv in status.values}["iterations"] == "5"


def _tree_bytes(bag: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(bag.iterdir())}


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_same_content_gives_identical_bytes(tmp_path, storage):
    _write(tmp_path / "1" / "run", _content(), storage)
    _write(tmp_path / "2" / "run", _content(), storage)
    first, second = _tree_bytes(tmp_path / "1" / "run"), _tree_bytes(tmp_path / "2" / "run")
    assert first == second
    _write(tmp_path / "3" / "run", _content(seed=1), storage)
    assert _tree_bytes(tmp_path / "3" / "run") != first  # the check can fail


def _dirty_padding(msg) -> tuple[bytes, bytes]:
    """(clean CDR, the same with every padding byte set to 0xAA), as rclpy may leave it.

    A byte is padding if changing it leaves the decoded message unchanged.
    """
    clean = serialize(msg)
    store = typestore()
    ref = store.deserialize_cdr(clean, msg.__msgtype__)
    dirty = bytearray(clean)
    for i in range(4, len(clean)):  # bytes 0..3: the encapsulation header
        trial = bytearray(clean)
        trial[i] = 0xAA
        try:
            decoded = store.deserialize_cdr(bytes(trial), msg.__msgtype__)
        except Exception:  # noqa: BLE001 - not a padding byte
            continue
        if _same(decoded, ref):
            dirty[i] = 0xAA
    return clean, bytes(dirty)


def _same(a, b) -> bool:
    """Exact equality of decoded messages (arrays bit for bit)."""
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.tobytes() == b.tobytes()
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if hasattr(a, "__dataclass_fields__"):
        return all(_same(getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__)
    return type(a) is type(b) and a == b


def test_write_raw_reserialises_dirty_padding(tmp_path):
    msgs = [
        named_array_msg(["T"], [1.5]),
        named_array_msg(["T"], [2.5]),
        diagnostic_array_msg(7, [{"name": "a", "level": 1, "values": {"k": "v"}}]),
    ]
    pairs = [_dirty_padding(m) for m in msgs]
    assert all(clean != dirty for clean, dirty in pairs)  # padding exists and was dirtied
    for name, which in (("clean", 0), ("dirty", 1)):
        with BagWriter(tmp_path / name / "run") as bag:
            bag.add_topic("/cstr/measurements", F64)
            bag.add_topic("/diagnostics", DIAG)
            for k, pair in enumerate(pairs):
                topic = "/diagnostics" if k == 2 else "/cstr/measurements"
                assert bag.write_raw(topic, 10 * k, pair[which])
    assert _tree_bytes(tmp_path / "clean" / "run") == _tree_bytes(tmp_path / "dirty" / "run")
    assert read_bag(tmp_path / "dirty" / "run")["/cstr/measurements"].column("T").tolist() == [
        1.5,
        2.5,
    ]


def test_write_raw_skips_and_counts_bad_bytes(tmp_path):
    good = [serialize(named_array_msg(MEAS, [300.0 + k, 0.1 * k])) for k in range(4)]
    bad = [
        good[0][:-3],  # truncated
        good[0][:4] + b"\xff\xff\xff\x7f" + good[0][8:],  # absurd sequence length
        b"\x07\x07\x00\x00" + good[0][4:],  # unknown encapsulation
        good[0] + b"\x00" * 8,  # stray trailing bytes
        b"",
    ]
    with BagWriter(tmp_path / "run") as bag:
        bag.add_topic("/cstr/measurements", F64)
        written = []
        for k in range(4):
            written.append(bag.write_raw("/cstr/measurements", k * NS, good[k]))
            if k < 3:
                written.append(bag.write_raw("/cstr/measurements", k * NS + 1, bad[k]))
        written += [bag.write_raw("/cstr/measurements", 9 * NS, b) for b in bad[3:]]
    assert written.count(True) == 4 and written.count(False) == 5
    assert bag.skipped == 5 and len(bag.errors) == 5 and bag.counts == {"/cstr/measurements": 4}
    assert all("/cstr/measurements" in e and F64 in e for e in bag.errors)
    series = read_bag(tmp_path / "run")["/cstr/measurements"]
    assert series.t_ns.tolist() == [k * NS for k in range(4)]
    assert np.array_equal(series.values, [[300.0 + k, 0.1 * k] for k in range(4)])


def test_mismatching_messages_are_reported_not_mixed(tmp_path):
    with BagWriter(tmp_path / "run") as bag:
        bag.add_topic("/cstr/measurements", F64)
        bag.write_message("/cstr/measurements", 0, named_array_msg(MEAS, [1.0, 2.0]))
        bag.write_message("/cstr/measurements", 1, named_array_msg(["C_A", "T"], [2.0, 1.0]))
        bag.write_message("/cstr/measurements", 2, named_array_msg(["T"], [1.0]))
        broken = named_array_msg(MEAS, [1.0, 2.0])
        broken.data = np.array([1.0, 2.0, 3.0])  # layout says 2 values
        bag.write_message("/cstr/measurements", 3, broken)
        bag.write_message("/cstr/measurements", 4, array2d_msg(MEAS, np.ones((2, 2))))
        bag.write_message("/cstr/measurements", 5, named_array_msg(MEAS, [3.0, 4.0]))
    data = read_bag(tmp_path / "run")
    series = data["/cstr/measurements"]
    assert series.names == MEAS and series.t_ns.tolist() == [0, 5]
    assert np.array_equal(series.values, [[1.0, 2.0], [3.0, 4.0]])
    assert data.left_out == {"/cstr/measurements": 4} and len(data.problems) == 4
    assert "['C_A', 'T'] differ" in data.problems[0] and "has 3" in data.problems[2]


def test_refuses_to_overwrite_and_misuse(tmp_path):
    _write(tmp_path / "run", _content(n=2))
    before = _tree_bytes(tmp_path / "run")
    with pytest.raises(BagError, match="never overwritten"):
        BagWriter(tmp_path / "run")
    (tmp_path / "file").write_text("x")
    with pytest.raises(BagError, match="exists already"):
        BagWriter(tmp_path / "file", storage="sqlite3")
    assert _tree_bytes(tmp_path / "run") == before
    with pytest.raises(ConfigError, match="mcap"):
        BagWriter(tmp_path / "new", storage="rosbag1")
    with BagWriter(tmp_path / "new") as bag:
        with pytest.raises(BagError, match="add_topic"):
            bag.write_message("/x", 0, clock_msg(0))
        bag.add_topic("/clock", CLOCK)
        bag.add_topic("/clock", CLOCK)  # same type again: fine
        with pytest.raises(BagError, match="recorded as"):
            bag.add_topic("/clock", F64)
        with pytest.raises(BagError, match="not in the ROS 2 Jazzy typestore"):
            bag.add_topic("/y", "std_msgs/msg/NoSuchType")
        with pytest.raises(BagError, match="carries rosgraph_msgs/msg/Clock"):
            bag.write_message("/clock", 0, named_array_msg(["a"], [1.0]))
        with pytest.raises(BagError, match="integer number of nanoseconds"):
            bag.write_message("/clock", -1, clock_msg(0))
    with pytest.raises(BagError, match="commas"):
        named_array_msg(["a,b"], [1.0])


def test_bag_is_closed_when_the_block_raises(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with BagWriter(tmp_path / "run") as bag:
            bag.add_topic("/cstr/mv", F64)
            bag.write_message("/cstr/mv", 5, named_array_msg(["F"], [1.0]))
            raise KeyboardInterrupt
    assert read_bag(tmp_path / "run")["/cstr/mv"].values.tolist() == [[1.0]]


# -- corrupt and truncated bags ---------------------------------------------------------------


def _small_bag(tmp_path: Path, storage: str = "mcap") -> Path:
    with BagWriter(tmp_path / "orig", storage=storage) as bag:
        bag.add_topic("/cstr/measurements", F64)
        bag.add_topic("/clock", CLOCK)
        for k in range(3):
            bag.write_message("/clock", k * NS, clock_msg(k * NS))
            bag.write_message("/cstr/measurements", k * NS, named_array_msg(MEAS, [k, -k]))
    return tmp_path / "orig"


def _damaged(orig: Path, dest: Path, edit) -> Path:
    shutil.copytree(orig, dest)
    old = next(p for p in dest.iterdir() if p.suffix in (".mcap", ".db3"))
    store = old.rename(old.with_name(dest.name + old.suffix))
    meta = dest / "metadata.yaml"
    meta.write_text(meta.read_text().replace("orig.", f"{dest.name}."))
    edit(store, meta)
    return dest


def _chop(n: int):
    return lambda f, m: f.write_bytes(f.read_bytes()[:-n])


def _garble(offset: int, length: int = 16):
    def edit(f: Path, m: Path) -> None:
        b = bytearray(f.read_bytes())
        b[offset : offset + length] = bytes(x ^ 0xFF for x in b[offset : offset + length])
        f.write_bytes(bytes(b))

    return edit


def _edit_meta(old: str, new: str):
    return lambda f, m: m.write_text(m.read_text().replace(old, new))


DAMAGE = {
    "chop_1": _chop(1),
    "chop_40": _chop(40),
    "chop_half": lambda f, m: f.write_bytes(f.read_bytes()[: f.stat().st_size // 2]),
    "empty_file": lambda f, m: f.write_bytes(b""),
    "garble_header": _garble(0),
    "garble_profile": _garble(9, 8),
    "garble_last_value": lambda f, m: _garble(_last_value_offset(f), 1)(f, m),
    "no_metadata": lambda f, m: m.unlink(),
    "bad_yaml": lambda f, m: m.write_text("rosbag2_bagfile_information: [unclosed"),
    "count_mismatch": _edit_meta("message_count: 3", "message_count: 4"),
}


def _last_value_offset(f: Path) -> int:
    """Offset of the last float64 written (-2.0) in the file: a data byte, not structure."""
    return f.read_bytes().rindex(np.float64(-2.0).tobytes()) + 7


@pytest.mark.timeout(60)
@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_damaged_mcap_bag_raises_bag_error(tmp_path, damage):
    orig = _small_bag(tmp_path)
    bad = _damaged(orig, tmp_path / damage, DAMAGE[damage])
    with pytest.raises(BagError, match=str(bad)) as info:
        read_bag(bad)
    assert isinstance(info.value, ChemApcError) and isinstance(info.value, ValueError)


def test_damaged_value_is_caught_by_the_digest(tmp_path):
    orig = _small_bag(tmp_path)
    bad = _damaged(orig, tmp_path / "flip", DAMAGE["garble_last_value"])
    with pytest.raises(BagError, match="digest"):
        read_bag(bad)


@pytest.mark.timeout(60)
def test_byte_flips_are_caught_or_harmless(tmp_path):
    """Flip every third byte of a small MCAP bag (all record kinds are longer than three
    bytes): reading raises BagError or returns the same data, never anything else."""
    orig = _small_bag(tmp_path)
    ref = read_bag(orig)
    raw = (orig / "orig.mcap").read_bytes()
    bad = _damaged(orig, tmp_path / "flip", lambda f, m: None)
    target = bad / "flip.mcap"
    outcomes = {"error": 0, "same": 0}
    for i in range(0, len(raw), 3):
        b = bytearray(raw)
        b[i] ^= 0xFF
        target.write_bytes(bytes(b))
        try:
            data = read_bag(bad)
        except BagError:
            outcomes["error"] += 1
            continue
        series = data["/cstr/measurements"]
        assert np.array_equal(series.values, ref["/cstr/measurements"].values), i
        assert np.array_equal(series.t_ns, ref["/cstr/measurements"].t_ns), i
        assert np.array_equal(data.clock.values, ref.clock.values), i
        outcomes["same"] += 1
    # bytes the reader does not use (schema text, sequence numbers, publish times) are harmless
    assert outcomes["error"] > 50 and outcomes["same"] > 50, outcomes


@pytest.mark.timeout(60)
@pytest.mark.parametrize("damage", ["chop_half", "garble_header", "empty_file"])
def test_damaged_sqlite3_bag_raises_bag_error(tmp_path, damage):
    orig = _small_bag(tmp_path, "sqlite3")
    bad = _damaged(orig, tmp_path / damage, DAMAGE[damage])
    with pytest.raises(BagError, match=str(bad)):
        read_bag(bad)


def test_missing_bag_raises_bag_error(tmp_path):
    with pytest.raises(BagError, match="no such bag"):
        read_bag(tmp_path / "nothing")
    with pytest.raises(BagError, match="no such bag"):
        topics(tmp_path / "nothing")


# -- KPIs and report -------------------------------------------------------------------------


def _kpi_bag(path: Path, t_s, y, sp_t_s, sp, u, levels) -> Path:
    with BagWriter(path) as bag:
        for topic in ("/cstr/measurements", "/cstr/setpoints", "/cstr/mv"):
            bag.add_topic(topic, F64)
        bag.add_topic("/diagnostics", DIAG)
        for t, value in zip(sp_t_s, sp):
            bag.write_message("/cstr/setpoints", round(t * 1e9), named_array_msg(["T"], [value]))
        for k, t in enumerate(t_s):
            ns = round(t * 1e9)
            bag.write_message("/cstr/measurements", ns, named_array_msg(["T", "C"], [y[k], 0.0]))
            if k < len(u):
                bag.write_message("/cstr/mv", ns, named_array_msg(["F"], [u[k]]))
            if k < len(levels):
                bag.write_message(
                    "/diagnostics",
                    ns,
                    diagnostic_array_msg(ns, [{"name": "mpc", "level": levels[k]}]),
                )
    return path


def test_report_kpis_match_hand_computation(tmp_path):
    # t = 0..4 s, y = 0,0,1,2,2; setpoint 2 from t=0, 3 from t=2.5 (held between samples)
    bag = _kpi_bag(
        tmp_path / "run",
        [0, 1, 2, 3, 4],
        [0, 0, 1, 2, 2],
        [0.0, 2.5],
        [2.0, 3.0],
        u=[1.0, 1.5, 0.7, 0.7, 0.9],
        levels=[0, 0, 1, 2],
    )
    report = write_report(
        bag,
        tmp_path / "out",
        namespace="/cstr",
        title="hand",
        mv_limits={"F": (0.8, 2.0)},
        final_window=2,
    )
    cv = report.kpis["cv"]["T"]
    # |e| = 2, 2, 1, 1, 1; trapezoid: (2+2)/2 + (2+1)/2 + (1+1)/2 + (1+1)/2 = 5.5
    # (the left-rectangle rule would give 6.0)
    assert cv["iae"] == pytest.approx(5.5, abs=1e-12)
    assert cv["final_mean_error"] == pytest.approx(-1.0) and cv["steady_state_std"] == 0.0
    assert "C" not in report.kpis["cv"]  # no setpoint, no CV KPIs
    mv = report.kpis["mv"]["F"]
    assert mv["max_abs_move"] == pytest.approx(0.8) and mv["outside_limits"] == 2
    assert report.kpis["diagnostics"]["by_level"] == {"OK": 2, "WARN": 1, "ERROR": 1, "STALE": 0}
    assert report.kpis["steps"] == 5 and report.kpis["iae_rule"] == "trapezoid"
    assert json.loads(report.kpis_json.read_text())["cv"]["T"]["iae"] == pytest.approx(5.5)
    assert report.png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    import matplotlib.image as mpimg

    height, width = mpimg.imread(report.png).shape[:2]
    assert (height, width) == (round(100 * (1.9 * 3 + 0.6)), 800)  # T, C and F subplots
    text = report.markdown.read_text()
    # e^2 = 4, 4, 1, 1, 1: ISE = 4 + 2.5 + 1 + 1 = 8.5; after the step to 3 at k = 3
    # (size 3 - 2 = 1) e stays at -1: the setpoint is never reached, so there is no
    # overshoot to speak of (not 0 %), and it never enters the 5 % band
    assert cv["ise"] == pytest.approx(8.5) and cv["overshoot_pct"] is None
    assert cv["reached"] is False and cv["settling_band"] == pytest.approx(0.05)
    assert cv["settling_time"] is None and cv["step_size"] == 1.0
    assert mv["travel"] == pytest.approx(0.5 + 0.8 + 0.0 + 0.2)
    assert (
        "# hand" in text
        and "| T | 5.5 | 8.5 | - (setpoint not reached) | not settled (± 0.05) | -1 | 0 |" in text
    )
    assert "report.png" in text and "time in s, no units" in text


def test_iae_matches_closed_form_first_order_response(tmp_path):
    # y = r (1 - exp(-t/tau)) towards r: IAE = r tau (1 - exp(-T/tau)) exactly
    r, tau, t_end, dt = 2.0, 3.0, 20.0, 0.02
    t = np.arange(0.0, t_end + dt / 2, dt)
    y = r * (1.0 - np.exp(-t / tau))
    bag = _kpi_bag(tmp_path / "run", t, y, [0.0], [r], u=[], levels=[])
    kpis = compute_kpis(read_bag(bag), "cstr")
    exact = r * tau * (1.0 - math.exp(-t_end / tau))
    # trapezoid error ~ T dt^2 max|e''| / 12 = 20 * 4e-4 * (2/9) / 12 = 1.5e-4
    assert kpis["cv"]["T"]["iae"] == pytest.approx(exact, abs=2e-4)
    window = len(t) // 10
    assert kpis["cv"]["T"]["final_mean_error"] == pytest.approx(np.mean(y[-window:] - r))
    assert kpis["mv"] == {} and kpis["diagnostics"]["by_level"]["OK"] == 0


def test_report_needs_the_namespace(tmp_path):
    bag = _kpi_bag(tmp_path / "run", [0, 1], [0, 0], [0.0], [1.0], u=[], levels=[])
    with pytest.raises(BagError, match="check the namespace"):
        write_report(bag, tmp_path / "out", namespace="/column")


# -- regression comparison --------------------------------------------------------------------


def test_compare_bags_detects_changes(tmp_path):
    content = _content()
    _write(tmp_path / "ref", content)
    assert compare_bags(tmp_path / "ref", tmp_path / "ref").passed
    changed = {**content, "y": content["y"].copy()}
    changed["y"][7, 1] += 1e-3
    _write(tmp_path / "changed", changed)
    result = compare_bags(tmp_path / "changed", tmp_path / "ref", rtol=1e-9, atol=1e-9)
    assert not result.passed
    assert result.max_abs_diff["/cstr/measurements"]["C_A"] == pytest.approx(1e-3, rel=1e-9)
    assert result.max_abs_diff["/cstr/measurements"]["T"] == 0.0
    assert len(result.problems) == 1 and "C_A differs" in result.problems[0]
    assert compare_bags(tmp_path / "changed", tmp_path / "ref", atol=2e-3).passed

    pred = {**content, "pred": content["pred"].copy()}
    pred["pred"][3, 2, 0] = np.nan
    _write(tmp_path / "nan", pred)
    result = compare_bags(tmp_path / "nan", tmp_path / "ref", atol=1.0)
    assert not result.passed and result.max_abs_diff["/cstr/mpc/prediction"]["T"] == math.inf

    _write(tmp_path / "short", _content(n=11))
    result = compare_bags(tmp_path / "short", tmp_path / "ref")
    assert not result.passed and any("x 11 vs" in p for p in result.problems)


def test_records_and_reports_a_simulated_run(tmp_path):
    """CSTR (the package's simulator) with a step in Q and in the T setpoint at k = 10:
    the report's KPIs, read back from the bag, equal those computed in memory."""
    from chem_apc.models.registry import create_model
    from chem_apc.sim.simulator import PlantSimulator

    model = create_model("nonlinear_cstr")
    sim = PlantSimulator(model, measurement_noise_std=0.05, seed=3)
    iq, it = model.index("inputs", "Q"), model.index("outputs", "T")
    ns_per_unit = model.seconds_per_time_unit * 1e9
    q_lo, q_hi = model.bounds("inputs")[0][iq], model.bounds("inputs")[1][iq]
    u, y, t_model = model.nominal_input(), sim.measure(), 0.0
    rows = []
    with BagWriter(tmp_path / "loop") as bag:
        for topic in ("/cstr/measurements", "/cstr/mv", "/cstr/setpoints"):
            bag.add_topic(topic, F64)
        for k in range(40):
            ns = round(t_model * ns_per_unit)
            r = 360.0 if k < 10 else 365.0
            if k in (0, 10):
                bag.write_message("/cstr/setpoints", ns, named_array_msg(["T"], [r]))
            if k == 10:
                u = u.copy()
                u[iq] += 50.0
            bag.write_message("/cstr/measurements", ns, named_array_msg(model.output_names, y))
            bag.write_message("/cstr/mv", ns, named_array_msg(model.input_names, u))
            rows.append((ns * 1e-9, y[it] - r, u[iq]))
            step = sim.step(u)
            y, t_model = step.y, step.t
    report = write_report(
        tmp_path / "loop", tmp_path / "out", mv_limits={"Q": (q_lo, q_hi)}, final_window=5
    )
    t_s, e, q = (np.array(c) for c in zip(*rows))
    absolute = np.abs(e)
    hand_iae = float(np.sum(0.5 * (absolute[1:] + absolute[:-1]) * np.diff(t_s)))
    kpis = report.kpis
    assert kpis["steps"] == 40 and kpis["duration_s"] == pytest.approx(39 * 30.0)
    assert kpis["cv"]["T"]["iae"] == pytest.approx(hand_iae, rel=1e-12)
    assert kpis["cv"]["T"]["final_mean_error"] == pytest.approx(np.mean(e[-5:]), rel=1e-12)
    assert kpis["cv"]["T"]["steady_state_std"] == pytest.approx(np.std(e[-5:]), rel=1e-12)
    assert kpis["mv"]["Q"]["max_abs_move"] == pytest.approx(np.max(np.abs(np.diff(q))))
    assert kpis["mv"]["Q"]["outside_limits"] == 0 and hand_iae > 10.0


def test_mcap_chunk_indexes_stay_on_disk_while_the_bag_is_written(tmp_path):
    """A long recording's memory stays flat: each checkpoint closes an MCAP chunk, and its
    index goes to a temporary file instead of a list in memory; the closed bag's summary
    (read by rosbags' reader and by the mcap library) still indexes every chunk."""
    from chem_apc.bags.spill import SpilledRecords

    bag = BagWriter(tmp_path / "long").open()
    bag.add_topic("/cstr/measurements", F64)
    storage = bag._writer.storage  # noqa: SLF001 - the rosbags storage this test inspects
    for k in range(300):
        bag.write_message("/cstr/measurements", k * 10**9, named_array_msg(["T"], [float(k)]))
        bag.checkpoint()
    assert isinstance(storage.chunks, SpilledRecords) and len(storage.chunks) == 300
    bag.close()
    meas = read_bag(tmp_path / "long")["/cstr/measurements"]
    assert np.array_equal(meas.column("T"), np.arange(300.0))
    with open(tmp_path / "long" / "long.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert len(summary.chunk_indexes) == 300
    assert sum(summary.statistics.channel_message_counts.values()) == 300


# -- killed recordings, writer thread, metadata -----------------------------------------------

_KILLED_WRITER = """
import os, signal, sys
from chem_apc.bags import BagWriter, named_array_msg
bag = BagWriter(sys.argv[1], storage=sys.argv[2]).open()
bag.add_topic("/cstr/measurements", "std_msgs/msg/Float64MultiArray")
for k in range(int(sys.argv[3])):
    bag.write_message("/cstr/measurements", k * 500_000_000, named_array_msg(["T"], [float(k)]))
bag.checkpoint()
for k in range(int(sys.argv[3]), 2 * int(sys.argv[3])):
    bag.write_message("/cstr/measurements", k * 500_000_000, named_array_msg(["T"], [float(k)]))
os.kill(os.getpid(), signal.SIGKILL)
"""


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_killed_writer_leaves_what_it_checkpointed_recoverable(tmp_path, storage):
    import subprocess
    import sys

    from chem_apc.bags.cli import main as bag_cli

    bag = tmp_path / "killed"
    proc = subprocess.run(
        [sys.executable, "-c", _KILLED_WRITER, str(bag), storage, "40"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == -9, proc.stderr
    assert not (bag / "metadata.yaml").exists()
    with pytest.raises(BagError):
        read_bag(bag)
    assert bag_cli(["recover", str(bag)]) == 0
    data = read_bag(tmp_path / "killed-recovered")
    meas = data["/cstr/measurements"]
    assert len(meas) == 40  # everything up to the checkpoint, nothing after it
    assert np.array_equal(meas.column("T"), np.arange(40.0))
    assert np.array_equal(meas.t_ns, np.arange(40) * 500_000_000)
    assert data.run_status.startswith("recovered from killed.")
    with pytest.raises(BagError, match="exists already"):
        from chem_apc.bags.recover import recover_bag

        recover_bag(bag)


def test_recover_refuses_a_file_with_nothing_in_it(tmp_path):
    from chem_apc.bags.recover import recover_bag

    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "empty.mcap").write_bytes(b"")
    with pytest.raises(BagError, match="no message could be recovered"):
        recover_bag(tmp_path / "empty")


def test_sqlite3_writer_thread_keeps_messages_from_other_threads(tmp_path):
    """The runner's bug: an sqlite3 bag written from an executor thread lost almost
    everything. All writes go through one writer thread now."""
    import threading

    from chem_apc.bags.writer_thread import BagWriterThread

    bag = BagWriterThread(tmp_path / "threads", storage="sqlite3")
    bag.add_topic("/cstr/measurements", F64)
    raw = [serialize(named_array_msg(["T"], [float(k)])) for k in range(300)]

    def produce(part: int) -> None:
        for k in range(part, 300, 3):
            bag.write_raw("/cstr/measurements", k * NS, raw[k])

    threads = [threading.Thread(target=produce, args=(i,)) for i in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    bag.set_custom_data("chem_apc.run_status", "complete")
    bag.close()
    data = read_bag(tmp_path / "threads")
    meas = data["/cstr/measurements"]
    assert len(meas) == 300 and sorted(meas.column("T")) == list(np.arange(300.0))
    assert data.run_status == "complete" and not data.cut_short


def test_metadata_carries_offered_qos_and_distro(tmp_path):
    import yaml
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    inf = QosTime(sec=9223372036, nsec=854775807)
    latched = Qos(
        QosHistory.UNKNOWN,
        0,
        QosReliability.RELIABLE,
        QosDurability.TRANSIENT_LOCAL,
        inf,
        inf,
        QosLiveliness.AUTOMATIC,
        inf,
        False,
    )
    for storage in ("mcap", "sqlite3"):
        path = tmp_path / storage
        with BagWriter(path, storage=storage) as bag:
            bag.add_topic("/cstr/setpoints", F64, [latched])
            bag.write_message("/cstr/setpoints", 0, named_array_msg(["T"], [360.0]))
        info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        assert info["ros_distro"] == "jazzy"
        (topic,) = info["topics_with_message_count"]
        (profile,) = topic["topic_metadata"]["offered_qos_profiles"]
        assert profile["durability"] == "transient_local" and profile["reliability"] == "reliable"
        assert profile["deadline"] == {"sec": 9223372036, "nsec": 854775807}
        assert read_bag(path).offered_qos["/cstr/setpoints"] == [latched]
    with open(tmp_path / "mcap" / "mcap.mcap", "rb") as f:  # the MCAP's own metadata copy
        (record,) = make_reader(f).iter_metadata()
    assert "ros_distro: jazzy" in record.metadata["serialized_metadata"]


# -- golden-bag comparison ------------------------------------------------------------------


def _answers(values: list[float], pred_scale: float = 1.0, status: str = "optimal"):
    from chem_apc.bags.regression import RawMessage

    out = []
    for k, v in enumerate(values):
        stamp = k * 60 * 1_000_000_000
        out.append(RawMessage("/column/mv", F64, stamp, serialize(named_array_msg(["L"], [v]))))
        pred = array2d_msg(["T"], np.full((3, 1), v * pred_scale))
        out.append(RawMessage("/column/mpc/prediction", F64, stamp, serialize(pred)))
        own = diagnostic_array_msg(  # the controller's own status topic, every step
            stamp,
            [
                {
                    "name": "/column/mpc_node: mpc",
                    "values": {"status": status, "u": v, "solve_time_ms": 0.1 * (k + 1)},
                }
            ],
        )
        out.append(RawMessage("/column/mpc_node/status", DIAG, stamp, serialize(own)))
        plant = diagnostic_array_msg(
            stamp, [{"name": "/column/plant_sim_node: plant", "values": {"step": k}}]
        )
        out.append(RawMessage("/diagnostics", DIAG, stamp, serialize(plant)))
    return out


def test_regression_comparison_names_topic_time_and_size():
    from chem_apc.bags.regression import compare_answers

    golden = _answers([0.1, 0.2, 0.3])
    fqns = ["/column/mpc_node"]
    same = compare_answers(golden, _answers([0.1, 0.2, 0.3]), "/column", fqns)
    assert same.passed, same.summary()
    assert same.compared == {
        "/column/mv": 3,
        "/column/mpc/prediction": 3,
        "statuses (nodes under test)": 3,
    }
    within = compare_answers(golden, _answers([0.1, 0.2, 0.3 + 5e-7]), "/column", fqns)
    assert within.passed, within.summary()  # 5e-7 is inside every tolerance
    changed = compare_answers(golden, _answers([0.1, 0.2, 0.31]), "/column", fqns)
    assert not changed.passed
    assert changed.problems[0] == (
        "/column/mv at t=120 s: L is 0.31, golden 0.3: differs by 0.01 "
        "(tolerance 1e-06 + 1e-06*|golden|)"
    )
    assert any(
        p.startswith("/column/mpc/prediction at t=120 s: T (prediction step 0)")
        for p in changed.problems
    )
    fallback = compare_answers(
        golden, _answers([0.1, 0.2, 0.3], status="fallback_hold"), "/column", fqns
    )
    assert any("status is 'fallback_hold', golden 'optimal'" in p for p in fallback.problems)
    short = compare_answers(golden, _answers([0.1, 0.2]), "/column", fqns)
    assert any(
        "2 messages, the golden bag has 3 (first unmatched at t=120 s)" in p for p in short.problems
    )


def test_readme_bag_example_runs_as_written(tmp_path, monkeypatch):
    """The bag example of docs/bags.md, with the golden bag standing in for a fresh run (it is
    one: a lockstep run of config/cstr_nmpc.yaml)."""
    repo = Path(__file__).resolve().parents[2]
    text = (repo / "docs" / "bags.md").read_text()
    section = text[text.index("## Bags and reports") :]
    code = section[
        section.index("```python") + len("```python") : section.index(
            "```\n", section.index("```python") + 9
        )
    ]
    golden = repo / "test" / "data" / "bags" / "cstr_nmpc" / "bag"
    run = tmp_path / "runs" / "cstr_nmpc" / "latest"
    run.mkdir(parents=True)
    shutil.copytree(golden, run / "bag")
    (tmp_path / "test" / "data" / "bags" / "cstr_nmpc").mkdir(parents=True)
    shutil.copytree(golden, tmp_path / "test" / "data" / "bags" / "cstr_nmpc" / "bag")
    monkeypatch.chdir(tmp_path)
    lines = code.strip().splitlines()
    lines[-1] = "passed = " + lines[-1]
    scope: dict = {}
    exec("\n".join(lines), scope)  # noqa: S102 - the docs' own code
    assert scope["passed"] is True
    assert len(scope["meas"]) == 101
    assert (tmp_path / "out" / "report.md").is_file()


def test_report_command_on_a_golden_bag_has_units_limits_and_both_references(tmp_path, capsys):
    """``chem_apc_bag report`` from a bag alone: the model comes from the scenario copy the
    runner keeps in the bag; the CSTR's unreachable setpoint shows as an offset against
    the setpoint and none against the reachable target."""
    from chem_apc.bags.cli import main as bag_cli

    golden = Path(__file__).resolve().parents[1] / "data" / "bags" / "cstr_nmpc" / "bag"
    assert bag_cli(["report", str(golden), "--out", str(tmp_path), "--namespace", "/cstr"]) == 0
    kpis = json.loads((tmp_path / "kpis.json").read_text())
    assert kpis["model"] == "nonlinear_cstr" and kpis["time_unit"] == "min"
    assert kpis["duration"] == pytest.approx(50.0) and not kpis["cut_short"]
    assert kpis["units"] == {"C": "kmol/m3", "T": "K", "F": "m3/min", "Q": "kJ/min"}
    assert kpis["mv"]["Q"]["limits"] == [-5000.0, 5000.0] and kpis["mv"]["Q"]["outside_limits"] == 0
    # after the inlet step the setpoint C = 5 is unreachable: offset against it, none
    # against the target the controller steers to
    assert kpis["cv"]["C"]["final_mean_error"] > 0.5
    assert abs(kpis["cv_vs_target"]["C"]["final_mean_error"]) < 0.2
    assert kpis["disturbance_steps"] == [{"t": 20.0, "name": "C_in", "from": 10.0, "to": 12.0}]
    solve = kpis["controller"]["solve_time_ms"]
    assert 0 < solve["p50"] <= solve["p99"] <= solve["max"]
    assert kpis["controller"]["fallbacks"] == 0
    text = (tmp_path / "report.md").read_text()
    assert "| C [kmol/m3] |" in text and "[CV unit x min]" in text and "[unit s]" not in text
    assert "- disturbance C_in [kmol/m3]: 10 -> 12 at t = 20 min" in text
    assert bag_cli(["info", str(golden)]) == 0
    out = capsys.readouterr().out
    assert "run status: complete" in out and "transient_local" in out
