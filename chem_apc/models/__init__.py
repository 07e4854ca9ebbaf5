"""Plant models: names, units, bounds, nominal point, dynamics, outputs, economics.

No solver and no ROS here.
"""

from chem_apc.models.base import (
    LinearStateSpaceModel,
    Objective,
    Parameter,
    ProcessModel,
    Variable,
)
from chem_apc.models.discrete_linear import DiscreteLinearModel
from chem_apc.models.parameters import FRACTION, NONNEGATIVE, POSITIVE
from chem_apc.models.registry import (
    available_models,
    create_model,
    load_model_module,
    model_class,
    register_model,
)

__all__ = [
    "DiscreteLinearModel",
    "FRACTION",
    "NONNEGATIVE",
    "POSITIVE",
    "LinearStateSpaceModel",
    "Objective",
    "Parameter",
    "ProcessModel",
    "Variable",
    "available_models",
    "create_model",
    "load_model_module",
    "model_class",
    "register_model",
]
