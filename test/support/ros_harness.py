"""Test harness for topic-level tests: managed child processes and an rclpy client.

Every process a test starts is in its own process group and is stopped (SIGINT, then
SIGKILL) when the ``with`` block ends, also when the test fails (see
jointctl_ros.tools.processes). The client spins its own executor in a thread; tests wait on
conditions with timeouts, never on sleeps.
"""

from __future__ import annotations

import fcntl
import itertools
import os
import sys
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TypeVar

from jointctl_ros.paths import SOURCE_ROOT as REPO
from jointctl_ros.ros.background_node import BackgroundNode
from jointctl_ros.tools.processes import NodeProcess, ros_env

T = TypeVar("T")


def child_env(domain: int, **extra: str) -> dict[str, str]:
    return ros_env(domain, **extra)


# Participant ids handed to processes a test will SIGKILL (Fast DDS allows 0-119 with the
# default port mapping; automatic ids are the lowest free ones, so these stay clear).
_VICTIM_IDS = itertools.cycle(range(100, 120))
_PROFILE_DIR = Path(tempfile.gettempdir()) / "jointctl-fastdds-profiles"


#: how long a publish to a subscriber that was just SIGKILLed can block in Fast DDS's
#: shared-memory transport: 1.00 s in 3 of 21 kills measured here, which the publishing
#: process spends doing nothing else (docs/reliability.md). Bounds on a reaction to a kill
#: that is timed on the wall clock of the process that kept publishing must allow it.
SHM_PUBLISH_BLOCK = 1.05


def crash_victim_env() -> dict[str, str]:
    """Environment for a node the test will SIGKILL: a reserved DDS participant id.

    A killed Fast DDS participant leaves its shared-memory port behind. A successor that
    picks the same (lowest free) participant id recreates that port, while the processes
    that were writing to it keep a handle to the removed segment, so the successor never
    hears from them (eProsima/Fast-DDS#5469). The test is about this package's recovery,
    not that bug, so the victim gets an id no automatic choice takes and its successor a
    clean port. ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` keeps shared memory on, so it
    cannot simply be switched off.
    """
    pid = next(_VICTIM_IDS)
    _PROFILE_DIR.mkdir(exist_ok=True)
    path = _PROFILE_DIR / f"participant_{pid}.xml"
    if not path.exists():
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(
            '<?xml version="1.0" encoding="UTF-8" ?>\n'
            '<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">\n'
            '  <participant profile_name="crash_victim" is_default_profile="true">\n'
            f"    <rtps><participantID>{pid}</participantID></rtps>\n"
            "  </participant>\n"
            "</profiles>\n"
        )
        tmp.replace(path)  # atomic: parallel workers never read half a file
    return {"FASTRTPS_DEFAULT_PROFILES_FILE": str(path)}


def python_module_cmd(module: str, *args: str) -> list[str]:
    """Command that runs ``python -m module`` with this interpreter."""
    return [sys.executable, "-m", module, *args]


@contextmanager
def managed(cmd: Sequence[str], domain: int, name: str, **env: str) -> Iterator[NodeProcess]:
    """Run ``cmd`` for the ``with`` block; its output is printed if the block fails."""
    proc = NodeProcess(cmd, ros_env(domain, **env), name, cwd=REPO)
    try:
        yield proc
    except BaseException:
        proc.stop()
        sys.stderr.write(f"\n----- output of {name} -----\n{proc.output()}\n")
        raise
    else:
        proc.stop()


# Fast DDS accepts domain ids 0-232 with the default port mapping; 0 is left to users.
_FIRST_DOMAIN, _LAST_DOMAIN = 1, 200
_LOCK_DIR = Path(os.environ.get("JOINTCTL_DOMAIN_LOCKS", "/tmp/jointctl-domain-locks"))
_next = 0


def _worker_index() -> int:
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    return int(worker[2:]) if worker.startswith("gw") and worker[2:].isdigit() else 0


@contextmanager
def claim_domain() -> Iterator[int]:
    """Hold an exclusive lock file for one domain id while the test runs.

    Locks work across xdist workers and across concurrent pytest sessions on this
    machine, so two tests never share a domain; the kernel drops a lock when its holder
    dies, so a crashed run leaves nothing claimed.
    """
    global _next
    _LOCK_DIR.mkdir(parents=True, exist_ok=True)
    span = _LAST_DOMAIN - _FIRST_DOMAIN + 1
    start = _worker_index() * 50 + _next
    for k in range(span):
        domain = _FIRST_DOMAIN + (start + k) % span
        handle = open(_LOCK_DIR / f"{domain}.lock", "w")  # noqa: SIM115 - held until the test ends
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        _next = (start + k + 1) % span - _worker_index() * 50
        try:
            yield domain
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
            handle.close()
        return
    raise RuntimeError(f"all ROS domain ids {_FIRST_DOMAIN}-{_LAST_DOMAIN} are in use")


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
