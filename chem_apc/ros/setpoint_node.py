"""setpoint_node: the operator's targets, published latched.

Publishes the current targets (reliable, transient-local, depth 1) at start and whenever
``setpoints`` is set with ``ros2 param set``; a controller that restarts receives the
current targets at once. The topic is ``targets/operator`` (``topic: targets/operator``:
the operator's own source, which a controller with ``target_source: operator`` reads; the
names may be any of the controller's CVs and MVs) or ``setpoints`` (the shared topic of
earlier scenarios, the default). (A scenario's timed setpoint steps are played by
plant_sim_node's ``setpoint_schedule``, in step with the plant's time.)
"""

from __future__ import annotations

import numpy as np
from std_msgs.msg import Float64MultiArray

from chem_apc.config.setpoint import SETPOINT_SCHEMA
from chem_apc.ros import qos
from chem_apc.ros.managed import ManagedNode
from chem_apc.ros.messages import named_array
from chem_apc.ros.node_main import run_node
from chem_apc.ros.params import ParameterGuard, overrides_of


class SetpointNode(ManagedNode):
    """Latched setpoints, published on activate and on every change while active."""

    def __init__(self) -> None:
        super().__init__("setpoint_node")

    def configure_node(self) -> None:
        values = SETPOINT_SCHEMA.validate(overrides_of(self))
        self.guard = ParameterGuard(self, SETPOINT_SCHEMA, values, self._on_change)
        self.names = tuple(values["names"])
        self.current = np.array(values["setpoints"], float)
        self.pub = self.create_publisher(Float64MultiArray, values["topic"], qos.SETPOINTS)

    def on_activated(self) -> None:
        self._publish()

    def _publish(self) -> None:
        self.pub.publish(named_array(self.names, self.current))
        shown = ", ".join(f"{n}={v:g}" for n, v in zip(self.names, self.current))
        self.get_logger().info(f"setpoints {shown}")

    def _on_change(self, changes: dict) -> str | None:
        if "setpoints" in changes:
            self.current = np.array(changes["setpoints"], float)
            if self.active:
                self._publish()
        return None


def main(args: list[str] | None = None) -> int:
    return run_node(SetpointNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
