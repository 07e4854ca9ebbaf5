"""What the gateway decides each control cycle, without ROS or OPC UA (tested alone).

From the latest samples (:class:`~chem_apc.plant_io.quality.Sample` per tag) one
:meth:`GatewayLogic.cycle` gives the values to publish and the handshakes' verdicts:

* CV valid = Good status and a source timestamp that advanced within
  ``stale_after_cycles`` cycles (:class:`~chem_apc.plant_io.quality.QualityTracker`); an
  invalid CV is published at its last valid value and taken out of the objective
  (``cv_out_of_objective``); with no valid CV every CV is published as NaN, on which the
  controller node holds its move;
* MV in service = connected, APC status ``on``, the loop in cascade, its readback valid;
  the rest are ``mv_out_of_service``; with none in service the controller is switched
  off (``enabled`` false: the node then re-initialises from the readback each step, so
  switching on again is bumpless);
* heartbeat: a counter written every cycle while connected and the controller is alive
  (the node hears its /diagnostics), stopped while a *shed latch*
  is set (``failed_writes_to_shed`` consecutive refused or unconfirmed writes of one MV),
  so that the DCS sheds on its own watchdog; the latch is released once the DCS reports
  the APC off or shed;
* re-engagement: with ``reengage: auto`` the APC-on request is written after
  ``reengage_after_good_cycles`` consecutive good cycles (heartbeat written, every CV and
  MV readback valid) while the APC is not on; with
  ``operator`` only the operator's request on the DCS brings it back.

:meth:`GatewayLogic.setpoints` passes a controller's move through the package's
:class:`~chem_apc.control.safety.SafetyFilter` against the loops' *current* working
setpoints, so whatever the controller says, a write never leaves the MV limits and is
within one rate limit of where the loop is (bumpless after a return to cascade).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from chem_apc.control.safety import SafetyFilter
from chem_apc.models.base import ProcessModel
from chem_apc.plant_io.quality import QualityTracker, Sample, Validity, WriteOutcome
from chem_apc.plant_io.tagmap import APC_ON, APC_STATUS_NAMES, LOOP_CASCADE, TagMap


@dataclass
class CycleView:
    """One cycle's values and verdicts (see the module docstring)."""

    y: np.ndarray
    u: np.ndarray
    d: np.ndarray
    cv_valid: list[bool]
    mv_in_service: list[bool]
    quality_names: list[str]
    quality_values: list[float]
    apc_status: int
    enabled: bool
    cv_out: tuple[str, ...]
    mv_out: tuple[str, ...]
    heartbeat: int | None
    request_on: bool
    notes: list[str] = field(default_factory=list)


