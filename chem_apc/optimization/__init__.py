"""Steady-state optimisation on the process models (IPOPT through CasADi)."""

from chem_apc.optimization.steady_state import SteadyStateResult, SteadyStateTarget

__all__ = ["SteadyStateResult", "SteadyStateTarget"]
