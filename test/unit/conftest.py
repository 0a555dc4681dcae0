"""Fixtures of the in-process tests: an rclpy context of the test's own ROS domain."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import rclpy
from rclpy.context import Context


@pytest.fixture
def context(ros_domain: int) -> Iterator[Context]:
    """An initialised rclpy context in the test's domain, shut down after the test."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    try:
        yield ctx
    finally:
        rclpy.shutdown(context=ctx)
