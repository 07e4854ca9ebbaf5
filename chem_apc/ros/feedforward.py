"""Measured disturbances for a controller node: the ``disturbances`` topic, checked.

A controller whose settings name ``measured_disturbances`` takes them as feedforward. The
plant publishes them on ``disturbances`` (a named array, QoS ``MEASUREMENTS``) just before
each ``measurements`` message; :class:`DisturbanceInput` keeps what arrived:

* the names are checked against the configuration (:func:`parse_named_array`); a
  malformed or misnamed message counts as an arrival of NaN values (the controller keeps
  the last good ones, with a WARN), with a note naming the problem;
* each value is checked for plausibility like a measurement (the model's disturbance
  limits widened by ``MEASUREMENT_MARGIN`` x scale); a refused value becomes NaN, with a
  note;
* lockstep ordering: two topics are not ordered across DDS, so with ``trigger:
  measurement`` a measurement that finds no disturbance message since the previous step
  waits for it (:meth:`DisturbanceInput.should_wait`), at most ``wait_s`` of wall-clock
  time; after a timeout the input is *silent*: steps go on with the last values, each
  with a WARN, and no longer wait until a disturbance message arrives again.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
from std_msgs.msg import Float64MultiArray

from chem_apc.errors import MessageError
from chem_apc.models.base import ProcessModel, Variable
from chem_apc.models.plausibility import MEASUREMENT_MARGIN, implausible
from chem_apc.ros.messages import parse_named_array

TOPIC = "disturbances"
DISTURBANCE_WAIT_S = 1.0
"""Longest wall-clock wait of a measurement for its disturbance message [s] (at most the
node's ``measurement_timeout_s``)."""


class DisturbanceInput:
    """The latest measured disturbances of a controller node (see the module docstring).

    Args:
        names: ``settings.measured_disturbances``, in the controller's order.
        variables: the model's disturbance :class:`Variable` of each name.
    """

    def __init__(self, names: Sequence[str], variables: Sequence[Variable]) -> None:
        self.names = tuple(names)
        self.variables = tuple(variables)
        self.values = np.full(len(self.names), np.nan)
        """Latest values as received, NaN where refused (None arrived yet: all NaN)."""
        self.fresh = False
        """A message arrived since the last :meth:`take`."""
        self.silent = False
        self.last_wall: float | None = None
        self.received = 0

    def receive(self, msg: Float64MultiArray) -> list[str]:
        """Keep the values of ``msg``; return the notes about it ([] if all was good)."""
        was_silent, self.silent = self.silent, False
        self.fresh, self.last_wall = True, time.monotonic()
        self.received += 1
        notes = ["'disturbances' resumed; feedforward on the measured values again"]
        notes = notes if was_silent else []
        try:
            values = parse_named_array(msg, self.names, TOPIC)
        except MessageError as exc:
            self.values = np.full(len(self.names), np.nan)
            return [*notes, f"{exc}; the controller keeps the last good disturbances"]
        pairs = zip(values, self.variables)
        problems = [implausible([v], [var], MEASUREMENT_MARGIN) for v, var in pairs]
        if any(problems):
            values = np.where([bool(p) for p in problems], np.nan, values)
            lines = "; ".join(line for p in problems for line in p)
            notes.append(f"disturbances refused ({lines}); the last good value is used")
        self.values = np.asarray(values, float)
        return notes

    def should_wait(self) -> bool:
        """True if a measurement now should wait for its disturbance message."""
        return not self.fresh and not self.silent

    def time_out(self) -> None:
        """No message came within the wait: no more waiting until one arrives."""
        self.silent = True

    def stale_note(self) -> str:
        if self.last_wall is None:
            since = "none received yet"
        else:
            since = f"none for {time.monotonic() - self.last_wall:.3g} s"
        return (
            f"stale input: no '{TOPIC}' message for this step ({since}); the controller "
            "uses the last good measured disturbances"
        )

    def take(self) -> np.ndarray:
        """The values for this step (NaN: keep the last good one) and clear ``fresh``."""
        self.fresh = False
        return self.values.copy()

    def for_step(self, lockstep: bool, timeout_s: float) -> tuple[np.ndarray, str | None]:
        """(:meth:`take`, a stale-input note or None). No message for this step is stale
        in lockstep (``trigger: measurement``); with a timer, once none came for
        ``timeout_s`` of wall-clock time (the node's ``measurement_timeout_s``)."""
        stale = not self.fresh and (
            lockstep or self.last_wall is None or time.monotonic() - self.last_wall > timeout_s
        )
        return self.take(), self.stale_note() if stale else None

    def diagnostics(self, controller: object) -> dict[str, object]:
        """Key/values for /diagnostics: the values the controller uses (its last good
        ones), the names, and the count of messages received."""
        used = getattr(controller, "measured_disturbances", self.values)
        return {
            "measured_disturbance_names": ",".join(self.names),
            "measured_disturbances": np.asarray(used, float),
            "disturbance_messages": self.received,
        }


def feedforward_input(controller: object, model: ProcessModel) -> DisturbanceInput | None:
    """The :class:`DisturbanceInput` of ``controller`` if its settings name
    ``measured_disturbances``, else None (no subscription, no ``disturbances=``)."""
    names = tuple(getattr(getattr(controller, "settings", None), "measured_disturbances", ()))
    if not names:
        return None
    variables = [model.disturbances[model.index("disturbances", n)] for n in names]
    return DisturbanceInput(names, variables)
