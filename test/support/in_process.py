"""The controller node built in the test's own process, for the in-process node tests."""

from __future__ import annotations

from rclpy.context import Context
from rclpy.parameter import Parameter

from jointctl_ros.controller_node import JointSpaceController
from test.support.names import JOINTS, URDF


def controller_node(context: Context) -> JointSpaceController:
    """The node on the iiwa in this process, never stale (its states come from the test)."""
    return JointSpaceController(
        context=context,
        parameter_overrides=[
            Parameter("urdf_path", value=URDF),
            Parameter("joints", value=list(JOINTS)),
            Parameter("state_timeout", value=3600.0),
        ],
    )
