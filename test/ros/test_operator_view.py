"""The operator view in a real browser (Debian's headless Chromium through Playwright)
against a real scenario running free at a real-time factor of 60 (0.5 s of wall time a
0.5 min step: test/data/scenarios/cstr_nmpc_live.yaml), recorded by the scenario runner:

- the CV and MV tables show, at the sim time the page stamps them with, the values the bag
  records at that time;
- a setpoint changed on the page (through the setpoint_node, the operator's source) moves
  the controller: its next statuses track it and the measurements follow;
- a refused limit shows the controller node's own reason;
- a change without the token is refused and changes nothing;
- the view's Foxglove WebSocket server (``foxglove_port``), read by a client speaking the
  Foxglove protocol (``websockets``): it lists the units' channels with their ROS 2
  schemas, and relays every measurement at the control rate, the bag's values.

A missing browser fails the test (Playwright raises); it is never skipped.
"""

from __future__ import annotations

import asyncio
import json
import os
import re
import socket
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import websockets
from playwright.sync_api import sync_playwright
from rosbags.typesys import Stores, get_typestore
from rosharness import REPO

from chem_apc.bags.reader import read_bag

SCENARIO = REPO / "test" / "data" / "scenarios" / "cstr_nmpc_live.yaml"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
STEP_NS = 30 * 10**9  # the plant's step: 0.5 min of sim time


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class FoxgloveClient(threading.Thread):
    """A Foxglove WebSocket client (protocol ``foxglove.sdk.v1``): takes the advertised
    channels, subscribes to ``/cstr/measurements`` and keeps every message (log time [ns],
    CDR payload) until stopped."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.port, self.channels, self.messages, self.error = port, {}, [], ""
        self.stop = threading.Event()

    def run(self) -> None:
        try:
            asyncio.run(self._listen())
        except Exception as exc:  # noqa: BLE001 - reported by the test
            self.error = f"{type(exc).__name__}: {exc}"

    async def _listen(self) -> None:
        url = f"ws://127.0.0.1:{self.port}"
        async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"]) as ws:
            while not self.stop.is_set():
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.5)
                except TimeoutError:
                    continue
                if isinstance(frame, str):
                    op = json.loads(frame)
                    if op["op"] == "advertise":
                        self.channels.update({c["topic"]: c for c in op["channels"]})
                        channel = self.channels["/cstr/measurements"]["id"]
                        subscribe = {
                            "op": "subscribe",
                            "subscriptions": [{"id": 1, "channelId": channel}],
                        }
                        await ws.send(json.dumps(subscribe))
                else:  # opcode 1 (message data), subscription id, log time, payload
                    opcode, sub, log_time = struct.unpack_from("<BIQ", frame)
                    assert (opcode, sub) == (1, 1)
                    self.messages.append((log_time, bytes(frame[13:])))


def _recorded_near(series, t_ns: int) -> list[dict[str, float]]:
    """The bag's samples at the page's stamp, nearest first: the view stamps on arrival with
    its own sim clock, as the recorder does (the same stamp, or one step off at worst)."""
    near = np.flatnonzero(np.abs(series.t_ns - t_ns) <= STEP_NS)
    order = sorted(near, key=lambda k: abs(int(series.t_ns[k]) - t_ns))
    return [dict(zip(series.names, series.values[k].tolist())) for k in order]


def _url(view, timeout: float = 30.0) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = re.search(r"operator view of .* at (http://\S+)", view.output())
        if found:
            return found.group(1)
        time.sleep(0.2)
    raise AssertionError(f"the view printed no address:\n{view.output()}")


def _table(page, kind: str) -> tuple[int, dict[str, float]]:
    """The page's stamp [ns] and values of a table, read in one go."""
    return page.evaluate(
        """(kind) => {
          const stamp = document.querySelector(`.${kind}-stamp`).dataset.tNs;
          const values = {};
          for (const row of document.querySelectorAll(`table.${kind} tr[data-name]`))
            values[row.dataset.name] = Number(row.querySelector('td.value').dataset.value);
          return [Number(stamp), values];
        }""",
        kind,
    )


def _sim_ns(page) -> int:
    text = page.locator(".cv-stamp").get_attribute("data-t-ns") or ""
    return int(text) if text else -1


