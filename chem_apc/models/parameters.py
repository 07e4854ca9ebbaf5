"""Model constants and their declared ranges.

Every constant of a model (a volume, a rate constant, a price) declares the range in which
the model means something: a volume and a rate constant are positive, a product's price is
positive, a by-product's value may be negative (a disposal cost). A value outside its range
is refused wherever it enters, at start (``model_parameters.<name>`` in a node's YAML) and
at run time (``ros2 param set`` on a tunable one), with the name and the range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from chem_apc.errors import ConfigError

POSITIVE: dict[str, Any] = {"lower": 0.0, "lower_open": True}
"""Range keywords of a strictly positive constant (volumes, rate constants, densities)."""
NONNEGATIVE: dict[str, Any] = {"lower": 0.0}
"""Range keywords of a constant >= 0 (activation energies, costs that cannot pay)."""
FRACTION: dict[str, Any] = {"lower": 0.0, "upper": 1.0}
"""Range keywords of a fraction in [0, 1] (yields, purities, conversions)."""


@dataclass(frozen=True)
class Parameter:
    """A fixed model constant that a scenario YAML may override.

    Attributes:
        name: identifier (``model_parameters.<name>`` in a node's YAML).
        value: the model's own value [unit].
        unit: engineering unit.
        description: one line for humans.
        lower, upper: the declared range [unit] (``-inf``/``inf``: unbounded side; the
            value must be finite in any case).
        lower_open: the lower bound itself is excluded (a volume ``> 0``).
    """

    name: str
    value: float
    unit: str
    description: str = ""
    lower: float = -math.inf
    upper: float = math.inf
    lower_open: bool = False

    def __post_init__(self) -> None:
        if math.isnan(self.lower) or math.isnan(self.upper) or self.lower > self.upper:
            raise ConfigError(
                f"parameter '{self.name}': declared range [{self.lower}, {self.upper}] is empty"
            )
        reason = self.reason(self.value)
        if reason:
            raise ConfigError(f"the model's own value of {reason}")

    @property
    def range_text(self) -> str:
        """The declared range as an interval, for example ``(0, inf) m3``."""
        left = "(" if self.lower_open or math.isinf(self.lower) else "["
        right = ")" if math.isinf(self.upper) else "]"
        unit = f" {self.unit}" if self.unit and self.unit not in ("-", "1") else ""
        return f"{left}{self.lower:g}, {self.upper:g}{right}{unit}"

    def contains(self, value: float) -> bool:
        """Whether ``value`` is finite and inside the declared range."""
        if not math.isfinite(value):
            return False
        above = value > self.lower if self.lower_open else value >= self.lower
        return above and value <= self.upper

    def reason(self, value: Any) -> str | None:
        """Why ``value`` is refused for this constant, or ``None`` if it is accepted."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return (
                f"model parameter '{self.name}' must be a number, "
                f"got {value!r} ({type(value).__name__})"
            )
        if self.contains(float(value)):
            return None
        if not math.isfinite(float(value)):
            return (
                f"model parameter '{self.name}' must be finite (within {self.range_text}), "
                f"got {value!r}; set model_parameters.{self.name} within it"
            )
        return (
            f"model parameter '{self.name}' = {value!r} is outside its declared range "
            f"{self.range_text} ({self.description or self.name}); set "
            f"model_parameters.{self.name} within it"
        )


def check_parameter(parameter: Parameter, value: Any, model: str) -> float:
    """``value`` as a float if ``parameter`` accepts it, else a ConfigError naming ``model``."""
    reason = parameter.reason(value)
    if reason:
        raise ConfigError(f"model '{model}': {reason}")
    return float(value)
