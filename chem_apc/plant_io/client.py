"""The OPC UA client of the gateway: subscription reads, confirmed writes, reconnection.

:class:`PlantClient` runs an asyncio loop (asyncua) in a thread of its own and offers a
thread-safe, non-blocking face to the ROS node:

* reads by *subscription*, never by polling: one monitored item per tag of the tag map
  (``sampling_interval_ms``), data-change trigger StatusValueTimestamp, so a new source
  timestamp is a notification even when the value is unchanged; :meth:`latest` returns
  the last sample of each tag (value scaled to the model's unit, status code, source
  timestamp);
* :meth:`submit` queues one cycle's writes (heartbeat, MV setpoints, an APC-on request)
  as one OPC UA Write; each MV write is *confirmed* when the loop's working setpoint
  (its readback tag) comes back equal within ``confirm_timeout_s`` (wall clock), else it
  is unconfirmed; a write the server refuses (a bad status code) is refused. Outcomes
  are drained with :meth:`outcomes`;
* a lost connection (server stopped, link down: the keep-alive probe every
  ``watchdog_s`` fails) marks every sample invalid and reconnects every
  ``reconnect_s`` until :meth:`stop`.

Security: Basic256Sha256 Sign&Encrypt with the client certificate, the server's
certificate pinned when given, user name and password when given. Without a certificate
the client refuses to start unless ``allow_insecure_connection`` is set.
"""

from __future__ import annotations

import asyncio
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from asyncua import Client, ua
from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256

from chem_apc.errors import ConfigError
from chem_apc.plant_io.certs import GATEWAY_URI
from chem_apc.plant_io.quality import STATUS_BAD_NO_SAMPLE, Sample, WriteOutcome
from chem_apc.plant_io.tagmap import TagMap


@dataclass(frozen=True)
class ClientSecurity:
    """How the gateway authenticates (see the module docstring)."""

    certificate: str = ""
    private_key: str = ""
    server_certificate: str = ""
    username: str = ""
    password: str = ""
    allow_insecure_connection: bool = False

    def check(self) -> None:
        if self.certificate and self.private_key:
            return
        if not self.allow_insecure_connection:
            raise ConfigError(
                "OPC UA security: 'certificate' and 'private_key' are required for "
                "Basic256Sha256 Sign&Encrypt (make them with 'chem_apc_certs --client'); an "
                "unencrypted, anonymous connection needs 'allow_insecure_connection: true'"
            )


