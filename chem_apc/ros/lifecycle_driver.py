"""The scenario runner's lifecycle manager: drives its managed nodes' transitions over
their ``~/change_state`` services, as ``ros2 lifecycle set`` and nav2's lifecycle manager
do (:mod:`chem_apc.ros.managed`).

The runner starts every node with ``autostart: false``; the driver then configures them
in start order (targets, controllers, the regulatory layer, the plant) and activates them
in the same order, the plant last and only once the recorder reads every topic of every
node, so the bag holds the run from its first step without any subscriber counting.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState

SERVICE_TIMEOUT_S = 60.0
"""How long a started node may take to offer its lifecycle services [s, wall clock]."""
TRANSITION_TIMEOUT_S = 120.0
"""How long one transition may take (a configure builds the controller) [s]."""
POLL_S = 0.02


class LifecycleDriver:
    """A client node ``/scenario_runner`` spun in a thread of its own.

    Args:
        alive: ``alive(fqn)`` says whether the node's process still runs (a wait for a
            node that died ends at once).
    """

    def __init__(self, alive: Callable[[str], bool]) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.owns_context = not rclpy.ok()
        if self.owns_context:  # no recorder (storage none): the runner's own context
            rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("scenario_runner")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, name="lifecycle", daemon=True)
        self.thread.start()
        self.alive = alive
        self._clients: dict[str, object] = {}

    def _client(self, fqn: str):
        """The node's ``change_state`` client (one per node)."""
        if fqn not in self._clients:
            self._clients[fqn] = self.node.create_client(ChangeState, f"{fqn}/change_state")
        return self._clients[fqn]

    def wait_for_node(self, fqn: str, stop: threading.Event) -> str | None:
        """Wait until ``fqn`` offers its lifecycle services; None, or why not (a phrase
        that follows the node's name, or "stopped")."""
        deadline = time.monotonic() + SERVICE_TIMEOUT_S
        client = self._client(fqn)
        while not client.service_is_ready():
            if not self.alive(fqn):
                return "exited before offering its lifecycle services"
            if stop.is_set():
                return "stopped"
            if time.monotonic() > deadline:
                return f"offered no lifecycle services within {SERVICE_TIMEOUT_S:g} s"
            time.sleep(POLL_S)
        return None

    def transition(self, fqn: str, label: str, stop: threading.Event) -> str | None:
        """Ask ``fqn`` for the transition ``label`` ('configure', 'activate', ...);
        None if it succeeded, else why not (as :meth:`wait_for_node`)."""
        request = ChangeState.Request()
        request.transition = Transition(id=_TRANSITION_IDS[label], label=label)
        future = self._client(fqn).call_async(request)
        deadline = time.monotonic() + TRANSITION_TIMEOUT_S
        while not future.done():
            if not self.alive(fqn):
                return f"exited during its {label} transition"
            if stop.is_set():
                return "stopped"
            if time.monotonic() > deadline:
                return f"did not answer its {label} request within {TRANSITION_TIMEOUT_S:g} s"
            time.sleep(POLL_S)
        if future.result() is None or not future.result().success:
            return f"{label} failed"
        return None

    def close(self) -> None:
        import rclpy

        self.executor.shutdown(timeout_sec=5.0)
        self.thread.join(timeout=10.0)
        self.node.destroy_node()
        if self.owns_context:
            rclpy.try_shutdown()


_TRANSITION_IDS = {
    "configure": Transition.TRANSITION_CONFIGURE,
    "activate": Transition.TRANSITION_ACTIVATE,
    "deactivate": Transition.TRANSITION_DEACTIVATE,
    "cleanup": Transition.TRANSITION_CLEANUP,
}
