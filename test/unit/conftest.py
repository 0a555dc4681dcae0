"""Fixtures of the in-process tests: an rclpy context of the test's own ROS domain, and
each shipped robot's model."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import rclpy
from rclpy.context import Context

from jointctl_ros.core.model import RobotModel
from test.support.models import ROBOTS


@pytest.fixture
def context(ros_domain: int) -> Iterator[Context]:
    """An initialised rclpy context in the test's domain, shut down after the test."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    try:
        yield ctx
    finally:
        rclpy.shutdown(context=ctx)


@pytest.fixture(params=sorted(ROBOTS))
def model(request: pytest.FixtureRequest) -> RobotModel:
    """The model of each shipped robot in turn (iiwa, panda)."""
    return ROBOTS[request.param]()
