"""Steady-state optimisation on the process models (IPOPT through CasADi): steady-state
targets for the controllers, economic optimisation (RTO), steady-state detection and
adaptation of the model to the plant."""

from chem_apc.optimization.adaptation import (
    EstimationResult,
    ModifierAdaptation,
    ParameterEstimator,
)
from chem_apc.optimization.economic import (
    EconomicOptimizer,
    EconomicResult,
    EconomicStatus,
    Modifiers,
)
from chem_apc.optimization.rto import RealTimeOptimizer, RTOExecution, RTOSettings
from chem_apc.optimization.ss_detection import (
    SteadyStateDetector,
    SteadyStateSettings,
    SteadyStateStatus,
)
from chem_apc.optimization.steady_state import SteadyStateResult, SteadyStateTarget

__all__ = [
    "EconomicOptimizer",
    "EconomicResult",
    "EconomicStatus",
    "EstimationResult",
    "ModifierAdaptation",
    "Modifiers",
    "ParameterEstimator",
    "RTOExecution",
    "RTOSettings",
    "RealTimeOptimizer",
    "SteadyStateDetector",
    "SteadyStateResult",
    "SteadyStateSettings",
    "SteadyStateStatus",
    "SteadyStateTarget",
]
