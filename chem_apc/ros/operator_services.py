"""The operator's actions on a controller node as services (``std_srvs/SetBool``), one
implementation with the parameters: each service sets the parameter through the node's own
parameter service path (:class:`~chem_apc.ros.params.ParameterGuard` validates it), so a
service call and ``ros2 param set`` are accepted or refused alike, with the same reason.

* ``~/enable``: the controller on (true) or off (false): parameter ``enabled``;
* ``~/cv/<name>/in_objective``: a CV into (true) or out of (false) the objective:
  parameter ``cv_out_of_objective``;
* ``~/mv/<name>/in_service``: an MV in (true) or out of (false) service: parameter
  ``mv_out_of_service``.

One service per variable, created from the controller's CV names and the model's MV names
at configure; a name that is not a valid ROS name token gets no service (a WARN says so).
"""

from __future__ import annotations

import re
from collections.abc import Sequence

from rclpy.parameter import Parameter
from std_srvs.srv import SetBool

_TOKEN = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


class OperatorServices:
    """The services of one controller node (see the module docstring)."""

    def __init__(self, node, cv_names: Sequence[str], mv_names: Sequence[str]) -> None:
        self.node = node
        node.create_service(SetBool, "~/enable", self._enable)
        skipped = []
        kinds = (("cv", cv_names, "in_objective"), ("mv", mv_names, "in_service"))
        for kind, names, suffix in kinds:
            for name in names:
                if not _TOKEN.match(name):
                    skipped.append(name)
                    continue
                service = f"~/{kind}/{name}/{suffix}"
                node.create_service(SetBool, service, self._membership(name, kind))
        if skipped:
            node.get_logger().warn(
                f"no operator service for {skipped}: not valid ROS name tokens (use "
                "'cv_out_of_objective' / 'mv_out_of_service' through the parameters)"
            )

    def _enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        return self._set(response, "enabled", bool(request.data), "on" if request.data else "off")

    def _membership(self, name: str, kind: str):
        parameter = "cv_out_of_objective" if kind == "cv" else "mv_out_of_service"

        def handle(request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
            current = list(self.node.guard.values[parameter])
            out = [n for n in current if n != name] + ([] if request.data else [name])
            if kind == "cv":
                done = "in the objective" if request.data else "out of the objective"
            else:
                done = "in service" if request.data else "out of service"
            return self._set(response, parameter, out, f"{name} {done}")

        return handle

    def _set(self, response: SetBool.Response, name: str, value, done: str) -> SetBool.Response:
        kind = Parameter.Type.STRING_ARRAY if isinstance(value, list) else Parameter.Type.BOOL
        result = self.node.set_parameters([Parameter(name, kind, value)])[0]
        response.success = bool(result.successful)
        response.message = (
            f"{done} ('{name}' = {value})" if result.successful else f"refused: {result.reason}"
        )
        return response
