"""The built-in controllers' factories: estimator and target built here, injected."""

from __future__ import annotations

from chem_apc.control.config import MPCSettings
from chem_apc.control.registry import register_controller
from chem_apc.models.base import ProcessModel


@register_controller("linear")
def linear_mpc(model: ProcessModel, settings: MPCSettings):
    """Offset-free linear MPC on OSQP, its Kalman/bias estimator and QP target injected."""
    from chem_apc.control.linear_mpc import LinearMPC, linear_parts

    estimator, target = linear_parts(model, settings)
    return LinearMPC(model, settings, estimator=estimator, target=target)


@register_controller("nonlinear")
def nonlinear_mpc(model: ProcessModel, settings: MPCSettings):
    """Nonlinear MPC on CasADi (``nlp_solver``), its EKF and SQP/IPOPT target injected."""
    from chem_apc.control.nmpc import NonlinearMPC, nonlinear_parts

    estimator, target = nonlinear_parts(model, settings)
    return NonlinearMPC(model, settings, estimator=estimator, target=target)


@register_controller("step_test")
def step_test(model: ProcessModel, settings):
    """The step-test signal generator (GBN/PRBS per MV, backs off near CV limits)."""
    from chem_apc.identification.step_test import StepTestController

    return StepTestController(model, settings)
