"""State and disturbance estimation for offset-free control.

:mod:`chem_apc.estimation.kalman` holds the linear estimators of the linear MPC (steady-state
Kalman filter, filtered output bias, measured states) and the augmented disturbance model
they share; :mod:`chem_apc.estimation.ekf` the extended Kalman filter of the nonlinear MPC.
"""

from chem_apc.estimation.kalman import (
    AugmentedModel,
    LinearEstimator,
    MeasuredStateEstimator,
    OutputBiasEstimator,
    SteadyStateKalmanFilter,
    build_augmented_model,
    build_estimator,
    check_detectability,
    linear_deviation_model,
    steady_consistent_state,
)

__all__ = [
    "AugmentedModel",
    "LinearEstimator",
    "MeasuredStateEstimator",
    "OutputBiasEstimator",
    "SteadyStateKalmanFilter",
    "build_augmented_model",
    "build_estimator",
    "check_detectability",
    "linear_deviation_model",
    "steady_consistent_state",
]
