"""Shared test fixtures: an isolated ROS domain per test, loopback-only DDS."""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterator

import pytest

# DDS must never leave this machine, in any process the tests start.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)

_counter = itertools.count()


def _worker_index() -> int:
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    return int(worker[2:]) if worker.startswith("gw") and worker[2:].isdigit() else 0


@pytest.fixture
def ros_domain() -> Iterator[int]:
    """A ROS_DOMAIN_ID no other test running at the same time uses.

    Each xdist worker owns a block of 40 ids (1-40, 41-80, ...); inside it ids rotate per
    test, and a test's processes are gone before its id comes round again.
    """
    block = 40
    worker = _worker_index()
    domain = 1 + (worker * block + next(_counter) % block) % 200
    previous = os.environ.get("ROS_DOMAIN_ID")
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    try:
        yield domain
    finally:
        if previous is None:
            os.environ.pop("ROS_DOMAIN_ID", None)
        else:
            os.environ["ROS_DOMAIN_ID"] = previous