def _wait_sim(page, t_ns: int, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while _sim_ns(page) < t_ns:
        assert time.monotonic() < deadline, f"the page never reached t = {t_ns} ns"
        page.wait_for_timeout(200)


def _result(page, before: str, timeout_ms: int = 15000) -> str:
    page.wait_for_function(
        "(before) => document.getElementById('result').textContent !== before",
        arg=before,
        timeout=timeout_ms,
    )
    return page.inner_text("#result")


def test_the_page_shows_the_bags_values_and_changes_go_through_the_nodes(tmp_path, launch):
    out = tmp_path / "run"
    fox_port = _free_port()
    runner = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "chem_apc.ros.scenario_runner",
            str(SCENARIO),
            "--out",
            str(out),
            "--domain",
            os.environ["ROS_DOMAIN_ID"],
            "--no-report",
        ],
        cwd=REPO,
        env=dict(os.environ),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    view = launch(
        "apc_view_node",
        None,
        namespace="/",
        extra=[
            "-p",
            "units:=['/cstr']",
            "-p",
            "port:=0",
            "-p",
            "use_sim_time:=true",
            "-p",
            "parameter_period_s:=0.5",
            "-p",
            f"foxglove_port:={fox_port}",
        ],
    )
    client = FoxgloveClient(fox_port)
    try:
        url = _url(view)
        assert f"Foxglove at ws://127.0.0.1:{fox_port}" in view.output()
        client.start()
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page()
            page.goto(url)  # the address with ?token=..., as the node prints it
            _wait_sim(page, 4 * STEP_NS)
            seen = [(_table(page, "cv"), _table(page, "mv")) for _ in range(3)]
            assert page.inner_text("#token-state") == "token set"
            assert "targets: operator" in page.inner_text(".source")
            # a change without the token: a page that never got it
            anonymous = browser.new_page()
            anonymous.goto(url.split("?")[0])
            anonymous.wait_for_selector("button.disable")
            anonymous.click("button.disable")
            refused = _result(anonymous, "")
            assert "no valid token" in refused, refused
            # a limit the controller refuses: its own reason
            q_low = page.locator('table.mv tr[data-name="Q"] input[data-kind="mv_lower"]')
            q_low.fill("6000")
            page.click('table.mv tr[data-name="Q"] button[data-kind="mv_lower"]')
            text = _result(page, "")
            assert "refused" in text and "'mv_lower' of 'Q' exceeds 'mv_upper'" in text, text
            # the operator's setpoint, once T has settled at 360 K
            _wait_sim(page, 24 * STEP_NS)
            t_input = page.locator('table.cv tr[data-name="T"] input[data-kind="setpoint"]')
            t_input.fill("355")
            changed_at = _sim_ns(page)
            page.click('table.cv tr[data-name="T"] button[data-kind="setpoint"]')
            text = _result(page, text)
            assert text.startswith("done") and "setpoint T = 355" in text, text
            page.wait_for_function(
                """() => document.querySelector('table.cv tr[data-name="T"] td.setpoint')
                     .dataset.value === '355'""",
                timeout=15000,
            )
            anonymous_enabled = page.locator(".enabled").get_attribute("data-enabled")
            page.screenshot(path=str(tmp_path / "page.png"))
            browser.close()
        assert anonymous_enabled == "true"
        log, _ = runner.communicate(timeout=180)
        assert runner.returncode == 0, log[-3000:]
    finally:
        client.stop.set()
        client.join(10)
        if runner.poll() is None:
            runner.kill()
        assert view.signal() == 0, view.output()[-2000:]
    data = read_bag(out / "bag")
    meas, applied = data["/cstr/measurements"], data["/cstr/mv_applied"]
    for (t_cv, cvs), (t_mv, mvs) in seen:
        assert cvs in _recorded_near(meas, t_cv), (t_cv, cvs)
        assert mvs in _recorded_near(applied, t_mv), (t_mv, mvs)
    status = [r for r in data.diagnostics if r.name == "/cstr/mpc_node: mpc"]
    assert all(r.values["enabled"] == "True" for r in status)  # the anonymous "off" did nothing
    tracked = [(r.t_s, r.values["setpoints"]) for r in status]
    first = next(t for t, sp in tracked if sp == "5,355")
    assert first * 1e9 >= changed_at and all(sp == "5,355" for t, sp in tracked if t >= first)
    t_after = meas.column("T")[meas.t_s >= first]
    t_before = meas.column("T")[(meas.t_s < first) & (meas.t_s >= first - 300)]
    assert abs(t_before.mean() - 360.0) < 1.5 and abs(t_after[-10:].mean() - 355.0) < 1.0
    # Foxglove: the channels, and every measurement from the first one relayed, at the rate
    # of the plant (one a 0.5 min step), with the bag's stamps and values
    assert not client.error, client.error
    expected = {f"/cstr/{t}" for t in ("measurements", "mv", "mv_applied", "mpc/prediction")}
    assert expected | {"/diagnostics", "/clock"} <= set(client.channels)
    channel = client.channels["/cstr/measurements"]
    assert (channel["encoding"], channel["schemaEncoding"]) == ("cdr", "ros2msg")
    assert channel["schemaName"] == "std_msgs/msg/Float64MultiArray"
    store = get_typestore(Stores.ROS2_JAZZY)
    got = [(t, store.deserialize_cdr(raw, channel["schemaName"])) for t, raw in client.messages]
    assert len(got) > 40, len(got)
    # one message a step, the bag's from the first one relayed to the end: none missed, none
    # twice; each stamped (the view's sim clock on arrival) within a step of the bag's stamp
    values = np.array([msg.data for _, msg in got])
    k0 = int(np.flatnonzero(np.all(meas.values == values[0], axis=1))[0])
    assert np.array_equal(values, meas.values[k0:]), (len(values), len(meas) - k0)
    assert all(msg.layout.dim[0].label == "C,T" for _, msg in got)
    stamps = np.array([t for t, _ in got])
    assert np.max(np.abs(stamps - meas.t_ns[k0:])) <= STEP_NS
