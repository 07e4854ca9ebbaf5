"""Imports every built-in model module so that each registers itself."""

from chem_apc.models import (  # noqa: F401
    batch_reactor,
    cstr_rto,
    cstr_rto_jacket,
    distillation,
    multiproduct,
    nonlinear_cstr,
    reactor_column,
    rl_cstr,
    yield_energy,
)
