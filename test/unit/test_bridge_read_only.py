"""The bridge node refuses a parameter change while running, as its declarations say."""

from __future__ import annotations

import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter

from sim_bridge.config import PARAMETERS, READ_ONLY
from test.support.in_process import bridge_node


def test_every_bridge_parameter_is_read_only_while_running(ros_domain: int) -> None:
    assert set(READ_ONLY) == {name for name, spec in PARAMETERS.items() if not spec.runtime}
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain)
    try:
        node = bridge_node(context)
        try:
            [result] = node.set_parameters([Parameter("time_step", value=0.002)])
            assert not result.successful and "read-only" in result.reason, result
            assert node.get_parameter("time_step").value == 0.001
            described = node.describe_parameters(list(PARAMETERS))
            assert all(d.read_only for d in described), [d.name for d in described]
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
