"""Real OPC UA processes for the tests: certificates in a temporary folder, the virtual
DCS in its own process, and an operator's console (an asyncua client of its own)."""

from __future__ import annotations

import asyncio
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from chem_apc.plant_io.certs import DCS_URI, GATEWAY_URI, make_certificate

REPO = Path(__file__).resolve().parents[2]
DCS_CONFIG = REPO / "config" / "virtual_dcs_cstr.yaml"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_pki(root: Path) -> dict[str, Path]:
    """Certificates of the DCS, the gateway, the operator (both trusted by the DCS) and an
    intruder (same URI as the gateway, not trusted)."""
    trusted = root / "trusted"
    out = {"trusted": trusted}
    out["dcs_key"], out["dcs_cert"] = make_certificate(root, "dcs", DCS_URI, server=True)
    for name in ("gateway", "operator"):
        key, cert = make_certificate(trusted, name, GATEWAY_URI, server=False)
        out[f"{name}_key"], out[f"{name}_cert"] = key, cert
    keys = root / "untrusted"
    out["intruder_key"], out["intruder_cert"] = make_certificate(
        keys, "intruder", GATEWAY_URI, server=False
    )
    for key in ("gateway_key", "operator_key"):  # keys out of the trusted folder
        moved = root / out[key].name
        out[key].rename(moved)
        out[key] = moved
    (root / "password").write_text("s3cret\n")
    out["password"] = root / "password"
    return out


class DcsProcess:
    """``chem_apc_virtual_dcs`` in its own process, started and waited for."""

    def __init__(self, endpoint: str, args: list[str], log: Path, config: Path = DCS_CONFIG):
        self.endpoint, self.log = endpoint, log
        cmd = [sys.executable, "-m", "chem_apc.plant_io.virtual_dcs", "--config", str(config)]
        cmd += ["--endpoint", endpoint, *args]
        self._fh = log.open("a")
        self.proc = subprocess.Popen(
            cmd, stdout=self._fh, stderr=subprocess.STDOUT, env=dict(os.environ)
        )
        deadline = time.monotonic() + 60.0
        while "virtual DCS ready" not in log.read_text():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"virtual DCS did not start: {log.read_text()[-2000:]}")
            time.sleep(0.05)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._fh.close()


def dcs_args(pki: dict[str, Path], rtf: float = 60.0, scan_s: float = 2.0, watchdog: int = 30):
    return [
        "--real-time-factor", str(rtf), "--scan-s", str(scan_s), "--watchdog-scans", str(watchdog),
        "--certificate", str(pki["dcs_cert"]), "--private-key", str(pki["dcs_key"]),
        "--trusted-dir", str(pki["trusted"]), "--user", "apc:s3cret",
    ]  # fmt: skip


class Console:
    """An operator's OPC UA client in a thread of its own: read, write, inject faults."""

    def __init__(self, endpoint: str, pki: dict[str, Path], cert: str = "operator") -> None:
        self.endpoint, self.pki, self.cert = endpoint, pki, cert
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()
        self.client = None
        self.run(self._connect())

    def run(self, coro, timeout: float = 20.0):
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)

    async def _connect(self):
        from asyncua import Client, ua
        from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256

        client = Client(self.endpoint, timeout=5)
        client.application_uri = GATEWAY_URI
        await client.set_security(
            SecurityPolicyBasic256Sha256,
            str(self.pki[f"{self.cert}_cert"]),
            str(self.pki[f"{self.cert}_key"]),
            server_certificate=str(self.pki["dcs_cert"]),
            mode=ua.MessageSecurityMode.SignAndEncrypt,
        )
        client.set_user("apc")
        client.set_password("s3cret")
        await client.connect()
        self.client = client

    def read(self, tag: str):
        return self.run(self.client.get_node(f"ns=2;s={tag}").read_value())

    def write(self, tag: str, value, vtype: str) -> None:
        from asyncua import ua

        variant = ua.Variant(value, getattr(ua.VariantType, vtype))
        self.run(self.client.get_node(f"ns=2;s={tag}").write_value(ua.DataValue(variant)))

    def inject(self, tag: str, kind: str) -> str:
        faults = self.client.get_node("ns=2;s=Faults")
        method = self.client.get_node("ns=2;s=Faults.Inject").nodeid
        return self.run(faults.call_method(method, tag, kind))

    def close(self) -> None:
        if self.client is not None:
            try:
                self.run(self.client.disconnect(), 5.0)
            except Exception:  # noqa: BLE001 - the server may be gone already
                pass
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(5)
