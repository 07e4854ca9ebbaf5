"""The operator view in a real browser (Debian's headless Chromium through Playwright)
against a real scenario running free at a real-time factor of 60 (0.5 s of wall time a
0.5 min step: test/data/scenarios/cstr_nmpc_live.yaml), recorded by the scenario runner:

- the CV and MV tables show, at the sim time the page stamps them with, the values the bag
  records at that time;
- a setpoint changed on the page (through the setpoint_node, the operator's source) moves
  the controller: its next statuses track it and the measurements follow;
- a refused limit shows the controller node's own reason;
- a change without the token is refused and changes nothing.

A missing browser fails the test (Playwright raises); it is never skipped.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time

import numpy as np
from playwright.sync_api import sync_playwright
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
        ],
    )
    try:
        url = _url(view)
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
        if runner.poll() is None:
            runner.kill()
        assert view.signal() == 0, view.output()[-2000:]
    data = read_bag(out / "bag")
    meas, applied = data["/cstr/measurements"], data["/cstr/mv_applied"]
    for (t_cv, cvs), (t_mv, mvs) in seen:
        k = int(np.flatnonzero(meas.t_ns == t_cv)[0])  # the page's stamp is a bag stamp
        assert cvs == dict(zip(meas.names, meas.values[k].tolist()))
        j = int(np.flatnonzero(applied.t_ns == t_mv)[0])
        assert mvs == dict(zip(applied.names, applied.values[j].tolist()))
    status = [r for r in data.diagnostics if r.name == "/cstr/mpc_node: mpc"]
    assert all(r.values["enabled"] == "True" for r in status)  # the anonymous "off" did nothing
    tracked = [(r.t_s, r.values["setpoints"]) for r in status]
    first = next(t for t, sp in tracked if sp == "5,355")
    assert first * 1e9 >= changed_at and all(sp == "5,355" for t, sp in tracked if t >= first)
    t_after = meas.column("T")[meas.t_s >= first]
    t_before = meas.column("T")[(meas.t_s < first) & (meas.t_s >= first - 300)]
    assert abs(t_before.mean() - 360.0) < 1.5 and abs(t_after[-10:].mean() - 355.0) < 1.0
