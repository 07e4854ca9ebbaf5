"""The step-test controller: designed test signals on the MVs, CVs kept inside limits.

Registered as ``step_test`` (:mod:`chem_apc.control.builtin`), so it runs under the same
node base, safety filter, modes and diagnostics as every controller (``step_test_node``).
At ``initialize`` the MVs in force become the test's operating point; each step then
applies ``mean + signal`` of the design (:mod:`~chem_apc.identification.signals`, GBN or
PRBS from the seed) to the tested MVs and holds the others.

Limits, as closed-loop automated testers keep them: a CV within ``cv_margin`` x its range
(default 10 %) of a limit, judged where its last change would take it in ``lookahead``
intervals (default 3: the dead time and lag still to come), backs off the tested MVs that
push it there (those whose
deviation times ``gain_signs`` points at the limit; every deviating MV when no signs are
given): they return to their operating value, and the step says so (WARN, the CV, its
value and the limit, the MVs). An MV stays backed off until the CV is out of
``1.5 x cv_margin`` again. After ``duration`` the MVs return to the operating point and the
controller reports the test complete.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from chem_apc.config.schema import ParamSpec, Schema
from chem_apc.control.interface import VariableModes, held_values
from chem_apc.control.result import DiagnosticLevel, MPCResult, SolveStatus
from chem_apc.errors import ConfigError
from chem_apc.identification.signals import SignalDesign, default_timing, gbn_design, prbs_design
from chem_apc.models.base import ProcessModel

RESUME_FACTOR = 1.5
"""A backed-off MV resumes once the CV is farther than 1.5 x the margin from the limit."""

STEP_TEST_SPECS = (
    ParamSpec(
        "test_mvs", "string_array", (), "MVs to test; empty: every MV", read_only=True, unique=True
    ),
    ParamSpec(
        "amplitudes",
        "double_array",
        (),
        "test amplitude per tested MV (+-)",
        "input units",
        lower=0.0,
        read_only=True,
    ),
    ParamSpec(
        "settling_time",
        "double",
        0.0,
        "expected settling time of the slowest pair; "
        "sets switching_time and duration where those are 0",
        "model time unit",
        lower=0.0,
        read_only=True,
    ),
    ParamSpec(
        "switching_time",
        "double",
        0.0,
        "mean time between switches; 0: settling_time/3",
        "model time unit",
        lower=0.0,
        read_only=True,
    ),
    ParamSpec(
        "duration",
        "double",
        0.0,
        "test length; 0: 10 x settling_time",
        "model time unit",
        lower=0.0,
        read_only=True,
    ),
    ParamSpec(
        "signal",
        "string",
        "gbn",
        "'gbn' (generalised binary noise) or 'prbs'",
        choices=("gbn", "prbs"),
        read_only=True,
    ),
    ParamSpec("seed", "integer", 0, "seed of the test signals", read_only=True),
    ParamSpec(
        "sample_time",
        "double",
        0.0,
        "test interval; 0 takes the model's",
        "model time unit",
        lower=0.0,
        read_only=True,
    ),
    ParamSpec(
        "cv_margin",
        "double",
        0.1,
        "back off when a CV is within this fraction of its range of a limit",
        "fraction of range",
        lower=0.0,
        upper=0.5,
    ),
    ParamSpec(
        "lookahead",
        "double",
        3.0,
        "a CV is judged where its last change would take it in this many intervals (the "
        "dead time and lag still to come)",
        "intervals",
        lower=0.0,
        upper=100.0,
    ),
    ParamSpec(
        "watch_cvs",
        "string_array",
        (),
        "CVs whose limits the test keeps; empty: every output with finite limits",
        unique=True,
    ),
    ParamSpec(
        "cv_lower",
        "double_array",
        (),
        "CV lower limits; empty: the model's",
        "output units",
        allow_infinite=True,
    ),
    ParamSpec(
        "cv_upper",
        "double_array",
        (),
        "CV upper limits; empty: the model's",
        "output units",
        allow_infinite=True,
    ),
    ParamSpec(
        "gain_signs",
        "double_array",
        (),
        "optional sign of each CV/MV gain (row-major, "
        "CV by tested MV; 0 = none): only MVs pushing a CV to its limit back off",
    ),
)


@dataclass(frozen=True)
class StepTestSettings:
    """A resolved step test (see :data:`STEP_TEST_SPECS`)."""

    sample_time: float
    test_mvs: tuple[str, ...]
    amplitudes: np.ndarray
    switching_time: float
    duration: float
    signal: str
    seed: int
    cv_margin: float
    lookahead: float
    watched: np.ndarray
    cv_lower: np.ndarray
    cv_upper: np.ndarray
    gain_signs: np.ndarray | None


def _limits(model: ProcessModel, values: dict, key: str, default: np.ndarray) -> np.ndarray:
    given = values.get(key) or ()
    if not given:
        return default
    if len(given) != model.ny:
        raise ConfigError(f"'{key}' needs one value per output ({model.ny}), got {len(given)}")
    return np.asarray(given, float)


def _watched(model: ProcessModel, names) -> np.ndarray:
    if not names:
        return np.ones(model.ny, bool)
    mask = np.zeros(model.ny, bool)
    for name in names:
        mask[model.index("outputs", name)] = True
    return mask


def resolve_step_test(model: ProcessModel, values: dict) -> StepTestSettings:
    """Validate step-test parameters against ``model`` and fill the defaults."""
    dt = values.get("sample_time") or model.sample_time
    mvs = tuple(values.get("test_mvs") or model.input_names)
    for name in mvs:
        model.index("inputs", name)
    amplitudes = np.asarray(values.get("amplitudes") or (), float)
    if amplitudes.size != len(mvs) or np.any(amplitudes <= 0):
        raise ConfigError(
            f"'amplitudes' needs one positive value per tested MV {list(mvs)}, got "
            f"{amplitudes.tolist()}"
        )
    switching, duration = values.get("switching_time", 0.0), values.get("duration", 0.0)
    settling = values.get("settling_time", 0.0)
    if (not switching or not duration) and not settling:
        raise ConfigError("give 'settling_time', or both 'switching_time' and 'duration'")
    if settling:
        default_sw, default_dur = default_timing(settling)
        switching, duration = switching or default_sw, duration or default_dur
    lo, hi = model.bounds("outputs")
    signs = values.get("gain_signs") or ()
    if signs and len(signs) != model.ny * len(mvs):
        raise ConfigError(
            f"'gain_signs' needs {model.ny} x {len(mvs)} values (CV by tested MV), got {len(signs)}"
        )
    return StepTestSettings(
        sample_time=float(dt),
        test_mvs=mvs,
        amplitudes=amplitudes,
        switching_time=float(max(switching, dt)),
        duration=float(duration),
        signal=values.get("signal", "gbn"),
        seed=int(values.get("seed", 0)),
        cv_margin=float(values.get("cv_margin", 0.1)),
        lookahead=float(values.get("lookahead", 3.0)),
        watched=_watched(model, values.get("watch_cvs") or ()),
        cv_lower=_limits(model, values, "cv_lower", lo),
        cv_upper=_limits(model, values, "cv_upper", hi),
        gain_signs=np.sign(np.asarray(signs, float)).reshape(model.ny, len(mvs)) if signs else None,
    )


def step_test_schema(name: str = "step_test_node") -> Schema:
    """The full parameter schema of step_test_node."""
    from chem_apc.config.schema import MODEL_SELECTION_SPECS
    from chem_apc.control.config import CONTROLLER_NODE_SPECS

    return Schema(name, MODEL_SELECTION_SPECS + STEP_TEST_SPECS + CONTROLLER_NODE_SPECS)


class StepTestController:
    """The ``step_test`` controller (see the module docstring)."""

    def __init__(self, model: ProcessModel, settings: StepTestSettings) -> None:
        self.model = model
        self.settings = settings
        self._cols = [model.index("inputs", n) for n in settings.test_mvs]
        self.modes = VariableModes()
        self._held: dict[str, float] = {}
        self.design = self._design(np.zeros(len(self._cols)))
        self.mean = model.nominal_input()
        self.k = 0
        self.backed_off = np.zeros(len(self._cols), bool)
        self.backoffs = 0
        self._u_last = self.mean.copy()
        self._started = False
        self._y_last: np.ndarray | None = None

    @property
    def cv_names(self) -> tuple[str, ...]:
        return self.model.output_names

    def _design(self, means: np.ndarray) -> SignalDesign:
        s = self.settings
        make = gbn_design if s.signal == "gbn" else prbs_design
        return make(
            list(s.test_mvs),
            list(means),
            list(s.amplitudes),
            s.switching_time,
            s.duration,
            s.sample_time,
            s.seed,
        )

    @property
    def samples(self) -> int:
        return len(self.design.values)

    def initialize(self, y: np.ndarray, u: np.ndarray) -> None:
        """The MVs in force become the operating point; the test starts at sample 0."""
        self.mean = np.asarray(u, float).copy()
        self.design = self._design(self.mean[self._cols])
        self.k = 0
        self.backed_off[:] = False
        self._u_last = self.mean.copy()
        self._started = True

    def update_settings(self, settings: StepTestSettings) -> None:
        """Tunable: ``cv_margin`` and the CV limits; the design itself is structural."""
        for key in ("test_mvs", "signal", "seed", "sample_time", "switching_time", "duration"):
            if getattr(settings, key) != getattr(self.settings, key):
                raise ConfigError(f"'{key}' is structural: restart the test to change it")
        if not np.array_equal(settings.amplitudes, self.settings.amplitudes):
            raise ConfigError("'amplitudes' is structural: restart the test to change it")
        self.settings = settings

    def set_modes(self, modes: VariableModes, u_current: np.ndarray) -> None:
        modes.check(self.cv_names, self.model.input_names)
        self._held = held_values(modes, list(self.model.input_names), u_current, self._held)
        self.modes = modes

    def _near_limits(self, y: np.ndarray) -> list[tuple[int, int, str]]:
        """(CV index, direction +1 upper / -1 lower, text) for CVs inside the margin, and
        the resume test for those inside ``RESUME_FACTOR`` x margin (text '')."""
        s = self.settings
        out = []
        slope = y - self._y_last if self._y_last is not None else np.zeros_like(y)
        self._y_last = y.copy()
        for i, now in enumerate(y):
            lo, hi = s.cv_lower[i], s.cv_upper[i]
            if not s.watched[i]:
                continue
            value = now + s.lookahead * slope[i]
            if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
                continue
            margin = s.cv_margin * (hi - lo)
            name, unit = self.model.outputs[i].name, self.model.outputs[i].unit
            if value >= hi - margin:
                out.append(
                    (
                        i,
                        1,
                        f"{name} = {value:.4g} {unit} within {margin:.3g} of its upper "
                        f"limit {hi:.4g}",
                    )
                )
            elif value <= lo + margin:
                out.append(
                    (
                        i,
                        -1,
                        f"{name} = {value:.4g} {unit} within {margin:.3g} of its lower "
                        f"limit {lo:.4g}",
                    )
                )
            elif value >= hi - RESUME_FACTOR * margin:
                out.append((i, 1, ""))
            elif value <= lo + RESUME_FACTOR * margin:
                out.append((i, -1, ""))
        return out

    def _pushing(self, i: int, direction: int, deviation: np.ndarray) -> np.ndarray:
        """Tested MVs whose deviation drives CV i toward the limit on ``direction``."""
        signs = self.settings.gain_signs
        if signs is None:
            return np.abs(deviation) > 0
        return signs[i] * np.sign(deviation) * direction > 0

    def step(
        self, y, setpoints, u_prev, setpoint_trajectory=None, *, mv_targets=None, disturbances=None
    ) -> MPCResult:
        """The next test move; setpoints are not used (the test has none)."""
        y = np.asarray(y, float).ravel()
        if y.size != self.model.ny:
            raise ConfigError(f"'y' needs {self.model.ny} values, got {y.size}")
        if not self._started:  # no initialize: the MVs in force are the operating point
            u_now = np.asarray(u_prev, float).ravel()
            self.initialize(y, u_now if np.all(np.isfinite(u_now)) else self.mean)
        if not np.all(np.isfinite(y)):
            return MPCResult(
                SolveStatus.NOT_SOLVED,
                self._u_last.copy(),
                DiagnosticLevel.WARN,
                "non-finite measurement: test move held",
            )
        complete = self.k >= self.samples
        signal = self.design.at(self.k)
        deviation = signal - self.mean[self._cols] if not complete else np.zeros(len(self._cols))
        near = self._near_limits(y)
        notes = []
        keep = np.zeros(len(self._cols), bool)
        for i, direction, text in near:
            push = self._pushing(i, direction, deviation)
            if text:  # inside the margin: every MV pushing toward the limit backs off
                notes.append(text)
                keep |= push
            else:  # between the margin and the resume band: backed-off MVs stay so
                keep |= self.backed_off & push
        self.backoffs += int(np.sum(keep & ~self.backed_off))
        self.backed_off = keep
        u = self.mean.copy()
        move = np.where(self.backed_off, self.mean[self._cols], self.mean[self._cols] + deviation)
        u[self._cols] = move
        for name, value in self._held.items():
            u[self.model.index("inputs", name)] = value
        self.k += 1
        self._u_last = u
        return self._result(u, notes, complete)

    def _result(self, u: np.ndarray, notes: list[str], complete: bool) -> MPCResult:
        names = [self.settings.test_mvs[j] for j in np.flatnonzero(self.backed_off)]
        level, message = DiagnosticLevel.OK, f"test sample {self.k} of {self.samples}"
        if complete:
            message = "step test complete: MVs at the operating point"
        if names:
            level = DiagnosticLevel.WARN
            message = f"backing off {', '.join(names)}: " + ("; ".join(notes) or "CV near a limit")
        return MPCResult(
            SolveStatus.OPTIMAL,
            u,
            level,
            message,
            diagnostics={
                "test_sample": self.k,
                "test_samples": self.samples,
                "test_complete": int(complete),
                "backed_off": ",".join(names),
                "backoffs": self.backoffs,
            },
        )
