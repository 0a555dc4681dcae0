"""The tests' domain claim: one ROS_DOMAIN_ID per test, never shared with another test
running at the same time (same or another xdist worker, or another pytest session)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

from jointctl_ros.ros.domains import TEST_DOMAINS, claimed_domain

#: ids each xdist worker starts its search from apart, so workers rarely probe a held id
_WORKER_STRIDE = 50
_next = 0


def _worker_index() -> int:
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    return int(worker[2:]) if worker.startswith("gw") and worker[2:].isdigit() else 0


@contextmanager
def claim_domain() -> Iterator[int]:
    """Hold a free test domain id for the ``with`` block.

    Each claim starts searching after the last id this process held, so a DDS participant
    of a test that just ended is not met by the next test in the same domain.
    """
    global _next
    offset = _worker_index() * _WORKER_STRIDE
    with claimed_domain(TEST_DOMAINS, offset + _next) as domain:
        _next = (domain - TEST_DOMAINS[0] + 1 - offset) % len(TEST_DOMAINS)
        yield domain
