"""step_test_node: the plant step test (designed GBN/PRBS moves) of one unit.

A thin :class:`~chem_apc.ros.controller_node.ControllerNode`, like mpc_node: it builds the
``step_test`` controller of the registry (:mod:`chem_apc.identification.step_test`) and
leaves the rest -- topics (``measurements``, ``mv_applied`` in, ``mv`` and
``/diagnostics`` out), holds on NaN, stale or misnamed data, ``enabled``, the safety filter
(MV bounds and rate limits), modes (an MV out of service is held, not tested) and the
parameter guard -- to the base. It runs unchanged against plant_sim_node or a plant
gateway on the same topics. Its ``/diagnostics`` carry ``test_sample``,
``test_samples``, ``test_complete``, ``backed_off`` (the MVs backed off now) and
``backoffs`` (how many back-offs so far); a back-off is a WARN naming the CV, its value
and the limit.
"""

from __future__ import annotations

from typing import Any

from chem_apc.control.registry import create_controller
from chem_apc.errors import ConfigError
from chem_apc.identification.step_test import resolve_step_test, step_test_schema
from chem_apc.ros.controller_node import ControllerNode, ControllerSetup
from chem_apc.ros.node_main import run_node
from chem_apc.sim.config import model_from_config


class StepTestNode(ControllerNode):
    """See the module docstring."""

    diagnostic_name = "step_test"

    def __init__(self) -> None:
        super().__init__("step_test_node")

    def configured(self) -> None:
        s = self.controller.settings
        self.get_logger().info(
            f"step test of '{self.model.name}' ready: MVs {list(s.test_mvs)} +- "
            f"{s.amplitudes.tolist()}, {s.signal}, mean switching time {s.switching_time:g} "
            f"{self.model.time_unit}, {self.controller.samples} samples, back-off within "
            f"{100 * s.cv_margin:g} % of a CV's range of its limits"
        )

    def configure(self, given: dict[str, Any]) -> ControllerSetup:
        schema = step_test_schema()
        values = schema.validate(given)
        model = model_from_config(values)
        settings = resolve_step_test(model, values)
        controller = create_controller("step_test", model, settings)
        dt = settings.sample_time
        lo, hi = model.bounds("inputs")
        rate = [v.rate_limit * dt for v in model.inputs]
        setpoints = [v.nominal for v in model.outputs]
        return ControllerSetup(model, controller, schema, values, dt, setpoints, lo, hi, rate)

    def apply_changes(self, changes: dict[str, Any], values: dict[str, Any]) -> str | None:
        try:
            self.controller.update_settings(resolve_step_test(self.model, values))
        except ConfigError as exc:
            return str(exc)
        return None


def main(args: list[str] | None = None) -> int:
    return run_node(StepTestNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
