"""The virtual DCS: a real OPC UA server (asyncua) that integrates a model in (scaled)
real time behind regulatory loops and the APC handshakes; a test and demo asset.

One command starts it::

    chem_apc_virtual_dcs --config config/virtual_dcs_cstr.yaml \
        [--endpoint opc.tcp://127.0.0.1:4840/chem_apc/dcs] [--real-time-factor 60] \
        [--certificate dcs_cert.der --private-key dcs_key.pem --trusted-dir trusted/] \
        [--user operator:secret] [--allow-insecure-connection]

Every ``scan_s`` simulated seconds (``scan_s / real_time_factor`` of wall time) a scan
reads the written tags (heartbeat, APC-on request, loop modes, remote and local
setpoints), runs the APC supervisor and the loops (:mod:`chem_apc.plant_io.dcs_logic`),
advances the model by one scan with the loops' PVs as its inputs
(:class:`chem_apc.sim.simulator.PlantSimulator`), and writes every served tag with a fresh
source timestamp. Served tags (namespace 2, string ids):

* ``DCS.SIM_TIME`` [simulated s], ``DCS.SCAN_COUNT``, ``DCS.OVERRUNS`` (late scans);
* ``APC.HEARTBEAT`` (written by the APC), ``APC.ON_REQUEST`` (written true by the operator
  or the APC; the DCS clears it), ``APC.STATUS`` (0 off, 1 on, 2 shed), ``APC.REASON``,
  ``APC.SHED_COUNT``, ``APC.SHED_AT_SCAN``, ``APC.SHED_AFTER_SCANS`` (scans without a
  heartbeat change when it shed), ``APC.SCANS_SINCE_HEARTBEAT``;
* per loop ``<tag>.PV``, ``.SP`` (local setpoint, writable), ``.RSP`` (remote, writable),
  ``.OP`` [%], ``.MODE`` (0 manual, 1 auto, 2 cascade; writable);
* per CV and disturbance ``<tag>.PV``.

Fault injection: the method ``Faults.Inject(tag, kind)`` (``tag`` as ``TI101.PV`` or a
loop tag for ``ignore_write``) with ``kind`` one of ``bad`` (BadSensorFailure),
``uncertain`` (UncertainLastUsableValue), ``frozen`` (value and source timestamp stop),
``refuse_write`` (the node turns read-only: writes get BadNotWritable), ``ignore_write``
(the loop stops following its remote setpoint: writes go unconfirmed), ``remove`` (the
node is deleted until restart) or ``clear`` (undo all but ``remove``). It returns a line
saying what it did.
"""

from __future__ import annotations

import argparse
import asyncio
import datetime as dt
import logging
import signal
import sys
import time
from pathlib import Path

import numpy as np
from asyncua import Server, ua
from asyncua.crypto.truststore import TrustStore
from asyncua.crypto.validator import CertificateValidator, CertificateValidatorOptions
from asyncua.server.user_managers import UserManager

from chem_apc.errors import ConfigError
from chem_apc.models.registry import create_model
from chem_apc.plant_io.dcs_config import (
    APPLICATION_URI,
    NAMESPACE_URI,
    DcsConfig,
    load_dcs_config,
)
from chem_apc.plant_io.dcs_logic import ApcSupervisor, RegulatoryLoop
from chem_apc.sim.simulator import PlantSimulator

FAULT_KINDS = ("bad", "uncertain", "frozen", "refuse_write", "ignore_write", "remove", "clear")
_STATUS = {
    "bad": ua.StatusCodes.BadSensorFailure,
    "uncertain": ua.StatusCodes.UncertainLastUsableValue,
}
_LOOP_VARS = (("PV", "Double"), ("SP", "Double"), ("RSP", "Double"), ("OP", "Double"))
_W = ua.VariantType


class PasswordUsers(UserManager):
    """User name / password check (any other token is refused)."""

    def __init__(self, users: dict[str, str]) -> None:
        self.users = dict(users)

    def get_user(self, iserver, username=None, password=None, certificate=None):
        from asyncua.crypto.permission_rules import User, UserRole

        if username is not None and self.users.get(username) == password:
            return User(role=UserRole.User, name=username)
        return None


