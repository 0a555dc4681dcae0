"""The test's own rclpy node: its own context and domain, spun in a background thread.

Tests wait on conditions with :meth:`RosClient.wait_for` (a timeout fails the test),
never on sleeps.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from jointctl_ros.ros.background_node import BackgroundNode


class RosClient(BackgroundNode):
    """A test's node in its own context and domain; a timeout fails the test."""

    timeout_error = AssertionError

    def __init__(self, domain: int, name: str = "test_client") -> None:
        super().__init__(domain, name)


@contextmanager
def ros_client(domain: int, name: str = "test_client") -> Iterator[RosClient]:
    client = RosClient(domain, name)
    try:
        yield client
    finally:
        client.close()
