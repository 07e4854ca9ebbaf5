"""The package's exceptions: few, and each message says how to fix the problem."""


class ChemApcError(Exception):
    """Base class of every error chem_apc raises on purpose."""


class ConfigError(ChemApcError, ValueError):
    """A configuration value is missing, unknown, mistyped or out of range.

    The message names the key and the accepted values.
    """


class SolverError(ChemApcError, RuntimeError):
    """A numerical solver could not be built or returned no usable result."""


class MessageError(ChemApcError, ValueError):
    """A received message does not match what the receiver is configured for."""
