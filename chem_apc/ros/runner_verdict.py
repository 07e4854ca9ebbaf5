"""The verdict of a scenario run: its exit codes and why the run ended (no rclpy here)."""

from __future__ import annotations

import signal
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from chem_apc.config.diagnostics import STATUS_SUFFIX

if TYPE_CHECKING:
    from chem_apc.ros.runner_processes import StopRequest
    from chem_apc.ros.runner_scenario import Scenario

EXIT_OK = 0
EXIT_NODE_FAILED = 1
EXIT_CONFIG_ERROR = 2
EXIT_RECORDING_INCOMPLETE = 3
EXIT_TIMEOUT = 4
EXIT_CONTROL_FAILED = 5
EXIT_FOREIGN_PUBLISHER = 6
EXIT_SIGNAL_BASE = 128
EXIT_CODES = {
    EXIT_OK: "the plant finished, every node ended cleanly, the bag holds every message",
    EXIT_NODE_FAILED: "a node failed or exited early (its log in <out>/logs says why)",
    EXIT_CONFIG_ERROR: "the scenario or a command-line option is invalid",
    EXIT_RECORDING_INCOMPLETE: "the recording lost or missed messages (the message says which)",
    EXIT_TIMEOUT: "cut short: the plant did not finish within the wall-clock timeout",
    EXIT_CONTROL_FAILED: "control failed: a controller raised, held or fell back too often, "
    "or a CV left the model's bounds (the message names the node)",
    EXIT_FOREIGN_PUBLISHER: "a node outside the scenario published on its recorded topics "
    "(--share-domain): the bag may mix runs (the message names the node)",
    EXIT_SIGNAL_BASE + signal.SIGINT: "cut short by SIGINT (Ctrl-C)",
    EXIT_SIGNAL_BASE + signal.SIGTERM: "cut short by SIGTERM",
}


@dataclass
class Outcome:
    """Why a run ended, and its exit code."""

    failures: list[str] = field(default_factory=list)
    recording: list[str] = field(default_factory=list)
    control: list[str] = field(default_factory=list)
    foreign: list[str] = field(default_factory=list)
    cut_short: str | None = None
    code: int = EXIT_OK

    def decide(self, stop: StopRequest, timed_out: bool) -> None:
        """The exit code: a signal, the timeout, a node, a foreign publisher, the
        recording, the control, in that order (the first that applies)."""
        if stop.signum is not None:
            self.code = EXIT_SIGNAL_BASE + stop.signum
        elif timed_out:
            self.code = EXIT_TIMEOUT
        elif self.failures:
            self.code = EXIT_NODE_FAILED
        elif self.foreign:
            self.code = EXIT_FOREIGN_PUBLISHER
        elif self.recording:
            self.code = EXIT_RECORDING_INCOMPLETE
        elif self.control:
            self.code = EXIT_CONTROL_FAILED
        else:
            self.code = EXIT_OK

    @property
    def run_status(self) -> str:
        """The bag's ``chem_apc.run_status``: what the exit code says, in words
        (``complete``, ``cut short ...``, ``failed: ...``, ``foreign publisher: ...``,
        ``lost messages: ...``, ``control failed: ...``), with a control failure
        appended when it is not the first reason."""
        if self.cut_short:
            head = self.cut_short
        elif self.failures:
            head = f"failed: {self.failures[0]}"
        elif self.foreign:
            head = f"foreign publisher: {self.foreign[0]}"
        elif self.recording:
            head = f"lost messages: {self.recording[0]}"
        elif self.control:
            return f"control failed: {'; '.join(self.control)}"
        else:
            return "complete"
        return head + (f"; control failed: {'; '.join(self.control)}" if self.control else "")


# -- the control verdict -----------------------------------------------------------------------

BAD_STEP_STATUSES = frozenset({"fallback_shifted", "fallback_hold", "not_solved"})
"""A controller status (``status`` of its ``/diagnostics`` entry) that is not a solved move:
it fell back to its previous plan, held the move, or refused the step (a raise included)."""
STARTUP_HOLDS = ("waiting for the first message on", "no measurement received yet")
"""Holds at start, before the first targets or measurement: they do not count."""
RAISED = "controller step raised"
BOUND_EPSILON = 1e-6
"""Beyond the noise allowance, a CV may pass a bound by this share of its range (rounding)."""


