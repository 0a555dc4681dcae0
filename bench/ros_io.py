"""ROS plumbing shared by the node benchmarks: child processes and the measuring node."""

from __future__ import annotations

import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any

import rclpy
import yaml
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from jointctl_ros.paths import SOURCE_ROOT as REPO
from jointctl_ros.ros.discovery import keep_dds_local
from jointctl_ros.ros.processes import NodeProcess, node_command, ros_env

# Every child runs in its own process group (jointctl_ros.ros.processes.NodeProcess) and
# is stopped when the ``with Fleet(...)`` block ends, also on an error. The measuring node
# lives in its own rclpy Context and is spun by the measuring loop itself (no background
# thread): a sample's clock starts and stops in the same thread that spins.

# DDS stays on this machine, in the probe (this process) as in every child.
keep_dds_local()
CONFIG = REPO / "config"


def config_params(robot: str, node: str) -> dict[str, Any]:
    """The ``ros__parameters`` of ``node`` in config/<robot>.yaml (passed as ``-p``, so
    they apply whatever namespace the node runs in)."""
    with open(CONFIG / f"{robot}.yaml") as f:
        return dict(yaml.safe_load(f)[node]["ros__parameters"])


def echo_command(
    namespace: str | None = None, best_effort: bool = False, executor: str = "single"
) -> list[str]:
    cmd = [sys.executable, "-m", "bench.echo_node", "--executor", executor, "--ros-args"]
    if best_effort:
        cmd += ["-p", "qos_best_effort:=true"]
    if namespace:
        cmd += ["-r", f"__ns:={namespace}"]
    return cmd


def controller_command(params: Mapping[str, Any], namespace: str | None = None) -> list[str]:
    return node_command("controller", params=params, namespace=namespace)


def bridge_command(params: Mapping[str, Any], namespace: str | None = None) -> list[str]:
    return node_command("sim_bridge", params=params, namespace=namespace)


class Fleet:
    """The child processes of one benchmark, all stopped together."""

    def __init__(self, domain: int) -> None:
        self.domain = domain
        self.procs: list[NodeProcess] = []
        self._logs = tempfile.TemporaryDirectory(prefix="bench-logs-")

    def start(self, cmd: Sequence[str], name: str) -> NodeProcess:
        proc = NodeProcess(cmd, ros_env(self.domain), name, log_dir=self._logs.name, cwd=REPO)
        self.procs.append(proc)
        return proc

    def check_alive(self) -> None:
        for proc in self.procs:
            if not proc.alive():
                raise RuntimeError(
                    f"{proc.name} exited with {proc.proc.returncode}:\n{proc.output()[-3000:]}"
                )

    def stop(self) -> None:
        for proc in reversed(self.procs):
            proc.stop()
        self.procs.clear()
        self._logs.cleanup()

    def __enter__(self) -> Fleet:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


class Probe:
    """An rclpy node in its own context and domain, spun by whoever measures."""

    def __init__(self, domain: int, name: str = "bench_probe") -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(
        self, predicate: Callable[[], bool], timeout: float, fleet: Fleet | None = None
    ) -> bool:
        """Spin until ``predicate()`` holds; False on timeout. Checks the children live."""
        deadline = time.monotonic() + timeout
        spin_once = self.executor.spin_once
        while not predicate():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            spin_once(timeout_sec=min(left, 0.2))
            if fleet is not None and not predicate():
                fleet.check_alive()
        return True

    def spin_for(self, seconds: float) -> None:
        """Spin (delivering callbacks) for ``seconds`` of wall time."""
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            self.executor.spin_once(timeout_sec=min(left, 0.1))

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@contextmanager
def probe(domain: int, name: str = "bench_probe") -> Iterator[Probe]:
    p = Probe(domain, name)
    try:
        yield p
    finally:
        p.close()
