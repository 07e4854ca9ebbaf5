"""QoS profiles, named by what they carry."""

import copy

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

MEASUREMENTS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""Plant measurements: reliable, keep-last; a late joiner needs no old samples."""

MOVES = MEASUREMENTS
"""Manipulated-variable moves: reliable, keep-last."""

SETPOINTS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
"""Targets: reliable + transient-local depth 1, so a restarted controller gets the
current setpoint at once."""

PREDICTION = MEASUREMENTS
DIAGNOSTICS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=50,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
CLOCK = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""/clock: reliable publisher; rclpy's time source subscribes best-effort, which matches."""

RECORDING_DEPTH = 10000


def for_recording(profile: QoSProfile) -> QoSProfile:
    """``profile`` with a deep reader history: a recorder that falls behind for a moment
    (a loaded machine, a fast lockstep run) loses nothing from its reader cache."""
    deep = copy.copy(profile)
    deep.history = HistoryPolicy.KEEP_LAST
    deep.depth = RECORDING_DEPTH
    return deep
