"""Shared test fixtures: an isolated ROS domain per test, loopback-only DDS."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from test.support.ros_harness import claim_domain

# DDS must never leave this machine, in any process the tests start.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)


@pytest.fixture
def ros_domain() -> Iterator[int]:
    """A ROS_DOMAIN_ID no other test running at the same time uses (also set in os.environ)."""
    previous = os.environ.get("ROS_DOMAIN_ID")
    with claim_domain() as domain:
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        try:
            yield domain
        finally:
            if previous is None:
                os.environ.pop("ROS_DOMAIN_ID", None)
            else:
                os.environ["ROS_DOMAIN_ID"] = previous
