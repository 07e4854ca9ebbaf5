"""Managed (lifecycle) nodes: the base every chem_apc node is built on.

A :class:`ManagedNode` is an rclpy ``LifecycleNode`` with the services and the
``~/transition_event`` topic ``ros2 lifecycle`` uses. Its states mean:

* **unconfigured**: only the lifecycle and parameter services exist;
* **configure** loads and validates the node's parameters (the params file, ``-p``) and
  builds its model and controller: :meth:`ManagedNode.configure_node`, the subclass's
  whole set-up. A configure that fails (a bad YAML, a model that does not load) leaves the
  node unconfigured, with the reason logged at ERROR and kept in
  :attr:`ManagedNode.configure_failure`; every entity it made is released again;
* **inactive**: configured, publishing nothing a plant or controller acts on (a controller
  keeps tracking the MV readback so that activation is bumpless);
* **active**: the node works (the plant steps, a controller publishes moves);
* **cleanup** and **shutdown** release every publisher, subscription, timer, service,
  client and parameter that configure made (shutdown also ends the process, exit 0).

With the parameter ``autostart`` (default true, read-only) the node configures and
activates itself as soon as it is built, as nav2's lifecycle manager does with
``autostart``, so ``ros2 run`` stays one command and a bad YAML still ends it at start
with exit code 2 and one ``[FATAL]`` line (:func:`chem_apc.ros.node_main.run_node`). With
``autostart: false`` it waits unconfigured for an orchestrator (the scenario runner).
"""

from __future__ import annotations

import os
import traceback

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from chem_apc.errors import ConfigError
from chem_apc.ros.step_trace import StepTrace

AUTOSTART = "autostart"
"""The parameter every managed node declares itself (not part of any node's schema)."""
MANAGED_PARAMETERS = (AUTOSTART,)
TRACEBACK_ENV = "CHEM_APC_TRACEBACK"


class ManagedNode(LifecycleNode):
    """The lifecycle of a chem_apc node; subclasses implement :meth:`configure_node`.

    Attributes:
        active: whether the node is in the active state (subclasses gate their work on it).
        autostart: the ``autostart`` parameter's value.
        configure_failure: the exception of the last failed configure, else None.
        finished: set by a node whose work is done (the plant at its ``duration``), or by
            shutdown: the process then ends with :attr:`exit_code`.
    """

    def __init__(self, node_name: str) -> None:
        super().__init__(node_name)
        self.active = False
        self.finished = False
        self.exit_code = 0
        self.configure_failure: BaseException | None = None
        self.trace = StepTrace(node_name)  # lockstep step marks (CHEM_APC_STEP_TRACE)
        descriptor = ParameterDescriptor(
            description="configure and activate at start (false: wait for an orchestrator "
            "to drive the lifecycle transitions)",
            read_only=True,
        )
        self.autostart = bool(self.declare_parameter(AUTOSTART, True, descriptor).value)
        self._baseline: _Entities | None = None  # what the node held before configure

    # ------------------------------------------------------------------ for subclasses
    def configure_node(self) -> None:
        """Read and validate the parameters and build everything the node needs
        (publishers, subscriptions, timers, the controller). Raise
        :class:`~chem_apc.errors.ConfigError` naming the key for a bad value."""
        raise NotImplementedError

    def on_activated(self) -> None:
        """Called on activate, after :attr:`active` is set (bumpless start here)."""

    def on_deactivated(self) -> None:
        """Called on deactivate, after :attr:`active` is cleared."""

    def release(self) -> None:
        """Called before cleanup destroys the entities (close files, stop threads); also
        after a configure that failed part-way, so check what exists."""

    # ------------------------------------------------------------------ transitions
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._baseline = _Entities.of(self)
        try:
            self.configure_node()
        except (Exception, SystemExit) as exc:  # noqa: BLE001 - any set-up error: unconfigured
            self.configure_failure = exc
            self._release()
            if not self.autostart:  # autostart: run_node prints the one [FATAL] line
                if os.environ.get(TRACEBACK_ENV) == "1":
                    traceback.print_exception(exc)
                self.get_logger().error(
                    f"configure failed, still unconfigured: {startup_reason(exc)}; fix the "
                    "parameters and configure again"
                )
            return TransitionCallbackReturn.FAILURE
        self.configure_failure = None
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = True
        self.on_activated()
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self.on_deactivated()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        self.finished = True
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def _release(self) -> None:
        self.active = False
        if self._baseline is None:
            return
        try:
            self.release()
        finally:
            # everything made since configure began, including what was made while active
            _Entities.of(self).minus(self._baseline).destroy(self)
            self._baseline = None

    def destroy_node(self) -> None:
        """The subclass's :meth:`release` (threads, servers), then rclpy's destroy."""
        if self._baseline is not None:
            try:
                self.release()
            finally:
                self._baseline = None
        super().destroy_node()

    @property
    def state_label(self) -> str:
        """The current lifecycle state ('unconfigured', 'inactive', 'active', ...)."""
        return self._state_machine.current_state[1]


def startup_reason(exc: BaseException) -> str:
    """One line for an error raised while a node was built or configured."""
    if isinstance(exc, SystemExit):
        return f"code run at start-up exited with {exc.code!r}"
    if isinstance(exc, ConfigError):
        return f"configuration error: {exc}"
    return f"{type(exc).__name__}: {exc}"


class _Entities:
    """The entities and parameters a node holds (to release what configure made)."""

    def __init__(self, items: dict[str, list], parameters: set[str], callbacks: list) -> None:
        self.items, self.parameters, self.callbacks = items, parameters, callbacks

    @classmethod
    def of(cls, node: LifecycleNode) -> _Entities:
        items = {
            "publisher": list(node.publishers),
            "subscription": list(node.subscriptions),
            "timer": list(node.timers),
            "service": list(node.services),
            "client": list(node.clients),
        }
        return cls(
            items,
            set(node._parameters),  # noqa: SLF001 - rclpy keeps no public list
            list(node._on_set_parameters_callbacks),  # noqa: SLF001
        )

    def minus(self, before: _Entities) -> _Entities:
        items = {
            kind: [e for e in entities if not any(e is b for b in before.items[kind])]
            for kind, entities in self.items.items()
        }
        callbacks = [c for c in self.callbacks if c not in before.callbacks]
        return _Entities(items, self.parameters - before.parameters, callbacks)

    def destroy(self, node: LifecycleNode) -> None:
        for kind, entities in self.items.items():
            destroy = getattr(node, f"destroy_{kind}")
            for entity in entities:
                destroy(entity)
        for callback in self.callbacks:
            node.remove_on_set_parameters_callback(callback)
        for name in self.parameters:
            # undeclare_parameter refuses read-only ones; a cleanup releases them all, so
            # that the next configure declares them afresh from the params file
            node._parameters.pop(name, None)  # noqa: SLF001
            node._descriptors.pop(name, None)  # noqa: SLF001
