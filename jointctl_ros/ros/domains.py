"""ROS domain ids claimed with lock files, so concurrent runs on one machine never share
a domain (tests on xdist workers, several pytest sessions, experiment runs)."""

# A claim is an exclusive ``flock`` on ``<lock dir>/<domain>.lock``; the kernel drops it
# when the holder dies, so a crashed run leaves nothing claimed. The lock folder is shared
# by every run on the machine on purpose (``JOINTCTL_DOMAIN_LOCKS`` moves it). No rclpy
# import: the id is only handed to ``ros_env`` or ``rclpy.init``.

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

#: the largest id Fast DDS accepts with the default port mapping
MAX_DOMAIN = 232
#: 0 is left to the user's own nodes
TEST_DOMAINS = range(1, 201)
#: experiment runs take ids the tests never use
EXPERIMENT_DOMAINS = range(201, MAX_DOMAIN + 1)
#: a bringup run the user did not give a domain: any non-zero id (the lock keeps it
#: apart from tests and experiments running at the same time)
RUN_DOMAINS = range(1, MAX_DOMAIN + 1)

_held: list[IO[str]] = []


def lock_dir() -> Path:
    return Path(os.environ.get("JOINTCTL_DOMAIN_LOCKS", "/tmp/jointctl-domain-locks"))


def try_lock(domain: int) -> IO[str] | None:
    """The open, exclusively locked lock file of ``domain``; None if someone holds it."""
    folder = lock_dir()
    folder.mkdir(parents=True, exist_ok=True)
    handle = open(folder / f"{domain}.lock", "w")  # noqa: SIM115 - held by the claimer
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        return None
    return handle


def first_free(domains: range, start: int = 0) -> tuple[int, IO[str]]:
    """The first domain of ``domains`` free from offset ``start`` on (wrapping), and its lock."""
    for k in range(len(domains)):
        domain = domains[(start + k) % len(domains)]
        handle = try_lock(domain)
        if handle is not None:
            return domain, handle
    raise RuntimeError(f"every ROS domain id {domains[0]}-{domains[-1]} is in use")


@contextmanager
def claimed_domain(domains: range = TEST_DOMAINS, start: int = 0) -> Iterator[int]:
    """Hold a free domain id for the ``with`` block."""
    domain, handle = first_free(domains, start)
    try:
        yield domain
    finally:
        fcntl.flock(handle, fcntl.LOCK_UN)
        handle.close()


def process_domain(domains: range = EXPERIMENT_DOMAINS) -> int:
    """A free domain id held until this process exits (starting the search at the pid,
    so concurrent runs rarely probe the same ids)."""
    domain, handle = first_free(domains, os.getpid())
    _held.append(handle)
    return domain
