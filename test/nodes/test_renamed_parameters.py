"""Both nodes refuse a renamed parameter given at start, naming the new name (in process:
the refusal happens while the node declares its parameters, before any traffic)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter

from jointctl_ros.controller_node import JointSpaceController
from jointctl_ros.core.exceptions import ConfigError
from sim_bridge.node import SimBridge


@pytest.mark.parametrize("node_class", [JointSpaceController, SimBridge])
@pytest.mark.parametrize(
    ("old", "new", "value"),
    [
        ("locked_joint_names", "locked_joints", ["panda_finger_joint1"]),
        ("locked_joint_positions", "locked_positions", [0.02]),
    ],
)
def test_a_node_refuses_a_renamed_parameter_naming_the_new_one(
    ros_domain: int, node_class: Callable[..., Any], old: str, new: str, value: list[Any]
) -> None:
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain)
    try:
        overrides = [Parameter("urdf_path", value="panda"), Parameter(old, value=value)]
        with pytest.raises(ConfigError, match=rf"^{old}: was renamed {new} \(both nodes take"):
            node_class(context=context, parameter_overrides=overrides)
    finally:
        rclpy.shutdown(context=context)
