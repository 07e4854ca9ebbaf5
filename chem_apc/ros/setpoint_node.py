"""setpoint_node: the operator's targets, published latched on ``setpoints``.

Publishes the current setpoints (reliable, transient-local, depth 1) whenever they
change: at start, at the scheduled sim times of a scenario, and when ``setpoints`` is
set with ``ros2 param set``. A controller that restarts receives the current targets.
Future changes are never published ahead of their time.
"""

from __future__ import annotations

import math

import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64MultiArray

from chem_apc.config.schema import REQUIRED, ParamSpec, Schema
from chem_apc.ros import qos
from chem_apc.ros.messages import named_array
from chem_apc.ros.node_main import run_node
from chem_apc.ros.params import ParameterGuard, overrides_of


def _schedule_lengths(values) -> str | None:
    n = len(values["schedule.variables"])
    if len(values["schedule.times"]) != n or len(values["schedule.values"]) != n:
        return (
            "'schedule.variables', 'schedule.times' and 'schedule.values' must have the same length"
        )
    unknown = sorted(set(values["schedule.variables"]) - set(values["names"]))
    if unknown:
        return f"schedule names {unknown} are not in 'names' {list(values['names'])}"
    if len(values["setpoints"]) != len(values["names"]):
        return f"'setpoints' needs one value per name in {list(values['names'])}"
    if not all(math.isfinite(v) for v in values["setpoints"]):
        return "'setpoints' must be finite"
    return None


SETPOINT_SCHEMA = Schema(
    "setpoint_node",
    (
        ParamSpec(
            "names",
            "string_array",
            REQUIRED,
            "controlled variables, in message order",
            read_only=True,
        ),
        ParamSpec("setpoints", "double_array", REQUIRED, "current targets (settable at run time)"),
        ParamSpec(
            "time_unit_s",
            "double",
            60.0,
            "seconds per schedule time unit",
            "s",
            lower=1e-9,
            read_only=True,
        ),
        ParamSpec(
            "schedule.variables",
            "string_array",
            (),
            "variable of each scheduled change",
            read_only=True,
        ),
        ParamSpec(
            "schedule.times",
            "double_array",
            (),
            "time of each change",
            "schedule unit",
            lower=0.0,
            read_only=True,
        ),
        ParamSpec(
            "schedule.values", "double_array", (), "new value of each change", read_only=True
        ),
    ),
    (_schedule_lengths,),
)


class SetpointNode(Node):
    def __init__(self) -> None:
        super().__init__("setpoint_node")
        values = SETPOINT_SCHEMA.validate(overrides_of(self))
        self.guard = ParameterGuard(self, SETPOINT_SCHEMA, values, self._on_change)
        self.names = tuple(values["names"])
        self.current = np.array(values["setpoints"], float)
        self.events = sorted(
            zip(values["schedule.times"], values["schedule.variables"], values["schedule.values"])
        )
        self.time_unit_s = values["time_unit_s"]
        self.pub = self.create_publisher(Float64MultiArray, "setpoints", qos.SETPOINTS)
        self.create_subscription(ClockMsg, "/clock", self._on_clock, qos.CLOCK)
        self._publish()

    def _publish(self) -> None:
        self.pub.publish(named_array(self.names, self.current))
        shown = ", ".join(f"{n}={v:g}" for n, v in zip(self.names, self.current))
        self.get_logger().info(f"setpoints {shown}")

    def _on_change(self, changes: dict) -> str | None:
        if "setpoints" in changes:
            self.current = np.array(changes["setpoints"], float)
            self._publish()
        return None

    def _show_in_parameter(self) -> None:
        """Keep the 'setpoints' parameter equal to what is published (no second publish)."""
        values = [float(v) for v in self.current]
        self.guard.values["setpoints"] = tuple(values)
        hook, self.guard.hook = self.guard.hook, None
        try:
            self.set_parameters([Parameter("setpoints", Parameter.Type.DOUBLE_ARRAY, values)])
        finally:
            self.guard.hook = hook

    def _on_clock(self, msg: ClockMsg) -> None:
        t = (msg.clock.sec + msg.clock.nanosec * 1e-9) / self.time_unit_s
        changed = False
        while self.events and self.events[0][0] <= t + 1e-9:
            _, name, value = self.events.pop(0)
            self.current[self.names.index(name)] = value
            changed = True
        if changed:
            self._publish()
            self._show_in_parameter()


def main(args: list[str] | None = None) -> int:
    return run_node(SetpointNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
