"""Record, read, compare and report rosbag2 bags with rosbags (no ROS needed)."""

from chem_apc.bags.reader import (
    BagData,
    BagError,
    DiagnosticRecord,
    NamedSeries,
    Prediction,
    TopicSummary,
    read_bag,
    topics,
)
from chem_apc.bags.writer import (
    BagWriter,
    array2d_msg,
    clock_msg,
    diagnostic_array_msg,
    named_array_msg,
)

__all__ = [
    "BagData",
    "BagError",
    "BagWriter",
    "DiagnosticRecord",
    "NamedSeries",
    "Prediction",
    "TopicSummary",
    "array2d_msg",
    "clock_msg",
    "diagnostic_array_msg",
    "named_array_msg",
    "read_bag",
    "topics",
]
