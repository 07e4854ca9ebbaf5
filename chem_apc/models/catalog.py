"""Imports every built-in model module so that each registers itself."""

from chem_apc.models import distillation, nonlinear_cstr  # noqa: F401
