"""The executor every chem_apc node spins on, chosen in one place.

``CHEM_APC_EXECUTOR`` picks it: ``single`` (rclpy's ``SingleThreadedExecutor``, the
default) or ``events`` (rclpy's ``EventsExecutor`` from ``rclpy.experimental``, in the
Jazzy wheels: callbacks dispatched from the middleware's events instead of a wait set
rebuilt on every spin). ``benchmarks/bench_ros_overhead.py`` measures both side by side;
docs/benchmarks.md has the figures and docs/lifecycle.md the choice.
"""

from __future__ import annotations

import os

from chem_apc.errors import ConfigError

EXECUTOR_ENV = "CHEM_APC_EXECUTOR"
EXECUTORS = ("single", "events")
DEFAULT_EXECUTOR = "single"


def executor_name() -> str:
    """The chosen executor's name (``CHEM_APC_EXECUTOR``, else the default)."""
    name = os.environ.get(EXECUTOR_ENV, "").strip().lower() or DEFAULT_EXECUTOR
    if name not in EXECUTORS:
        raise ConfigError(f"{EXECUTOR_ENV}={name!r}: choose one of {list(EXECUTORS)}")
    return name


def make_executor(context=None):
    """A new executor of the chosen kind on ``context`` (rclpy's default if None)."""
    if executor_name() == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor(context=context)
