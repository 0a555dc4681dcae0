"""Test harness for topic-level tests: managed child processes and an rclpy client.

Every process a test starts is in its own process group and is stopped (SIGINT, then
SIGKILL) when the ``with`` block ends, also when the test fails (see
jointctl_ros.processes). The client spins its own executor in a thread; tests wait on
conditions with timeouts, never on sleeps.
"""

from __future__ import annotations

import fcntl
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from jointctl_ros.processes import NodeProcess, ros_env

T = TypeVar("T")
REPO = Path(__file__).resolve().parent.parent


def child_env(domain: int, **extra: str) -> dict[str, str]:
    return ros_env(domain, **extra)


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


class RosClient:
    """An rclpy node in its own context and domain, spun in a background thread."""

    def __init__(self, domain: int, name: str = "test_client") -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # context shut down under us
                if self.context.ok():
                    raise
                return
            with self._cond:
                self._cond.notify_all()

    def wait_for(self, predicate: Callable[[], T], timeout: float, what: str = "") -> T:
        """Wait until ``predicate()`` is truthy; raise AssertionError on timeout."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                value = predicate()
                if value:
                    return value
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"timed out after {timeout} s waiting for {what}")
                self._cond.wait(min(left, 0.1))

    def call(self, srv_type: Any, name: str, request: Any, timeout: float = 10.0) -> Any:
        client = self.node.create_client(srv_type, name)
        try:
            self.wait_for(client.service_is_ready, timeout, f"service {name}")
            future = client.call_async(request)
            self.wait_for(future.done, timeout, f"reply from {name}")
            return future.result()
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
        self._thread.join(2.0)


@contextmanager
def ros_client(domain: int, name: str = "test_client") -> Iterator[RosClient]:
    client = RosClient(domain, name)
    try:
        yield client
    finally:
        client.close()
