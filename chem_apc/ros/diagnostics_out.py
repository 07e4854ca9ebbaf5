"""A node's diagnostics: every step on its own status topic, on /diagnostics at a bounded rate.

The ROS convention (diagnostic_updater) is a status on ``/diagnostics`` about once a second,
at once when something changes, not one per control step from every node. A lockstep run
has no wall-clock second that means anything, so the rate is counted in the node's own
steps (a lockstep bag stays the same on every machine): a status goes to ``/diagnostics``
when its level or its message differs from the last one sent there, or when
``diagnostics_period_steps`` steps have passed since (and so the first one).

Every status, the same ``DiagnosticArray``, goes to the node's ``~/status`` topic
(``/cstr/mpc_node/status``): every step's figures the reports, the regression replays and
the run's verdict read (status, targets, solve time), recorded in the bag. Readers that
want every step subscribe there; ``chem_apc.bags.reader`` reads a node that has a status
topic from it alone (its /diagnostics copies are a subset).
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node

from chem_apc.config.diagnostics import STATUS_SUFFIX
from chem_apc.ros import qos
from chem_apc.ros.messages import diagnostic_array

STATUS_TOPIC = "~" + STATUS_SUFFIX


class DiagnosticsOut:
    """The two publishers of one node's step statuses (see the module docstring).

    Args:
        node: the node (the publishers are its own).
        period_steps: a callable giving ``diagnostics_period_steps`` now (tunable).
    """

    def __init__(self, node: Node, period_steps) -> None:
        self.status_pub = node.create_publisher(DiagnosticArray, STATUS_TOPIC, qos.MEASUREMENTS)
        self.diagnostics_pub = node.create_publisher(
            DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS
        )
        self._period_steps = period_steps
        self._last: tuple[bytes, str] | None = None  # (level, message) last on /diagnostics
        self._since = 0

    def publish(self, stamp, status: DiagnosticStatus, step: bool = True) -> None:
        """``status`` on the status topic and, when due, on /diagnostics. A status that is
        not one of the node's steps (``step`` False: a watchdog's) goes to /diagnostics at
        once and does not count as a step."""
        msg = diagnostic_array(stamp, [status])
        self.status_pub.publish(msg)
        if step:
            self._since += 1
        key = (bytes(status.level), status.message)
        if not step or key != self._last or self._since >= int(self._period_steps()):
            self.diagnostics_pub.publish(msg)
            self._last, self._since = key, 0

    @property
    def publishers(self) -> list:
        return [self.status_pub, self.diagnostics_pub]
