"""Golden-bag regression: a controller's recorded answers against a replay's, step by step.

A golden bag holds a closed-loop run: the plant side (``measurements``, ``mv_applied``,
``setpoints`` or ``targets/*``, ``disturbances``, ``/clock``) and the controller's answers
(``mv``, ``mpc/prediction`` and the statuses on its ``<node>/status`` topic). The replay
(:mod:`chem_apc.ros.replay`) feeds the recorded plant side into the controller node under
test in lockstep; this module compares what it answered with what the bag holds.

Every number is compared numerically, ``|new - golden| <= atol + rtol * |golden|`` in the
variable's own units, with a tolerance that follows from the arithmetic that produced it
(``TOLERANCES`` and :class:`AnswerTolerances`; docs/bags.md, "Tolerances"):

- a float64 controller (QP, NLP, Kalman filter): its answers are solutions of linear systems
  solved in float64 (unit round-off 1.1e-16) whose condition numbers stay below about 1e8,
  so another BLAS or LAPACK kernel moves them by about 1e-8 relative at most; 1e-6 leaves
  two decades of room and is still far below the effect of any real change (a changed weight,
  horizon or price moves the moves by 1e-3 of their range or more);
- a float32 learned policy: the replay derives its bound from the network's weights
  (:func:`chem_apc.learning.float_error.policy_disagreement`, a worst case over every input)
  and passes it in, per action and per MV;
- a number printed in a diagnostic string (``'0.05,355'``, ``'[-1.0, -0.057308]'``,
  ``'T=380'``): the text around the numbers must be the same, and each number may differ by
  the tolerance of its value plus the rounding of both printed values (the nodes print at most
  6 significant digits or 6 decimals: :func:`printed_rounding`).

Wall-time fields (``*_ms``: solve and step times) and ``IGNORED_FIELDS`` are not compared.
A difference is reported with the topic, the sim time, the variable and the size of the
difference.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from rosbags.rosbag2 import Reader

from chem_apc.bags.reader import DIAGNOSTIC_ARRAY, BagError, typestore
from chem_apc.config.diagnostics import STATUS_SUFFIX


class Tolerance(NamedTuple):
    """``|new - golden| <= atol + rtol * |golden|``, in the variable's units; ``atol`` may be
    one value per element (per MV of an ``mv`` message, per component of a printed list)."""

    rtol: float
    atol: float | Sequence[float]


TOLERANCES: dict[str, Tolerance] = {
    "mv": Tolerance(rtol=1e-6, atol=1e-6),
    "mpc/prediction": Tolerance(rtol=1e-5, atol=1e-5),
}
"""Per controller-side topic (relative to the unit namespace). The replay feeds the same
bytes into the same deterministic solvers, so answers agree to solver round-off; these
bounds leave room for a different CPU or BLAS, not for a changed controller."""
DEFAULT_TOLERANCE = Tolerance(rtol=1e-6, atol=1e-6)
DIAGNOSTIC_TOLERANCE = Tolerance(rtol=1e-6, atol=1e-6)
"""The values a float64 controller prints in its diagnostics (targets, estimates, moves):
the same arithmetic as its moves, so the same bound; printing adds :func:`printed_rounding`."""
PRINTED_DIGITS = 6
"""The nodes print numbers with 6 significant digits (``:.6g``) or 6 decimals
(``round(x, 6)``)."""
WALL_TIME_FIELDS = ("solve_time_ms", "solve_time_s")
WALL_TIME_SUFFIXES = ("_ms",)
"""Values that measure wall time (``solve_time_ms``, ``step_ms`` and every other ``*_ms`` of
a diagnostic status; ``solve_time_s`` of ``rto/economics``): never compared, by the
regression test or the determinism comparison."""
IGNORED_FIELDS = ("iterations",)
"""Solver effort, not behaviour: may differ on another CPU while the answer does not."""
PLANT_SIDE = ("measurements", "mv_applied", "setpoints", "disturbances")
"""Plant-side topics of a unit (plus every ``targets/*`` topic and ``/clock``)."""
CONTROLLER_SIDE = ("mv", "mpc/prediction")
RTO_SIDE = ("targets/rto", "rto/economics", "rto/ack")
"""rto_node's answers (relative to the unit namespace), when the replay runs it too."""


def answers_of(executable: str, role: str) -> tuple[str, ...]:
    """The topics a node under test answers on: a controller's moves and predictions, an
    RTO's targets, economics and acknowledgements; () for a node the replay does not run."""
    if role == "controller":
        return CONTROLLER_SIDE
    if executable == "rto_node":
        return RTO_SIDE
    return ()


MAX_REPORTED = 20


class RawMessage(NamedTuple):
    """One message of a bag: topic, ROS type, sim-time stamp (ns), CDR bytes."""

    topic: str
    msgtype: str
    stamp: int
    data: bytes


@dataclass
class GoldenBag:
    """The messages of a golden bag in storage order and its topics' offered QoS."""

    path: Path
    messages: list[RawMessage]
    offered_qos: dict[str, list] = field(default_factory=dict)

    def steps(self) -> list[int]:
        """The sim-time stamps of the bag's /clock messages, in order (one per step)."""
        return [m.stamp for m in self.messages if m.topic == "/clock"]


def load_golden(path: str | Path) -> GoldenBag:
    """Read a bag's raw messages (the package reader's integrity checks apply first)."""
    from chem_apc.bags.reader import read_bag

    path = Path(path)
    read_bag(path)  # counts and digest: a damaged golden bag fails here, with the reason
    reader = Reader(path)
    reader.open()
    try:
        messages = [
            RawMessage(c.topic, c.msgtype, int(t), bytes(raw)) for c, t, raw in reader.messages()
        ]
        qos = {
            c.topic: list(getattr(c.ext, "offered_qos_profiles", []) or [])
            for c in reader.connections
        }
    finally:
        reader.close()
    return GoldenBag(path, messages, qos)


def unit_topic(namespace: str, name: str) -> str:
    return f"{namespace.rstrip('/')}/{name}"


def is_plant_side(topic: str, namespace: str, answered: Sequence[str] = CONTROLLER_SIDE) -> bool:
    """Whether the replay publishes ``topic`` into the nodes under test, whose answers are
    ``answered`` (relative names): the plant's topics, any ``*measurements`` topic (the
    RTO's own, with the plant's handshake) and every ``targets/*`` the nodes under test do
    not publish themselves."""
    if topic == "/clock":
        return True
    prefix = namespace.rstrip("/") + "/"
    if not topic.startswith(prefix):
        return False
    name = topic[len(prefix) :]
    if name in answered:
        return False
    return name in PLANT_SIDE or name.startswith("targets/") or name.endswith("measurements")


def status_topics(node_fqns: Iterable[str]) -> list[str]:
    """The nodes' own status topics (``/cstr/mpc_node/status``: every status each sent,
    chem_apc.ros.diagnostics_out), where the replay reads and compares their statuses."""
    return [f"{fqn}{STATUS_SUFFIX}" for fqn in node_fqns]


def controller_status(status_name: str, controller_fqns: Iterable[str]) -> bool:
    """A /diagnostics status of one of the controllers under test ('/cstr/mpc_node: mpc')."""
    return any(status_name.startswith(f"{fqn}:") for fqn in controller_fqns)


# -- comparison ------------------------------------------------------------------------------


@dataclass
class RegressionResult:
    """Outcome of :func:`compare_answers`: ``passed``, and every difference found."""

    passed: bool = True
    problems: list[str] = field(default_factory=list)
    compared: dict[str, int] = field(default_factory=dict)

    def add(self, text: str) -> None:
        self.passed = False
        if len(self.problems) < MAX_REPORTED:
            self.problems.append(text)

    def summary(self) -> str:
        head = "matches the golden bag" if self.passed else "differs from the golden bag"
        counts = ", ".join(f"{t} x{n}" for t, n in sorted(self.compared.items()))
        return "\n".join([f"{head} ({counts})", *self.problems])


def _array(data: bytes, msgtype: str) -> tuple[tuple[str, ...], np.ndarray]:
    msg = typestore().deserialize_cdr(data, msgtype)
    dims = msg.layout.dim
    label = dims[-1].label if dims else ""
    names = tuple(n.strip() for n in label.split(",")) if label else ()
    values = np.asarray(msg.data, dtype=np.float64)
    if len(dims) == 2:
        values = values.reshape(int(dims[0].size), -1)
    return names, values


def _compare_array(
    topic: str,
    t_s: float,
    golden: RawMessage,
    new: RawMessage,
    tol: Tolerance,
    out: RegressionResult,
) -> None:
    g_names, g = _array(golden.data, golden.msgtype)
    n_names, n = _array(new.data, new.msgtype)
    if g_names != n_names or g.shape != n.shape:
        out.add(
            f"{topic} at t={t_s:g} s: carries {list(n_names)} shape {n.shape}, "
            f"the golden bag {list(g_names)} shape {g.shape}"
        )
        return
    diff = np.abs(n - g)
    atol = _atol(tol, g.shape[-1]) if g.ndim >= 1 and g.size else np.asarray(tol.atol, float)
    limit = atol + tol.rtol * np.abs(g)
    bad = ~(diff <= limit) & ~(np.isnan(n) & np.isnan(g))
    if (
        g.ndim == 1 and len(g_names) == g.size
    ):  # wall time and solver effort in a named array (economics)
        bad &= np.array([not (is_wall_time_field(x) or x in IGNORED_FIELDS) for x in g_names])
    if bad.any():
        flat = np.argmax(np.where(bad, diff, -1.0).ravel())
        index = np.unravel_index(flat, g.shape)
        name = g_names[index[-1]] if g_names else str(index)
        row = f" (prediction step {index[0]})" if g.ndim == 2 else ""
        element_atol = float(np.broadcast_to(atol, g.shape)[index])
        out.add(
            f"{topic} at t={t_s:g} s: {name}{row} is {n[index]:.9g}, golden {g[index]:.9g}: "
            f"differs by {diff[index]:.3g} (tolerance {element_atol:g} + {tol.rtol:g}*|golden|)"
        )


NUMBER = re.compile(r"[-+]?(?:nan|inf(?:inity)?|(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)", re.I)
"""A number as Python, ``:g`` or ``str(list)`` print it."""


def text_numbers(text: str) -> tuple[str, list[str]]:
    """The text with every number replaced by ``#``, and the numbers' tokens, in order."""
    return NUMBER.sub("#", text), NUMBER.findall(text)


def printed_rounding(token: str) -> float:
    """How far a printed number may be from the value it printed [the value's unit].

    Half a unit in its last printed digit, and at most what the nodes' own printing rounds
    off (:data:`PRINTED_DIGITS` significant digits or decimals; ``str`` drops trailing zeros,
    so ``'0.5'`` may stand for 0.4999996): ``max(0.5e-6, 0.5 * 10**(e - 5))`` for a number of
    decimal exponent ``e``. Not a finite number: 0.
    """
    value = float(token)
    if not math.isfinite(value):
        return 0.0
    mantissa, _, exponent = token.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    half_unit = 0.5 * 10.0 ** (int(exponent or 0) - decimals)
    magnitude = math.floor(math.log10(abs(value))) if value else -PRINTED_DIGITS
    convention = max(0.5 * 10.0**-PRINTED_DIGITS, 0.5 * 10.0 ** (magnitude - PRINTED_DIGITS + 1))
    return min(half_unit, convention)


def _atol(tol: Tolerance, count: int) -> np.ndarray:
    atol = np.asarray(tol.atol, dtype=float)
    if atol.ndim == 0 or atol.size != count:
        return np.full(count, float(np.max(atol)))
    return atol


def compare_printed(golden: str, new: str, tol: Tolerance) -> str | None:
    """None when two printed values agree; else why not (text or the largest difference).

    The text around the numbers must be equal; each number within the tolerance of its
    value plus both printings' rounding (:func:`printed_rounding`); NaN matches NaN and an
    infinity the same infinity.
    """
    g_text, g_tokens = text_numbers(golden)
    n_text, n_tokens = text_numbers(new)
    if g_text != n_text or len(g_tokens) != len(n_tokens):
        return f"is {new!r}, golden {golden!r}"
    if not g_tokens:
        return None
    g = np.array([float(t) for t in g_tokens])
    n = np.array([float(t) for t in n_tokens])
    rounding = np.array(
        [printed_rounding(a) + printed_rounding(b) for a, b in zip(g_tokens, n_tokens)]
    )
    with np.errstate(invalid="ignore"):
        diff = np.abs(n - g)
        limit = _atol(tol, g.size) + tol.rtol * np.abs(g) + rounding
        same = (n == g) | (np.isnan(n) & np.isnan(g))
        ok = same | (diff <= limit)
    if ok.all():
        return None
    worst = int(np.argmax(np.where(ok, -1.0, np.nan_to_num(diff, nan=np.inf))))
    return (
        f"is {new}, golden {golden}: {g_tokens[worst]} -> {n_tokens[worst]} differs by "
        f"{diff[worst]:.3g} (tolerance {limit[worst]:.3g}: {_atol(tol, g.size)[worst]:g} + "
        f"{tol.rtol:g}*|golden| + printed rounding {rounding[worst]:.3g})"
    )


def _diagnostic_statuses(raw: RawMessage, fqns: Sequence[str]) -> list[Any]:
    msg = typestore().deserialize_cdr(raw.data, DIAGNOSTIC_ARRAY)
    return [s for s in msg.status if controller_status(s.name, fqns)]


def _values(status: Any) -> dict[str, str]:
    """Key values of a DiagnosticStatus message or a reader's DiagnosticRecord."""
    if isinstance(status.values, dict):
        return dict(status.values)
    return {kv.key: kv.value for kv in status.values}


def _level(status: Any) -> int:
    """The level of a rosbags DiagnosticStatus (a byte) as an int."""
    level = status.level
    return level[0] if isinstance(level, (bytes, bytearray)) else int(level)


def is_wall_time_field(key: str) -> bool:
    """Fields that measure wall time (solve and step times): never compared."""
    return key in WALL_TIME_FIELDS or key.endswith(WALL_TIME_SUFFIXES)


def compare_status(
    where: str,
    golden: Any,
    new: Any,
    out: RegressionResult,
    tolerances: Mapping[str, Tolerance] | None = None,
) -> None:
    """Compare two DiagnosticStatus messages by the fields that matter: the level, the
    message, and every value except wall-time fields and ``IGNORED_FIELDS``: the numbers in
    a message or value within their tolerance (``tolerances[key]``, else
    ``DIAGNOSTIC_TOLERANCE``) plus printing (:func:`compare_printed`), the text exactly."""
    g_values, n_values = _values(golden), _values(new)
    g_level, n_level = _level(golden), _level(new)
    message_diff = compare_printed(golden.message, new.message, DIAGNOSTIC_TOLERANCE)
    if g_level != n_level or message_diff is not None:
        out.add(f"{where}: level {n_level} {new.message!r}, golden {g_level} {golden.message!r}")
    tolerances = tolerances or {}
    for key in sorted(set(g_values) | set(n_values)):
        if is_wall_time_field(key) or key in IGNORED_FIELDS:
            continue
        g_text, n_text = g_values.get(key), n_values.get(key)
        if g_text is None or n_text is None:
            out.add(f"{where}: {key} is {n_text!r}, golden {g_text!r}")
            continue
        problem = compare_printed(g_text, n_text, tolerances.get(key, DIAGNOSTIC_TOLERANCE))
        if problem is not None:
            out.add(f"{where}: {key} {problem}")


@dataclass(frozen=True)
class AnswerTolerances:
    """One node's tolerances where its arithmetic is not the float64 default: per answered
    topic (relative name: ``mv``) and per diagnostic key (``action``), with the reason."""

    topics: Mapping[str, Tolerance] = field(default_factory=dict)
    diagnostics: Mapping[str, Tolerance] = field(default_factory=dict)
    reason: str = ""


def compare_answers(
    golden: Sequence[RawMessage],
    new: Sequence[RawMessage],
    namespace: str,
    controller_fqns: Sequence[str],
    answered: Sequence[str] = CONTROLLER_SIDE,
    tolerances: Mapping[str, AnswerTolerances] | None = None,
) -> RegressionResult:
    """Compare the answers (``answered``: the nodes under test's topics, relative to
    ``namespace``) of a golden bag with a replay's, and the statuses of ``controller_fqns``.

    Both are lists of :class:`RawMessage` stamped with the step's sim time; messages are
    paired per topic in order, and each pair must carry the same stamp. ``tolerances``
    (per node name, as in ``controller_fqns``) replace ``TOLERANCES`` for the nodes whose
    arithmetic differs (a float32 policy).
    """
    out = RegressionResult()
    tolerances = tolerances or {}
    own = [tolerances[f] for f in controller_fqns if f in tolerances]
    topics = [unit_topic(namespace, name) for name in answered]
    for topic in topics:
        g = [m for m in golden if m.topic == topic]
        n = [m for m in new if m.topic == topic]
        name = topic[len(namespace.rstrip("/")) + 1 :]
        tol = next(
            (t.topics[name] for t in own if name in t.topics),
            TOLERANCES.get(name, DEFAULT_TOLERANCE),
        )
        _compare_sequence(topic, g, n, tol, out)
    g_diag = _statuses(golden, controller_fqns)
    n_diag = _statuses(new, controller_fqns)
    out.compared["statuses (nodes under test)"] = min(len(g_diag), len(n_diag))
    if len(g_diag) != len(n_diag):
        out.add(
            f"{', '.join(status_topics(controller_fqns))}: {len(n_diag)} statuses, the golden "
            f"bag has {len(g_diag)}"
        )
    for (gs, g), (ns, n) in zip(g_diag, n_diag):
        where = f"status {g.name} at t={gs * 1e-9:g} s"
        if gs != ns:
            out.add(f"{where}: the replay's status is stamped t={ns * 1e-9:g} s")
        fqn = next((f for f in controller_fqns if controller_status(g.name, [f])), "")
        node = tolerances.get(fqn)
        compare_status(where, g, n, out, node.diagnostics if node else None)
    return out


def _statuses(messages: Sequence[RawMessage], fqns: Sequence[str]) -> list[tuple[int, Any]]:
    topics = set(status_topics(fqns))
    return [
        (m.stamp, s) for m in messages if m.topic in topics for s in _diagnostic_statuses(m, fqns)
    ]


def _compare_sequence(
    topic: str,
    golden: Sequence[RawMessage],
    new: Sequence[RawMessage],
    tol: Tolerance,
    out: RegressionResult,
) -> None:
    out.compared[topic] = min(len(golden), len(new))
    if len(golden) != len(new):
        where = new[len(golden)].stamp if len(new) > len(golden) else golden[len(new)].stamp
        out.add(
            f"{topic}: {len(new)} messages, the golden bag has {len(golden)} "
            f"(first unmatched at t={where * 1e-9:g} s)"
        )
    for g, n in zip(golden, new):
        if g.stamp != n.stamp:
            out.add(
                f"{topic}: golden message at t={g.stamp * 1e-9:g} s "
                f"answered at t={n.stamp * 1e-9:g} s"
            )
            return
        _compare_array(topic, g.stamp * 1e-9, g, n, tol, out)


def check_golden_dir(directory: Path) -> tuple[Path, Path]:
    """The bag and scenario of a golden directory (``bag/`` and ``scenario.yaml``)."""
    bag, scenario = directory / "bag", directory / "scenario.yaml"
    if not (bag / "metadata.yaml").is_file() or not scenario.is_file():
        raise BagError(
            f"{directory}: a golden directory holds bag/ (with metadata.yaml) and "
            "scenario.yaml; regenerate it with 'python -m chem_apc.bags.golden regenerate'"
        )
    return bag, scenario
