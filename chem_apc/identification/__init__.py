"""Identification of linear models with dead times from step-test bags (no ROS).

``from_bag`` reads a unit's test from a bag onto the controller's sample grid, ``identify``
fits a FIR-based or an N4SID model (:class:`IdentificationSettings`), and the result's model
is a :class:`chem_apc.models.DiscreteLinearModel` that any node loads from its model file.
"""

from chem_apc.identification.data import IdentificationRefused, StepTestData, from_bag
from chem_apc.identification.identify import (
    IdentificationResult,
    IdentificationSettings,
    identify,
    simulation_fit,
)

__all__ = [
    "IdentificationRefused",
    "IdentificationResult",
    "IdentificationSettings",
    "StepTestData",
    "from_bag",
    "identify",
    "simulation_fit",
]