@dataclass
class _StepCount:
    """One controller's steps as its ``/diagnostics`` told them."""

    steps: int = 0
    bad: int = 0
    raised: int = 0
    first_bad: str = ""
    started: bool = False


@dataclass
class CvBounds:
    """A controller's CVs on one measurement topic: name -> (lower, upper, allowance)."""

    controller: str
    topic: str
    limits: dict[str, tuple[float, float, float]]
    unit: dict[str, str] = field(default_factory=dict)
    outside: dict[str, int] = field(default_factory=dict)
    first: dict[str, str] = field(default_factory=dict)
    samples: int = 0


class ControlJudge:
    """Whether the controllers controlled, from what they published (issue 18).

    Fed with the controllers' statuses (each on its own ``<node>/status`` topic, every
    step) and measurements (from the recorder's raw messages, :meth:`taps`, or from
    decoded records); :meth:`failures` gives one line per
    failure, naming the node, the count and the first message. A controller fails when
    more than ``max_bad_step_share`` of its steps raised, held or fell back
    (``BAD_STEP_STATUSES``; the holds of ``STARTUP_HOLDS`` before its first real step, an
    ``off`` controller and the plant-silent watchdog are not steps), or when one of its
    CVs left the plant model's bounds by more than ``cv_bound_noise_factor`` times the
    plant's measurement noise (``BOUND_EPSILON`` of the range besides).
    """

    def __init__(
        self,
        controllers: list[str],
        bounds: list[CvBounds] = (),
        max_bad_step_share: float = 0.1,
    ) -> None:
        self.counts = {fqn: _StepCount() for fqn in controllers}
        self.bounds = list(bounds)
        self.max_bad_step_share = float(max_bad_step_share)

    # -- feeding -------------------------------------------------------------------------

    def taps(self) -> dict[str, Callable[[str, bytes], None]]:
        """topic -> raw-message handler, for the recorder (see BagRecorder.taps)."""
        topics = {f"{fqn}{STATUS_SUFFIX}": self._raw_diagnostics for fqn in self.counts}
        for b in self.bounds:
            topics[b.topic] = self._raw_measurement
        return topics

    def _raw_diagnostics(self, _topic: str, raw: bytes) -> None:
        from chem_apc.bags.reader import DIAGNOSTIC_ARRAY, typestore

        try:
            msg = typestore().deserialize_cdr(raw, DIAGNOSTIC_ARRAY)
        except Exception:  # noqa: BLE001 - the recorder reports undecodable messages
            return
        for s in msg.status:
            self.add_status(s.name, s.message, {kv.key: kv.value for kv in s.values})

    def _raw_measurement(self, topic: str, raw: bytes) -> None:
        from chem_apc.bags.reader import FLOAT64_MULTI_ARRAY, typestore

        try:
            msg = typestore().deserialize_cdr(raw, FLOAT64_MULTI_ARRAY)
        except Exception:  # noqa: BLE001
            return
        label = msg.layout.dim[0].label if msg.layout.dim else ""
        names = [n.strip() for n in label.split(",")] if label else []
        self.add_measurement(topic, names, list(msg.data))

    def add_status(self, name: str, message: str, values: dict[str, str]) -> None:
        """One DiagnosticStatus (any node's; only the controllers' count)."""
        fqn = name.split(":", 1)[0]
        count = self.counts.get(fqn)
        if count is None or "status" not in values:
            return
        if message == "off" or "plant_silent_s" in values:
            return
        bad = values["status"] in BAD_STEP_STATUSES
        if bad and not count.started and message.startswith(STARTUP_HOLDS):
            return
        count.started = True
        count.steps += 1
        if bad:
            count.bad += 1
            count.raised += message.startswith(RAISED)
            count.first_bad = count.first_bad or message

    def add_measurement(self, topic: str, names: list[str], values: list[float]) -> None:
        """One measurement message; checked against the CV bounds watched on ``topic``."""
        for b in self.bounds:
            if b.topic != topic:
                continue
            b.samples += 1
            for name, value in zip(names, values):
                if name not in b.limits or value != value:
                    continue  # NaN: the controller refuses it (a hold, counted there)
                lower, upper, allowance = b.limits[name]
                if lower - allowance <= value <= upper + allowance:
                    continue
                b.outside[name] = b.outside.get(name, 0) + 1
                if name not in b.first:
                    b.first[name] = (
                        f"{name} = {value:.6g} {b.unit.get(name, '')}".rstrip()
                        + f" at measurement {b.samples - 1}"
                    )

    # -- the verdict -----------------------------------------------------------------------

    def failures(self) -> list[str]:
        """One line per failed controller or CV (empty: control worked)."""
        lines = []
        for fqn, c in self.counts.items():
            if c.steps and c.bad > self.max_bad_step_share * c.steps:
                kinds = f", {c.raised} of them raised" if c.raised else ""
                lines.append(
                    f"{fqn}: {c.bad} of {c.steps} steps held, fell back or raised{kinds} "
                    f"(more than max_bad_step_share {self.max_bad_step_share:g}); "
                    f"first: {_short(c.first_bad)}"
                )
        for b in self.bounds:
            for name, n in b.outside.items():
                lower, upper, allowance = b.limits[name]
                lines.append(
                    f"{b.controller}: CV {name} outside the model's bounds "
                    f"[{lower:g}, {upper:g}] by more than {allowance:.3g} (cv_bound_noise_factor"
                    f" x measurement noise) in {n} of {b.samples} measurements on {b.topic}; "
                    f"first: {b.first[name]}"
                )
        return lines