class VirtualDcs:
    """The server and its scan loop (see the module docstring)."""

    def __init__(self, cfg: DcsConfig) -> None:
        self.cfg = cfg
        self.model = create_model(cfg.model, cfg.model_parameters)
        cfg.check_against(self.model)
        m = self.model
        u0 = np.array(cfg.initial_input or m.nominal_input(), float)
        self.sim = PlantSimulator(
            m,
            x0=cfg.initial_state or None,
            u0=u0,
            measurement_noise_std=cfg.measurement_noise_std or None,
            seed=cfg.seed,
            dt=cfg.scan_s / m.seconds_per_time_unit,
        )
        lo, hi = m.bounds("inputs")
        by_name = {s.name: s for s in cfg.loops}
        self.loops = [
            RegulatoryLoop(n, lo[i], hi[i], u0[i], by_name[n].tau_s, by_name[n].lambda_s)
            for i, n in enumerate(m.input_names)
        ]
        self.loop_tags = {n: by_name[n].tag for n in m.input_names}
        self.apc = ApcSupervisor(self.loops, cfg.watchdog_scans)
        self.server = Server()
        self.nodes: dict[str, object] = {}
        self.written: dict[str, object] = {}
        self.faults: dict[str, str] = {}
        self.removed: set[str] = set()
        self.overruns = 0
        self._stop = asyncio.Event()

    # ------------------------------------------------------------------ set-up
    async def _security(self) -> None:
        sec = self.cfg.security
        sec.check()
        policies = []
        if sec.certificate:
            await self.server.load_certificate(sec.certificate)
            await self.server.load_private_key(sec.private_key)
            policies.append(ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt)
            store = TrustStore([Path(sec.trusted_dir)], [])
            await store.load()
            options = CertificateValidatorOptions.TRUSTED_VALIDATION
            validator = CertificateValidator(
                options | CertificateValidatorOptions.PEER_CLIENT, store
            )
            self.server.set_certificate_validator(validator.validate)
        if sec.allow_insecure_connection:
            policies.append(ua.SecurityPolicyType.NoSecurity)
        self.server.set_security_policy(policies)
        tokens = [ua.UserNameIdentityToken] if sec.users else []
        if sec.allow_insecure_connection or not sec.users:
            tokens.append(ua.AnonymousIdentityToken)
        self.server.set_identity_tokens(tokens)
        if sec.users:
            self.server.iserver.user_manager = PasswordUsers(sec.users)

    async def _var(self, parent, tag: str, value, vtype: str, writable: bool = False):
        node = await parent.add_variable(
            ua.NodeId(tag, self.ns), tag, ua.Variant(value, getattr(_W, vtype))
        )
        if writable:
            await node.set_writable(True)
        self.nodes[tag] = node
        self.written[tag] = value
        return node

    async def start(self) -> None:
        """Build the address space and start serving."""
        await self.server.init()
        self.server.set_endpoint(self.cfg.endpoint)
        self.server.set_server_name("chem_apc virtual DCS")
        await self.server.set_application_uri(APPLICATION_URI)
        await self._security()
        self.ns = await self.server.register_namespace(NAMESPACE_URI)
        objects = self.server.nodes.objects
        dcs = await objects.add_object(ua.NodeId("DCS", self.ns), "DCS")
        await self._var(dcs, "DCS.SIM_TIME", 0.0, "Double")
        await self._var(dcs, "DCS.SCAN_COUNT", 0, "Int64")
        await self._var(dcs, "DCS.OVERRUNS", 0, "Int64")
        await self._var(dcs, "DCS.REAL_TIME_FACTOR", self.cfg.real_time_factor, "Double")
        apc = await objects.add_object(ua.NodeId("APC", self.ns), "APC")
        await self._var(apc, "APC.HEARTBEAT", 0, "Int64", writable=True)
        await self._var(apc, "APC.ON_REQUEST", False, "Boolean", writable=True)
        await self._var(apc, "APC.STATUS", self.apc.status, "Int32")
        await self._var(apc, "APC.REASON", self.apc.reason, "String")
        for tag in ("SHED_COUNT", "SHED_AT_SCAN", "SHED_AFTER_SCANS", "SCANS_SINCE_HEARTBEAT"):
            await self._var(apc, f"APC.{tag}", 0, "Int64")
        for loop in self.loops:
            tag = self.loop_tags[loop.name]
            obj = await objects.add_object(ua.NodeId(tag, self.ns), tag)
            for suffix, vtype in _LOOP_VARS:
                writable = suffix in ("SP", "RSP")
                await self._var(
                    obj, f"{tag}.{suffix}", getattr(loop, suffix.lower()), vtype, writable
                )
            await self._var(obj, f"{tag}.MODE", loop.mode, "Int32", writable=True)
        y = self.sim.measure()
        d = self.sim.disturbances()
        for spec in self.cfg.cvs:
            obj = await objects.add_object(ua.NodeId(spec.tag, self.ns), spec.tag)
            await self._var(
                obj, f"{spec.tag}.PV", float(y[self.model.index("outputs", spec.name)]), "Double"
            )
        for spec in self.cfg.disturbances:
            obj = await objects.add_object(ua.NodeId(spec.tag, self.ns), spec.tag)
            value = float(d[self.model.index("disturbances", spec.name)])
            await self._var(obj, f"{spec.tag}.PV", value, "Double")
        faults = await objects.add_object(ua.NodeId("Faults", self.ns), "Faults")
        await faults.add_method(
            ua.NodeId("Faults.Inject", self.ns),
            "Inject",
            self._inject,
            [ua.VariantType.String, ua.VariantType.String],
            [ua.VariantType.String],
        )
        await self.server.start()

    # ------------------------------------------------------------------ faults
    async def _inject(self, _parent, tag: ua.Variant, kind: ua.Variant) -> list[ua.Variant]:
        name, what = str(tag.Value), str(kind.Value)
        if what not in FAULT_KINDS:
            return [ua.Variant(f"unknown fault '{what}'; one of {FAULT_KINDS}", _W.String)]
        if what == "clear":
            for t, k in list(self.faults.items()):
                if k == "refuse_write" and t not in self.removed:
                    await self.nodes[t].set_writable(True)
            self.faults.clear()
            for loop in self.loops:
                loop.ignore_remote = False
            return [ua.Variant("faults cleared", _W.String)]
        if what == "ignore_write":
            loop = next((lp for lp in self.loops if self.loop_tags[lp.name] == name), None)
            if loop is None:
                return [ua.Variant(f"'{name}' is not a loop tag", _W.String)]
            loop.ignore_remote = True
            self.faults[name] = what
            return [ua.Variant(f"{name} ignores its remote setpoint", _W.String)]
        if name not in self.nodes or name in self.removed:
            return [ua.Variant(f"no tag '{name}'", _W.String)]
        if what == "remove":
            self.removed.add(name)
            await self.server.delete_nodes([self.nodes[name]])
        elif what == "refuse_write":
            await self.nodes[name].set_writable(False)
        self.faults[name] = what
        logging.getLogger("virtual_dcs").warning("fault %s on %s", what, name)
        return [ua.Variant(f"{what} on {name}", _W.String)]

    # ------------------------------------------------------------------ scan
    def _read(self, tag: str):
        if tag in self.removed:
            return None
        return self.server.read_attribute_value(self.nodes[tag].nodeid).Value.Value

    def _changed(self, tag: str):
        """The tag's value if a client wrote it since the DCS last did, else None."""
        value = self._read(tag)
        return None if value is None or value == self.written.get(tag) else value

    async def _write(self, tag: str, value, vtype: str, stamp: dt.datetime) -> None:
        fault = self.faults.get(tag)
        if tag in self.removed or fault == "frozen":
            return
        status = ua.StatusCode(_STATUS[fault]) if fault in _STATUS else ua.StatusCode()
        variant = ua.Variant(value, getattr(_W, vtype))
        dv = ua.DataValue(variant, status, SourceTimestamp=stamp, ServerTimestamp=stamp)
        await self.server.write_attribute_value(self.nodes[tag].nodeid, dv)
        self.written[tag] = value

    def _take_operator_writes(self) -> bool:
        for loop in self.loops:
            tag = self.loop_tags[loop.name]
            mode = self._changed(f"{tag}.MODE")
            if mode is not None and int(mode) in (0, 1, 2):
                loop.mode = int(mode)
            sp = self._changed(f"{tag}.SP")
            if sp is not None and loop.mode != 2:
                loop.sp = loop.clamp(float(sp))
            rsp = self._changed(f"{tag}.RSP")
            if rsp is not None:
                loop.rsp = float(rsp)
        return bool(self._read("APC.ON_REQUEST"))

    async def scan(self) -> None:
        """One DCS scan (see the module docstring)."""
        request = self._take_operator_writes()
        result = self.apc.scan(self._read("APC.HEARTBEAT"), request)
        if result.shed_now:
            logging.getLogger("virtual_dcs").warning(self.apc.reason)
        for loop in self.loops:
            loop.scan(self.cfg.scan_s)
        step = self.sim.step([loop.pv for loop in self.loops])
        stamp = dt.datetime.now(dt.UTC)
        t_s = self.apc.scan_count * self.cfg.scan_s
        w = self._write
        await w("DCS.SIM_TIME", t_s, "Double", stamp)
        await w("DCS.SCAN_COUNT", self.apc.scan_count, "Int64", stamp)
        await w("DCS.OVERRUNS", self.overruns, "Int64", stamp)
        if request:
            await w("APC.ON_REQUEST", False, "Boolean", stamp)
        await w("APC.STATUS", self.apc.status, "Int32", stamp)
        await w("APC.REASON", self.apc.reason, "String", stamp)
        await w("APC.SHED_COUNT", self.apc.shed_count, "Int64", stamp)
        await w("APC.SHED_AT_SCAN", self.apc.shed_at_scan, "Int64", stamp)
        await w("APC.SHED_AFTER_SCANS", self.apc.shed_after_scans, "Int64", stamp)
        await w("APC.SCANS_SINCE_HEARTBEAT", self.apc.scans_since_heartbeat, "Int64", stamp)
        for loop in self.loops:
            tag = self.loop_tags[loop.name]
            for suffix, vtype in _LOOP_VARS:
                await w(f"{tag}.{suffix}", float(getattr(loop, suffix.lower())), vtype, stamp)
            await w(f"{tag}.MODE", loop.mode, "Int32", stamp)
        for spec in self.cfg.cvs:
            value = float(step.y[self.model.index("outputs", spec.name)])
            await w(f"{spec.tag}.PV", value, "Double", stamp)
        for spec in self.cfg.disturbances:
            value = float(step.d[self.model.index("disturbances", spec.name)])
            await w(f"{spec.tag}.PV", value, "Double", stamp)

    async def run(self) -> None:
        """Scan at ``scan_s / real_time_factor`` wall seconds until :meth:`stop`."""
        period = self.cfg.scan_s / self.cfg.real_time_factor
        next_at = time.monotonic()
        while not self._stop.is_set():
            await self.scan()
            next_at += period
            delay = next_at - time.monotonic()
            if delay < 0:
                self.overruns += 1
                next_at = time.monotonic()
            try:
                await asyncio.wait_for(self._stop.wait(), max(delay, 0.0))
            except TimeoutError:
                pass
        await self.server.stop()

    def stop(self) -> None:
        self._stop.set()