class PlantClient:
    """See the module docstring.

    Args:
        endpoint: ``opc.tcp://host:port/path``.
        tags: the validated tag map.
        security: credentials; checked at construction.
        timeout_s: request timeout [s]; watchdog_s: keep-alive probe period [s];
        reconnect_s: pause between connection attempts [s];
        confirm_timeout_s: how long a write may wait for its readback [s, wall clock].
        on_sample: called (in the client's thread) with (key, sample) on each notification.
    """

    def __init__(
        self,
        endpoint: str,
        tags: TagMap,
        security: ClientSecurity,
        timeout_s: float = 2.0,
        watchdog_s: float = 0.5,
        reconnect_s: float = 0.5,
        confirm_timeout_s: float = 2.0,
        on_sample: Callable[[str, Sample], None] | None = None,
    ) -> None:
        security.check()
        self.endpoint, self.tags, self.security = endpoint, tags, security
        self.timeout_s, self.watchdog_s, self.reconnect_s = timeout_s, watchdog_s, reconnect_s
        self.confirm_timeout_s = confirm_timeout_s
        self.on_sample = on_sample
        self._lock = threading.Lock()
        self._samples: dict[str, Sample] = {}
        self._text: dict[str, str] = {}
        self._pending: dict[str, tuple[float, float, float]] = {}  # name -> raw, t0, deadline
        self._outcomes: deque[WriteOutcome] = deque(maxlen=1000)
        self._notes: deque[str] = deque(maxlen=50)
        self.connected = False
        self.connections = 0
        self.last_error = ""
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._thread_main, name="opcua", daemon=True)
        self._stopping = False
        self._keys = {node: key for key, node in tags.read_nodes().items()}
        self._mv = {m.name: m for m in tags.mvs}
        self._scale = {f"cv:{t.name}": t.scaling for t in tags.cvs}
        self._scale.update({f"d:{t.name}": t.scaling for t in tags.disturbances})
        self._scale.update({f"mv:{m.name}": m.scaling for m in tags.mvs})

    # ------------------------------------------------------------------ public face
    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout_s: float = 3.0) -> None:
        self._stopping = True
        if self._thread.is_alive():
            self._loop.call_soon_threadsafe(lambda: None)
            self._thread.join(timeout_s)

    def latest(self) -> dict[str, Sample]:
        """The last sample of each tag (key as in :meth:`TagMap.read_nodes`), copies."""
        with self._lock:
            return {
                k: Sample(s.value, s.status, s.source_time, s.received)
                for k, s in self._samples.items()
            }

    def text(self, key: str) -> str:
        """The last string value of a text tag (``apc:reason``)."""
        with self._lock:
            return self._text.get(key, "")

    def submit(
        self, heartbeat: int | None, setpoints: dict[str, float], request_on: bool = False
    ) -> bool:
        """Queue one cycle's write; False (nothing queued) while disconnected."""
        if not self.connected:
            return False
        asyncio.run_coroutine_threadsafe(
            self._write_cycle(heartbeat, dict(setpoints), request_on), self._loop
        )
        return True

    def outcomes(self) -> list[WriteOutcome]:
        """Write outcomes since the last call (writes past their deadline: unconfirmed)."""
        now = time.monotonic()
        with self._lock:
            for name, (raw, _t0, deadline) in list(self._pending.items()):
                if now > deadline:
                    del self._pending[name]
                    value = self._mv[name].scaling.to_model(raw)
                    self._outcomes.append(
                        WriteOutcome(
                            name,
                            value,
                            "unconfirmed",
                            f"readback did not reach {value:.6g} within "
                            f"{self.confirm_timeout_s:g} s ('confirm_timeout_s')",
                        )
                    )
            out = list(self._outcomes)
            self._outcomes.clear()
        return out

    def notes(self) -> list[str]:
        with self._lock:
            out = list(self._notes)
            self._notes.clear()
        return out

    # ------------------------------------------------------------------ the thread
    def _thread_main(self) -> None:
        asyncio.set_event_loop(self._loop)
        self._loop.run_until_complete(self._run())

    async def _run(self) -> None:
        while not self._stopping:
            try:
                await self._session()
            except Exception as exc:  # noqa: BLE001 - any failure: report, retry
                self._disconnected(f"{type(exc).__name__}: {exc}")
            if not self._stopping:
                await asyncio.sleep(self.reconnect_s)

    def _disconnected(self, why: str) -> None:
        with self._lock:
            was = self.connected
            self.connected = False
            self._samples.clear()
            self._pending.clear()
            if why != self.last_error or was:
                self._notes.append(f"OPC UA connection to {self.endpoint} lost or refused: {why}")
            self.last_error = why

    async def _secure(self, client: Client) -> None:
        sec = self.security
        client.application_uri = GATEWAY_URI
        if sec.certificate:
            await client.set_security(
                SecurityPolicyBasic256Sha256,
                sec.certificate,
                sec.private_key,
                server_certificate=sec.server_certificate or None,
                mode=ua.MessageSecurityMode.SignAndEncrypt,
            )
        if sec.username:
            client.set_user(sec.username)
            client.set_password(sec.password)

    async def _session(self) -> None:
        client = Client(self.endpoint, timeout=self.timeout_s, watchdog_intervall=self.watchdog_s)
        client.session_timeout = 30000
        lost = asyncio.Event()

        async def on_lost(_exc: Exception) -> None:
            lost.set()

        client.connection_lost_callback = on_lost
        await self._secure(client)
        await client.connect()
        try:
            self._client = client
            await self._prepare(client)
            with self._lock:
                self.connected = True
                self.connections += 1
                self.last_error = ""
            while not self._stopping and not lost.is_set():
                try:
                    await asyncio.wait_for(lost.wait(), 0.1)
                except TimeoutError:
                    pass
            if lost.is_set():
                raise ConnectionError("keep-alive probe failed (server gone or link down)")
        finally:
            self.connected = False
            try:
                await asyncio.wait_for(client.disconnect(), 1.0)
            except Exception:  # noqa: BLE001 - the connection is gone anyway
                pass

    async def _prepare(self, client: Client) -> None:
        t = self.tags
        self._write_nodes = {
            "heartbeat": client.get_node(t.apc.heartbeat),
            "on_request": client.get_node(t.apc.on_request),
        }
        self._write_nodes.update({f"mv:{m.name}": client.get_node(m.setpoint) for m in t.mvs})
        self._types = {}
        for key, node in self._write_nodes.items():
            self._types[key] = await node.read_data_type_as_variant_type()
        sub = await client.create_subscription(t.publishing_interval_ms, self)
        requests = [self._item(client, node, i) for i, node in enumerate(self._keys, 1)]
        self._handles = {i: self._keys[node] for i, node in enumerate(self._keys, 1)}
        results = await sub.create_monitored_items(requests)
        bad = [k for k, r in zip(self._keys.values(), results) if isinstance(r, ua.StatusCode)]
        if bad:
            with self._lock:
                self._notes.append(f"monitored items refused by the server: {bad}")

    def _item(self, client: Client, node_id: str, handle: int) -> ua.MonitoredItemCreateRequest:
        rv = ua.ReadValueId(
            NodeId=client.get_node(node_id).nodeid, AttributeId=ua.AttributeIds.Value
        )
        params = ua.MonitoringParameters(
            ClientHandle=handle,
            SamplingInterval=self.tags.sampling_interval_ms,
            QueueSize=1,
            DiscardOldest=True,
            Filter=ua.DataChangeFilter(Trigger=ua.DataChangeTrigger.StatusValueTimestamp),
        )
        return ua.MonitoredItemCreateRequest(
            ItemToMonitor=rv, MonitoringMode=ua.MonitoringMode.Reporting, RequestedParameters=params
        )

    # ------------------------------------------------------------------ notifications
    def datachange_notification(self, node, val, data) -> None:
        """asyncua's subscription handler: one monitored item's new DataValue."""
        key = self._keys.get(node.nodeid.to_string())
        if key is None:
            return
        dv = data.monitored_item.Value
        status = int(dv.StatusCode.value) if dv.StatusCode is not None else 0
        stamp = dv.SourceTimestamp.timestamp() if dv.SourceTimestamp else 0.0
        now = time.monotonic()
        if isinstance(val, str):
            with self._lock:
                self._text[key] = val
            return
        value = _number(val)
        scaling = self._scale.get(key)
        if scaling is not None and math.isfinite(value):
            raw, value = value, scaling.to_model(value)
        else:
            raw = value
        sample = Sample(value, status, stamp, now)
        with self._lock:
            self._samples[key] = sample
            if key.startswith("mv:"):
                self._check_confirmation(key[3:], raw, status, now)
        if self.on_sample is not None:
            self.on_sample(key, sample)

    def status_change_notification(self, status) -> None:
        with self._lock:
            self._notes.append(f"OPC UA subscription status: {status}")

    def _check_confirmation(self, name: str, raw: float, status: int, now: float) -> None:
        pending = self._pending.get(name)
        if pending is None or status >> 30:
            return
        wanted, t0, _deadline = pending
        if abs(raw - wanted) <= 1e-9 * max(1.0, abs(wanted)):
            del self._pending[name]
            value = self._mv[name].scaling.to_model(raw)
            self._outcomes.append(WriteOutcome(name, value, "confirmed", latency_s=now - t0))

    # ------------------------------------------------------------------ writes
    async def _write_cycle(
        self, heartbeat: int | None, setpoints: dict[str, float], request_on: bool
    ) -> None:
        keys, values = [], []
        if heartbeat is not None:
            keys.append("heartbeat")
            values.append(heartbeat)
        if request_on:
            keys.append("on_request")
            values.append(True)
        for name, value in setpoints.items():
            keys.append(f"mv:{name}")
            values.append(self._mv[name].scaling.to_tag(value))
        if not keys:
            return
        t0 = time.monotonic()
        nodes = [self._write_nodes[k] for k in keys]
        dvs = [ua.DataValue(ua.Variant(v, self._types[k])) for k, v in zip(keys, values)]
        try:
            results = await self._client.uaclient.write_attributes(
                [n.nodeid for n in nodes], dvs, ua.AttributeIds.Value
            )
        except Exception as exc:  # noqa: BLE001 - a failed request refuses every write
            results = [exc] * len(keys)
        with self._lock:
            for key, raw, res in zip(keys, values, results):
                self._record(key, raw, res, t0)

    def _record(self, key: str, raw, res, t0: float) -> None:
        ok = isinstance(res, ua.StatusCode) and res.is_good()
        if not key.startswith("mv:"):
            if not ok:
                self._notes.append(f"write of '{key}' refused: {_why(res)}")
            return
        name = key[3:]
        value = self._mv[name].scaling.to_model(raw)
        if not ok:
            self._pending.pop(name, None)
            self._outcomes.append(WriteOutcome(name, value, "refused", _why(res)))
            return
        earlier = self._pending.get(name)  # a write still waiting keeps its deadline: a
        # setpoint rewritten every cycle is judged, not postponed
        start = earlier[1] if earlier is not None else t0
        self._pending[name] = (float(raw), start, start + self.confirm_timeout_s)
        current = self._samples.get(key)
        if current is not None:  # already there (a repeated setpoint): confirmed at once
            self._check_confirmation(
                name, self._mv[name].scaling.to_tag(current.value), current.status, time.monotonic()
            )


def _number(val) -> float:
    try:
        return float(val)
    except (TypeError, ValueError):
        return math.nan


def _why(res) -> str:
    if isinstance(res, ua.StatusCode):
        return res.name if hasattr(res, "name") else f"status 0x{res.value:08X}"
    return f"{type(res).__name__}: {res}"


__all__ = ["STATUS_BAD_NO_SAMPLE", "ClientSecurity", "PlantClient", "WriteOutcome"]