class GatewayLogic:
    """See the module docstring."""

    def __init__(
        self,
        model: ProcessModel,
        tags: TagMap,
        safety: SafetyFilter,
        stale_after_cycles: int = 3,
        failed_writes_to_shed: int = 3,
        reengage: str = "operator",
        reengage_after_good_cycles: int = 5,
    ) -> None:
        self.model, self.tags, self.safety = model, tags, safety
        self.quality = QualityTracker(stale_after_cycles)
        self.failed_writes_to_shed = failed_writes_to_shed
        self.reengage, self.reengage_after = reengage, reengage_after_good_cycles
        self.heartbeat = 0
        self.shed_latched = False
        self.failures = {n: 0 for n in model.input_names}
        self.good_cycles = 0
        self.last_y = np.full(model.ny, np.nan)
        self.last_u = model.nominal_input()
        self.last_d = model.nominal_disturbance()  # unmapped ones stay nominal
        self.last_view: CycleView | None = None
        self.counts = {"confirmed": 0, "refused": 0, "unconfirmed": 0, "shed_requests": 0}

    # ------------------------------------------------------------------ cycle
    def cycle(
        self, samples: dict[str, Sample], connected: bool, controller_alive: bool = True
    ) -> CycleView:
        """Judge this cycle's samples; call once per control interval. The heartbeat is
        written only while ``controller_alive`` (the controller was heard lately)."""
        m, notes = self.model, []
        names_q, values_q = [], []

        def judge(key: str, label: str) -> Validity:
            sample = samples.get(key) if connected else None
            v = self.quality.judge(key, sample)
            names_q.extend([f"{label}.status", f"{label}.source_time", f"{label}.valid"])
            values_q.extend(
                [
                    float(sample.status) if sample else float(0x80320000),
                    sample.source_time if sample else 0.0,
                    float(v.valid),
                ]
            )
            return v

        y, cv_valid = self.last_y.copy(), []
        for i, name in enumerate(m.output_names):
            v = judge(f"cv:{name}", name)
            cv_valid.append(v.valid)
            if v.valid:
                y[i] = samples[f"cv:{name}"].value
            else:
                notes.append(f"CV {name} out of the objective: {v.reason}")
        self.last_y = y.copy()
        if not any(cv_valid):
            y[:] = np.nan
            notes.append("no valid CV: measurements published as NaN, the controller holds")
        status = self._apc_status(samples, connected)
        u, in_service = self.last_u.copy(), []
        for i, name in enumerate(m.input_names):
            v = judge(f"mv:{name}", name)
            mode = samples.get(f"mv_mode:{name}") if connected else None
            mode_value = int(mode.value) if mode is not None and mode.status >> 30 == 0 else -1
            names_q.append(f"{name}.mode")
            values_q.append(float(mode_value))
            if v.valid:
                u[i] = samples[f"mv:{name}"].value
            else:
                notes.append(f"MV {name} readback not valid: {v.reason}")
            in_service.append(v.valid and status == APC_ON and mode_value == LOOP_CASCADE)
            if status == APC_ON and v.valid and mode_value != LOOP_CASCADE:
                notes.append(f"MV {name}: loop not in cascade (mode {mode_value}): out of service")
        self.last_u = u.copy()
        d = self.last_d.copy()
        for t in self.tags.disturbances:
            v = judge(f"d:{t.name}", t.name)
            if v.valid:
                d[m.index("disturbances", t.name)] = samples[f"d:{t.name}"].value
            else:
                notes.append(f"disturbance {t.name} not valid ({v.reason}): last value kept")
        self.last_d = d.copy()
        names_q += ["apc.status", "connected"]
        values_q += [float(status), float(connected)]
        heartbeat = self._next_heartbeat(connected and controller_alive, status)
        view = CycleView(
            y,
            u,
            d,
            cv_valid,
            in_service,
            names_q,
            values_q,
            status,
            enabled=any(in_service),
            cv_out=tuple(n for n, ok in zip(m.output_names, cv_valid) if not ok and any(cv_valid)),
            mv_out=tuple(
                n for n, ok in zip(m.input_names, in_service) if not ok and any(in_service)
            ),
            heartbeat=heartbeat,
            request_on=self._reengage(heartbeat is not None, status, cv_valid, samples),
            notes=notes,
        )
        self.last_view = view
        return view

    def _apc_status(self, samples: dict[str, Sample], connected: bool) -> int:
        s = samples.get("apc:status") if connected else None
        return int(s.value) if s is not None and s.status >> 30 == 0 else -1

    def _next_heartbeat(self, connected: bool, status: int) -> int | None:
        if self.shed_latched and status != APC_ON:
            self.shed_latched = False  # the DCS has shed: the heartbeat may live again
            self.failures = dict.fromkeys(self.failures, 0)
        if not connected or self.shed_latched:
            return None
        self.heartbeat += 1
        return self.heartbeat

    def _reengage(
        self, beating: bool, status: int, cv_valid: Sequence[bool], samples: dict[str, Sample]
    ) -> bool:
        """A good cycle: the heartbeat written (connected, controller alive, no shed latch),
        every CV and MV readback valid."""
        readbacks_ok = all(
            samples.get(f"mv:{n}") is not None and samples[f"mv:{n}"].status >> 30 == 0
            for n in self.model.input_names
        )
        good = beating and all(cv_valid) and readbacks_ok
        if status == APC_ON or not good or self.reengage != "auto":
            self.good_cycles = 0
            return False
        self.good_cycles += 1
        if self.good_cycles >= self.reengage_after:
            self.good_cycles = 0
            return True
        return False

    # ------------------------------------------------------------------ writes
    def setpoints(self, proposed: Sequence[float]) -> tuple[dict[str, float], list[str]]:
        """The safe setpoints to write for a controller's move: only MVs in service,
        filtered against the loops' current working setpoints."""
        view = self.last_view
        if view is None or not view.enabled:
            return {}, []
        names = self.model.input_names
        held = {i: view.u[i] for i, ok in enumerate(view.mv_in_service) if not ok}
        safe, report = self.safety.apply(proposed, view.u, held)
        writes = {n: float(safe[i]) for i, n in enumerate(names) if view.mv_in_service[i]}
        return writes, list(report.messages)

    def record(self, outcomes: Sequence[WriteOutcome]) -> list[str]:
        """Count write outcomes; a run of failures on one MV sets the shed latch."""
        notes = []
        for o in outcomes:
            self.counts[o.result] += 1
            if o.result == "confirmed":
                self.failures[o.name] = 0
                continue
            self.failures[o.name] += 1
            notes.append(f"write of {o.name} = {o.value:.6g} {o.result}: {o.detail}")
            if self.failures[o.name] >= self.failed_writes_to_shed and not self.shed_latched:
                self.shed_latched = True
                self.counts["shed_requests"] += 1
                notes.append(
                    f"{self.failures[o.name]} failed writes of {o.name} in a row "
                    f"('failed_writes_to_shed' {self.failed_writes_to_shed}): heartbeat "
                    "stopped so that the DCS sheds the APC"
                )
        return notes

    @staticmethod
    def status_name(status: int) -> str:
        return APC_STATUS_NAMES.get(status, "unknown")