def _with_overrides(cfg: DcsConfig, args: argparse.Namespace) -> DcsConfig:
    from dataclasses import replace

    sec = cfg.security
    users = dict(sec.users)
    for item in args.user or []:
        name, _, password = item.partition(":")
        users[name] = password
    sec = replace(
        sec,
        certificate=args.certificate or sec.certificate,
        private_key=args.private_key or sec.private_key,
        trusted_dir=args.trusted_dir or sec.trusted_dir,
        users=users,
        allow_insecure_connection=args.allow_insecure_connection or sec.allow_insecure_connection,
    )
    return replace(
        cfg,
        endpoint=args.endpoint or cfg.endpoint,
        real_time_factor=args.real_time_factor or cfg.real_time_factor,
        watchdog_scans=args.watchdog_scans or cfg.watchdog_scans,
        scan_s=args.scan_s or cfg.scan_s,
        security=sec,
    )


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="chem_apc_virtual_dcs", description=__doc__.split("\n")[0])
    p.add_argument(
        "--config", required=True, help="virtual DCS YAML (config/virtual_dcs_cstr.yaml)"
    )
    p.add_argument("--endpoint", help="override 'endpoint' (opc.tcp://host:port/path)")
    p.add_argument("--real-time-factor", type=float, help="simulated s per wall s")
    p.add_argument("--watchdog-scans", type=int, help="override 'watchdog_scans'")
    p.add_argument("--scan-s", type=float, help="override 'scan_s' [simulated s]")
    p.add_argument("--certificate", help="server certificate (DER)")
    p.add_argument("--private-key", help="server private key (PEM)")
    p.add_argument("--trusted-dir", help="folder of trusted client certificates")
    p.add_argument("--user", action="append", help="NAME:PASSWORD (repeatable)")
    p.add_argument(
        "--allow-insecure-connection",
        action="store_true",
        help="also serve unencrypted, anonymous sessions (demos only)",
    )
    return p


async def _serve(cfg: DcsConfig) -> None:
    dcs = VirtualDcs(cfg)
    await dcs.start()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, dcs.stop)
    print(
        f"virtual DCS ready at {cfg.endpoint} (model {cfg.model}, scan {cfg.scan_s:g} s, "
        f"real-time factor {cfg.real_time_factor:g})",
        flush=True,
    )
    await dcs.run()


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="[virtual_dcs] %(message)s")
    try:
        cfg = _with_overrides(load_dcs_config(args.config), args)
        asyncio.run(_serve(cfg))
    except ConfigError as exc:
        print(f"[FATAL] configuration error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"[FATAL] cannot serve: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