def _short(text: str, limit: int = 240) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def control_judge(scenario: Scenario, settings: dict | None = None, bounds: bool = True):
    """The :class:`ControlJudge` of a scenario: its controller nodes (role 'controller'),
    and (``bounds``) their CVs against the plant model's output bounds, with the plant's
    ``measurement_noise_std`` times ``cv_bound_noise_factor`` as the allowance; None when
    the scenario turns the verdict off (``judge_control: false``).

    The plant is the unit's plant_sim_node (the same namespace, else one below it, as
    under a regulatory layer); its model is built from the scenario, as the nodes build it.
    """
    from chem_apc.ros.runner_scenario import NODE_ROLES

    settings = settings if settings is not None else scenario.settings
    if not settings.get("judge_control", True):
        return None
    controllers = [n for n in scenario.nodes if NODE_ROLES[n.executable] == "controller"]
    fqns = [f"{n.namespace.rstrip('/')}/{n.executable}" for n in controllers]
    factor = float(settings.get("cv_bound_noise_factor", 3.0))
    pairs = zip(controllers, fqns) if bounds else ()
    found = [_cv_bounds(scenario, node, fqn, factor) for node, fqn in pairs]
    watched = [b for b in found if b is not None]
    return ControlJudge(fqns, watched, float(settings.get("max_bad_step_share", 0.1)))


def _plant_of(scenario: Scenario, namespace: str):
    plants = [n for n in scenario.nodes if n.executable == "plant_sim_node"]
    for plant in plants:
        if plant.namespace == namespace:
            return plant
    below = namespace.rstrip("/") + "/"
    return next((p for p in plants if p.namespace.startswith(below)), None)


def _model_of(params: dict):
    from chem_apc.models.registry import create_model

    overrides = dict(params.get("model_parameters") or {})
    overrides.update(
        {k.split(".", 1)[1]: v for k, v in params.items() if k.startswith("model_parameters.")}
    )
    return create_model(
        str(params.get("model", "")),
        overrides,
        str(params.get("model_module", "")),
        str(params.get("model_file", "")),
    )


def _cv_bounds(scenario: Scenario, node, fqn: str, factor: float) -> CvBounds | None:
    """The controller's CVs with the plant's bounds and allowance; None without a model."""
    import math

    plant = _plant_of(scenario, node.namespace)
    params = scenario.parameters_of(plant if plant is not None else node)
    try:
        model = _model_of(params)
    except Exception:  # noqa: BLE001 - the nodes refuse a bad model themselves, with a reason
        return None
    mine = scenario.parameters_of(node)
    cvs = list(mine.get("cv_names") or model.output_names)
    noise = params.get("measurement_noise_std") or 0.0
    if not isinstance(noise, (list, tuple)):
        noise = [noise] * len(model.outputs)
    limits, units = {}, {}
    for i, var in enumerate(model.outputs):
        if var.name not in cvs or not (math.isfinite(var.lower) and math.isfinite(var.upper)):
            continue
        sigma = float(noise[i]) if i < len(noise) else 0.0
        allowance = factor * sigma + BOUND_EPSILON * (var.upper - var.lower)
        limits[var.name] = (float(var.lower), float(var.upper), allowance)
        units[var.name] = var.unit
    topic = f"{node.namespace.rstrip('/')}/measurements"
    return CvBounds(fqn, topic, limits, units) if limits else None
