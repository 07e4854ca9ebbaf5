"""Estimators built from a controller's settings, for injection into the controller.

``settings`` is a resolved :class:`chem_apc.control.config.MPCSettings` (any object with
its fields ``estimator``, ``estimated_disturbances``, ``process_noise``,
``disturbance_noise``, ``measurement_noise``, ``bias_filter`` and ``sample_time``).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from chem_apc.estimation.ekf import Estimator, make_estimator
from chem_apc.estimation.kalman import (
    LinearEstimator,
    build_augmented_model,
    build_estimator,
    linear_deviation_model,
)
from chem_apc.models.base import ProcessModel


def linear_estimator(
    model: ProcessModel, settings, lin: Mapping[str, np.ndarray] | None = None
) -> LinearEstimator:
    """The linear estimator that ``settings.estimator`` names ('kalman', 'bias', 'none') on
    the disturbance-augmented deviation model ``lin`` (default: the model's nominal point);
    the augmented model is ``estimator.aug``. ``settings.measured_disturbances`` enter as
    known inputs (``aug.Bm``, ``aug.Dm``), not estimated.

    Raises:
        ConfigError: if the estimator cannot work on this model (detectability, noise).
    """
    if lin is None:
        lin = linear_deviation_model(model, settings.sample_time)
    kind = "none" if settings.estimator == "none" else None
    measured = tuple(getattr(settings, "measured_disturbances", ()))
    aug = build_augmented_model(lin, model, settings.estimated_disturbances, kind, measured)
    return build_estimator(
        settings.estimator,
        aug,
        settings.process_noise,
        settings.disturbance_noise,
        settings.measurement_noise,
        settings.bias_filter,
        model.state_names,
    )


def nonlinear_estimator(model: ProcessModel, settings) -> Estimator:
    """The nonlinear estimator that ``settings.estimator`` names: EKF ('kalman'), open-loop
    model plus filtered output bias ('bias') or measured states ('none')."""
    return make_estimator(model, settings)
