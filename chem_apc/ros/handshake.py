"""The RTO's lockstep handshake, shared by the layers that feed an RTO its measurement.

A lockstep hierarchy is deterministic only if the RTO has answered a step before the
controller below it solves that step. The layer that owns the step (plant_sim_node for
RTO -> MPC -> plant, pid_node for RTO -> MPC -> PID -> plant) therefore publishes the
measurement on the RTO's own input topic first, waits for rto_node's acknowledgement of it
(``ack_topic``, published after its targets, so reliable in-order delivery gives the
controller the targets before the measurement), and only then publishes the step to the
controller. The wait is bounded by wall-clock time: on a timeout the layer goes on without
the RTO and counts it (a late acknowledgement after a timeout may release the following
step early; the timeout has already been reported, so the run is known not to be exact).

A dead RTO never slows the loop: the handshake watches the graph (the RTO's reader of the
measurement topic and its writer of the acknowledgement, by matched counts). While either
is gone a step is not held at all (counted as ``rto_absent_steps``), a step already
waiting is released at once, and ``on_presence(False)`` is called once (the owner warns);
when both are back ``on_presence(True)`` is called and the steps wait again. A process
killed without a clean exit is noticed when DDS drops its participant (Fast DDS: its lease
duration, 20 s by default); a clean exit at once.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from std_msgs.msg import Float64MultiArray

from chem_apc.ros import qos


class RTOHandshake:
    """Publish a step's measurement to the RTO and wait (bounded) for its acknowledgement.

    Args:
        node: the node that owns the publisher, the subscription and the timer's caller.
        measurement_topic: the RTO's input (rto_node ``measurement_topic``).
        ack_topic: the RTO's acknowledgement (rto_node ``ack_topic``).
        on_released: called with the waiting step's payload and whether the RTO answered
            (False: timed out or the RTO gone), once per sent step.
        on_presence: called with False when the RTO's endpoints go away and with True when
            they are back (each change once; the first call when the first step finds it
            absent).
    """

    def __init__(
        self,
        node: Any,
        measurement_topic: str,
        ack_topic: str,
        on_released: Callable[[Any, bool], None],
        on_presence: Callable[[bool], None] | None = None,
    ) -> None:
        self.pub = node.create_publisher(Float64MultiArray, measurement_topic, qos.MEASUREMENTS)
        self.sub = node.create_subscription(Float64MultiArray, ack_topic, self._on_ack, qos.MOVES)
        self.on_released = on_released
        self.on_presence = on_presence
        self.present = True
        self.absent_steps = 0
        self.pending: tuple[Any, float] | None = None
        self.sent = 0
        self.acknowledged = 0
        self.timeouts = 0
        self.stray_acks = 0

    @property
    def waiting(self) -> bool:
        return self.pending is not None

    def connected(self) -> bool:
        """The RTO reads the measurement topic and publishes the acknowledgement."""
        return self.pub.get_subscription_count() >= 1 and self.sub.get_publisher_count() >= 1

    def _watch(self) -> bool:
        """Whether the RTO is there now; ``on_presence`` on a change."""
        now = self.connected()
        if now != self.present:
            self.present = now
            if self.on_presence is not None:
                self.on_presence(now)
        return now

    def send(self, msg: Float64MultiArray, payload: Any, wait: bool = True) -> None:
        """Publish ``msg`` to the RTO; with ``wait``, hold ``payload`` until its answer,
        else release it at once (free running: the RTO gets its copy, nobody waits).
        With the RTO gone, nobody waits either (counted in ``rto_absent_steps``)."""
        self.pub.publish(msg)
        self.sent += 1
        if wait and self._watch():
            self.pending = (payload, time.monotonic())
        else:
            if wait:
                self.absent_steps += 1
            self.on_released(payload, not wait)

    def poll(self, timeout_s: float, on_timeout: Callable[[], None] | None = None) -> bool:
        """Release a step that has waited longer than ``timeout_s`` (wall clock), calling
        ``on_timeout`` first (to note it in the step's diagnostics); True if it timed out.
        A step waiting for an RTO that has gone meanwhile is released at once."""
        if self.pending is None:
            return False
        if not self._watch():
            self.absent_steps += 1
            self._release(answered=False)
            return False
        if time.monotonic() - self.pending[1] <= timeout_s:
            return False
        self.timeouts += 1
        if on_timeout is not None:
            on_timeout()
        self._release(answered=False)
        return True

    def _on_ack(self, _msg: Float64MultiArray) -> None:
        if self.pending is None:
            self.stray_acks += 1  # late (after a timeout) or not ours: nothing waits
            return
        self.acknowledged += 1
        self._release(answered=True)

    def _release(self, answered: bool) -> None:
        payload, _ = self.pending
        self.pending = None
        self.on_released(payload, answered)

    def diagnostics(self) -> dict[str, int]:
        """Counters for /diagnostics."""
        return {
            "rto_sent": self.sent,
            "rto_acknowledged": self.acknowledged,
            "rto_ack_timeouts": self.timeouts,
            "rto_stray_acks": self.stray_acks,
            "rto_absent_steps": self.absent_steps,
            "rto_present": int(self.present),
        }
