"""The virtual DCS's control logic, one scan at a time: regulatory loops and the APC
supervisor (heartbeat watchdog, APC-on request, shedding). No OPC UA here: the server
(:mod:`chem_apc.plant_io.virtual_dcs`) reads the tags, calls :meth:`ApcSupervisor.scan`,
and writes the results back.

Regulatory loop (one per MV): a PI controller on a first-order actuator (a flow or duty
loop). Modes, as on a DCS faceplate:

* ``manual`` (0): the output is held, the setpoint tracks the PV;
* ``auto`` (1, local): the loop follows its local setpoint ``SP``; the remote setpoint
  ``RSP`` tracks ``SP``, so a later switch to cascade starts where the loop is;
* ``cascade`` (2, remote): ``SP`` follows ``RSP`` (the APC's write), clamped to the
  loop's setpoint limits.

The PI is in velocity form (the output moves by increments), so mode changes are bumpless
by construction. Tuning is IMC for the actuator lag: ``Ti = tau``, ``Kc = tau / (K lambda)``
with ``K`` the actuator gain [unit per %] and ``lambda`` the closed-loop time constant [s].

APC supervisor, counted in scans (never in wall time): the heartbeat is alive while its
value has changed within the last ``watchdog_scans`` scans. APC on and the heartbeat
unchanged for ``watchdog_scans`` scans: *shed*, every loop in cascade falls back to auto
on its current working setpoint (bumpless: ``SP`` does not move), status ``shed`` with the
reason and the scan count. An APC-on request is granted only while the heartbeat is alive;
it puts every loop in auto into cascade. While APC is not on, no loop may be in cascade.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from chem_apc.plant_io.tagmap import (
    APC_OFF,
    APC_ON,
    APC_SHED,
    LOOP_AUTO,
    LOOP_CASCADE,
    LOOP_MANUAL,
)


@dataclass
class RegulatoryLoop:
    """One PI loop with modes (see the module docstring).

    Args:
        name: the model input it drives (its PV is that input).
        lower, upper: the actuator's range = the setpoint limits [input unit].
        pv: the initial PV (and setpoint) [input unit].
        tau_s: actuator time constant [s]; lambda_s: closed-loop time constant [s].
    """

    name: str
    lower: float
    upper: float
    pv: float
    tau_s: float = 4.0
    lambda_s: float = 3.0
    mode: int = LOOP_AUTO
    ignore_remote: bool = False
    sp: float = field(init=False)
    rsp: float = field(init=False)
    op: float = field(init=False)
    _err: float = field(init=False, default=0.0)

    def __post_init__(self) -> None:
        self.pv = min(max(self.pv, self.lower), self.upper)
        self.sp = self.rsp = self.pv
        self.op = self._op_for(self.pv)

    @property
    def gain(self) -> float:
        """Actuator gain K [input unit per % output]."""
        return (self.upper - self.lower) / 100.0

    def _op_for(self, value: float) -> float:
        return 100.0 * (value - self.lower) / (self.upper - self.lower)

    def clamp(self, value: float) -> float:
        return min(max(value, self.lower), self.upper)

    def scan(self, dt_s: float) -> None:
        """One scan of ``dt_s`` seconds: setpoint by mode, PI, actuator."""
        if self.mode == LOOP_CASCADE:
            if not self.ignore_remote and math.isfinite(self.rsp):
                self.sp = self.clamp(self.rsp)
        else:
            if self.mode == LOOP_MANUAL:
                self.sp = self.pv
            self.rsp = self.sp
        err = self.sp - self.pv
        if self.mode != LOOP_MANUAL:
            kc = self.tau_s / (self.gain * self.lambda_s)
            self.op += kc * ((err - self._err) + err * dt_s / self.tau_s)
            self.op = min(max(self.op, 0.0), 100.0)
        self._err = err
        target = self.lower + self.gain * self.op
        self.pv = target + (self.pv - target) * math.exp(-dt_s / self.tau_s)


@dataclass
class ScanResult:
    """What one supervisor scan decided (for the server to publish)."""

    shed_now: bool = False
    granted: bool = False
    refused_request: bool = False


@dataclass
class ApcSupervisor:
    """Heartbeat watchdog, APC status and shedding, in DCS scans.

    Args:
        loops: the regulatory loops it sheds and engages.
        watchdog_scans: scans without a heartbeat change that shed the APC.
    """

    loops: list[RegulatoryLoop]
    watchdog_scans: int = 10
    status: int = APC_OFF
    reason: str = "APC off (no request yet)"
    scan_count: int = 0
    shed_count: int = 0
    shed_at_scan: int = -1
    shed_after_scans: int = -1
    _last_heartbeat: float | None = None
    _since_heartbeat: int = 0

    @property
    def heartbeat_alive(self) -> bool:
        return self._last_heartbeat is not None and self._since_heartbeat < self.watchdog_scans

    @property
    def scans_since_heartbeat(self) -> int:
        return self._since_heartbeat

    def scan(self, heartbeat: float | None, on_request: bool) -> ScanResult:
        """One supervisor scan with the heartbeat tag's value and the APC-on request."""
        out = ScanResult()
        self.scan_count += 1
        if heartbeat is not None and heartbeat != self._last_heartbeat:
            self._last_heartbeat = heartbeat
            self._since_heartbeat = 0
        else:
            self._since_heartbeat += 1
        if self.status == APC_ON and not self.heartbeat_alive:
            self._shed(
                f"heartbeat lost: unchanged for {self._since_heartbeat} scans "
                f"(watchdog_scans {self.watchdog_scans})"
            )
            out.shed_now = True
        if on_request:
            if self.heartbeat_alive:
                self._engage()
                out.granted = True
            else:
                self.reason = "APC-on request refused: no live heartbeat from the APC"
                out.refused_request = True
        if self.status != APC_ON:
            for loop in self.loops:
                if loop.mode == LOOP_CASCADE:
                    loop.mode = LOOP_AUTO  # nobody to take the remote setpoint
        return out

    def _shed(self, why: str) -> None:
        for loop in self.loops:
            if loop.mode == LOOP_CASCADE:
                loop.mode = LOOP_AUTO  # SP stays where it is: bumpless
        self.status = APC_SHED
        self.reason = f"shed at scan {self.scan_count}: {why}"
        self.shed_count += 1
        self.shed_at_scan = self.scan_count
        self.shed_after_scans = self._since_heartbeat

    def _engage(self) -> None:
        for loop in self.loops:
            if loop.mode == LOOP_AUTO:
                loop.rsp = loop.sp  # the remote setpoint starts at the working one
                loop.mode = LOOP_CASCADE
        self.status = APC_ON
        self.reason = f"on at scan {self.scan_count}: APC-on request"
