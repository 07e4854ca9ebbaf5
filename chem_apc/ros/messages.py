"""Conversion between numpy arrays and the package's standard messages.

Named arrays are ``std_msgs/Float64MultiArray`` whose ``layout.dim[0].label`` holds the
variable names joined by commas and ``size`` their count, so every message says what it
carries; a receiver checks the names against its configuration.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from chem_apc.errors import MessageError


def named_array(names: Sequence[str], values: Sequence[float]) -> Float64MultiArray:
    """A 1-D named array message."""
    msg = Float64MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(label=",".join(names), size=len(names), stride=len(names))
    ]
    msg.data = [float(v) for v in values]
    return msg


def matrix_array(
    matrix: np.ndarray, column_names: Sequence[str], row_label: str = "steps"
) -> Float64MultiArray:
    """A 2-D array message (rows x named columns), row-major."""
    matrix = np.atleast_2d(np.asarray(matrix, float))
    rows, cols = matrix.shape
    msg = Float64MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(label=row_label, size=rows, stride=rows * cols),
        MultiArrayDimension(label=",".join(column_names), size=cols, stride=cols),
    ]
    msg.data = [float(v) for v in matrix.ravel()]
    return msg


def names_of(msg: Float64MultiArray) -> tuple[str, ...]:
    """The variable names a named array message carries (empty if it has no layout)."""
    if not msg.layout.dim:
        return ()
    label = msg.layout.dim[-1].label
    return tuple(n.strip() for n in label.split(",")) if label else ()


def parse_named_array(msg: Float64MultiArray, expected: Sequence[str], topic: str) -> np.ndarray:
    """The values of ``msg`` in the order of ``expected``.

    Raises:
        MessageError: if the names differ from ``expected`` or sizes are inconsistent.
    """
    names = names_of(msg)
    if len(msg.layout.dim) != 1:
        raise MessageError(f"{topic}: expected a 1-D named array, got {len(msg.layout.dim)} dims")
    if msg.layout.dim[0].size != len(names) or len(msg.data) != len(names):
        raise MessageError(
            f"{topic}: layout says {msg.layout.dim[0].size} values named "
            f"{list(names)} but the message has {len(msg.data)}"
        )
    if set(names) != set(expected) or len(names) != len(expected):
        raise MessageError(
            f"{topic}: message carries {list(names)}, this node is configured for {list(expected)}"
        )
    values = dict(zip(names, msg.data))
    return np.array([values[n] for n in expected], float)


def parse_named_subset(
    msg: Float64MultiArray, allowed: Sequence[str], topic: str
) -> dict[str, float]:
    """``name -> value`` of a named array that may carry any subset of ``allowed``.

    Raises:
        MessageError: for an inconsistent layout, a repeated name or a name not in
            ``allowed``.
    """
    names = names_of(msg)
    if len(msg.layout.dim) != 1:
        raise MessageError(f"{topic}: expected a 1-D named array, got {len(msg.layout.dim)} dims")
    if msg.layout.dim[0].size != len(names) or len(msg.data) != len(names):
        raise MessageError(
            f"{topic}: layout says {msg.layout.dim[0].size} values named "
            f"{list(names)} but the message has {len(msg.data)}"
        )
    unknown = [n for n in names if n not in allowed]
    if unknown or len(set(names)) != len(names):
        raise MessageError(
            f"{topic}: message carries {list(names)}; this node takes any of {list(allowed)}, "
            "each at most once"
        )
    return {n: float(v) for n, v in zip(names, msg.data)}


def diagnostic_status(
    name: str, level: int, message: str, hardware_id: str, values: Mapping[str, object]
) -> DiagnosticStatus:
    """One DiagnosticStatus; values are rendered with ``str`` (floats with 6 significant)."""

    def fmt(v: object) -> str:
        if isinstance(v, float):
            return f"{v:.6g}"
        if isinstance(v, np.ndarray):
            return ",".join(f"{x:.6g}" for x in v.ravel())
        return str(v)

    return DiagnosticStatus(
        level=bytes([int(level)]),
        name=name,
        message=message,
        hardware_id=hardware_id,
        values=[KeyValue(key=k, value=fmt(v)) for k, v in values.items()],
    )


def diagnostic_array(stamp: Time, statuses: Sequence[DiagnosticStatus]) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    msg.status = list(statuses)
    return msg


class NoteBook:
    """The notes of one diagnostics message, repeats counted, length bounded.

    A flood of bad messages between two diagnostics messages gives one line per distinct
    note with its count (``text (x1200)``), at most ``max_notes`` distinct notes (the rest
    counted as ``... and N more``), each cut at ``max_chars`` characters.
    """

    def __init__(self, max_notes: int = 8, max_chars: int = 400) -> None:
        self.max_notes = max_notes
        self.max_chars = max_chars
        self._counts: dict[str, int] = {}
        self._dropped = 0

    def add(self, text: str) -> None:
        if len(text) > self.max_chars:
            text = text[: self.max_chars - 3] + "..."
        if text in self._counts:
            self._counts[text] += 1
        elif len(self._counts) < self.max_notes:
            self._counts[text] = 1
        else:
            self._dropped += 1

    def __bool__(self) -> bool:
        return bool(self._counts)

    def lines(self) -> list[str]:
        out = [t if n == 1 else f"{t} (x{n})" for t, n in self._counts.items()]
        if self._dropped:
            out.append(f"... and {self._dropped} more notes")
        return out

    def clear(self) -> None:
        self._counts.clear()
        self._dropped = 0
