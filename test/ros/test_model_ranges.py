"""Model constants are refused outside their declared ranges at ``ros2 param set`` too
(issue 22, point 5): rto_node's ``model_parameters.*`` are tunable, so the range each
model declares is checked on every change (a zero rate constant and a negative product
price are refused with their ranges; a by-product's value may be negative, a disposal
cost, and is accepted); so are disturbance values outside their variables' limits. The
start-up side is in test_startup_errors.py."""

from __future__ import annotations

import pytest
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters
from rosharness import write_yaml
from test_mpc_node import set_param

pytestmark = pytest.mark.ros

RTO = """/cstr/rto_node:
  ros__parameters:
    model: cstr_rto
    target_names: [T, F]
    trigger: period
    period_steps: 1000
"""


def _get(probe, name: str) -> float:
    client = probe.node.create_client(GetParameters, "/cstr/rto_node/get_parameters")
    assert client.wait_for_service(timeout_sec=30.0)
    value = probe.call(client.call_async(GetParameters.Request(names=[name]))).values[0]
    probe.node.destroy_client(client)
    assert value.type == ParameterType.PARAMETER_DOUBLE
    return value.double_value


def test_rto_refuses_constants_and_prices_outside_their_declared_ranges(tmp_path, launch, probe):
    rto = launch("rto_node", write_yaml(tmp_path / "rto.yaml", RTO))
    refused = [
        ("model_parameters.A1", 0.0, "'model_parameters.A1' must be > 0 1/h"),
        ("model_parameters.V", -1.0, "'model_parameters.V' must be > 0 m3"),
        ("model_parameters.product_price", -150.0, "'model_parameters.product_price' must be > 0"),
        ("model_parameters.feed_price", -1.0, "'model_parameters.feed_price' must be >= 0"),
        ("model_parameters.min_conversion", 1.5, "min_conversion out of range Min: 0.0, Max: 1.0"),
    ]
    for name, bad, reason in refused:
        before = _get(probe, name)
        result = set_param(probe, "/cstr/rto_node", name, bad)
        assert not result.successful and reason in result.reason, (name, result.reason)
        assert _get(probe, name) == before
    for bad in ([1.0e300, 298.0], [-5.0, 298.0]):  # C_A_in [kg/m3], T_feed [K]
        result = set_param(probe, "/cstr/rto_node", "disturbances", bad)
        assert not result.successful, result.reason
        assert "'disturbances' must lie within each disturbance's physical limits" in (
            result.reason
        )
    disposal = set_param(probe, "/cstr/rto_node", "model_parameters.byproduct_price", -10.0)
    assert disposal.successful, disposal.reason  # declared of either sign
    assert _get(probe, "model_parameters.byproduct_price") == -10.0
    assert rto.proc.poll() is None, rto.output()
