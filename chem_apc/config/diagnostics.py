"""The one parameter every stepping node has for its diagnostics' rate
(``chem_apc.ros.diagnostics_out`` publishes by it)."""

from chem_apc.config.schema import ParamSpec

PERIOD_PARAMETER = "diagnostics_period_steps"

STATUS_SUFFIX = "/status"
"""A node's own status topic (every status it sends) is its fully qualified name + this."""

DIAGNOSTICS_PERIOD_SPEC = ParamSpec(
    PERIOD_PARAMETER,
    "integer",
    10,
    "a status on /diagnostics at least every this many steps, and at once when its level or "
    "message changes (every step's status is on the node's ~/status topic); 1: every step",
    "steps",
    lower=1,
    upper=1000000,
)
