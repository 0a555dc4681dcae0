"""Flood the controller with joint states and trajectories; report what it did."""

from __future__ import annotations

import argparse
import json
import os
import struct
import sys
import tempfile
import threading
import time
from typing import Any

from builtin_interfaces.msg import Duration, Time
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from jointctl_ros.core import robots
from jointctl_ros.ros.background_node import BackgroundNode
from jointctl_ros.ros.processes import NodeProcess, node_command, ros_env, scratch_root
from jointctl_ros.ros.qos import LATCHED, io_qos

JOINTS = robots.default_joints("iiwa")
HOME = (0.0, 0.5, 0.0, -1.0, 0.0, 0.6, 0.0)
NODE = "joint_space_controller"


def rss_kib(pid: int) -> int:
    """VmRSS of a process [KiB]."""
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise RuntimeError(f"no VmRSS for pid {pid}")


def _stamp(seconds: float) -> Time:
    ns = round(seconds * 1e9)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class _Client(BackgroundNode):
    """Publishers and counters in a private context, spun in a background thread."""

    def __init__(self, domain: int) -> None:
        super().__init__(domain, "flood")
        reliable = io_qos(best_effort=False)
        latched = LATCHED
        self.states = self.node.create_publisher(JointState, "joint_states", reliable)
        self.goals = self.node.create_publisher(
            JointTrajectory, f"/{NODE}/joint_trajectory", reliable
        )
        self.commands = 0
        self.statuses: list[tuple[float, dict[str, Any]]] = []
        self.node.create_subscription(
            Float64MultiArray, "effort_controller/commands", self._on_command, reliable
        )
        self.node.create_subscription(String, f"/{NODE}/status", self._on_status, latched)

    def _on_command(self, msg: Float64MultiArray) -> None:
        self.commands += 1

    def _on_status(self, msg: String) -> None:
        self.statuses.append((time.monotonic(), json.loads(msg.data)))

    def wait(self, predicate: Any, timeout: float) -> bool:
        """Poll ``predicate`` until true or ``timeout`` [s] (a benchmark, not a test)."""
        deadline = time.monotonic() + timeout
        event = threading.Event()
        while not predicate():
            if time.monotonic() > deadline:
                return False
            event.wait(0.01)
        return True


def _state(t: float) -> JointState:
    msg = JointState()
    msg.header.stamp = _stamp(t)
    msg.name = list(JOINTS)
    msg.position = list(HOME)
    msg.velocity = [0.0] * len(JOINTS)
    return msg


class _SerializedStates:
    """One serialized JointState whose stamp is patched in place for each message: rclpy
    publishes bytes without converting a Python message, about 5× faster, so a single
    Python publisher gets near 10 kHz. (CDR little endian: a 4-byte encapsulation
    header, then header.stamp.sec int32 and .nanosec uint32.)"""

    def __init__(self) -> None:
        self._buffer = bytearray(serialize_message(_state(0.0)))
        if self._buffer[:2] != b"\x00\x01":
            raise RuntimeError("unexpected CDR encapsulation; cannot patch stamps")

    def at(self, t: float) -> bytes:
        ns = round(t * 1e9)
        struct.pack_into("<iI", self._buffer, 4, ns // 1_000_000_000, ns % 1_000_000_000)
        return bytes(self._buffer)


def _goal(k: int) -> JointTrajectory:
    """A small motion of joint 1, alternating direction (stays within tracking limits)."""
    msg = JointTrajectory()
    msg.joint_names = list(JOINTS)
    point = JointTrajectoryPoint()
    point.positions = [HOME[0] + (0.05 if k % 2 else -0.05), *HOME[1:]]
    point.time_from_start = Duration(sec=0, nanosec=200_000_000)
    msg.points = [point]
    return msg


def run(
    duration: float = 10.0,
    rate: float = 10_000.0,
    trajectory_rate: float = 100.0,
    domain: int | None = None,
) -> dict[str, Any]:
    """Flood one controller process; returns the figures.

    ``python -m bench.flood [--duration 10] [--rate 10000] [--json out.json]`` starts a
    controller process (KUKA iiwa) in a private ROS domain, publishes valid joint states at
    ``--rate`` Hz with strictly increasing stamps plus a trajectory every 10 ms for
    ``--duration`` s, and reports: how many states went out, how many commands came back
    (the rest were dropped by the keep-last queues, which is allowed), whether the 1 Hz
    status kept coming (the executor was not starved), the controller's resident memory
    (VmRSS) after warm-up, a third of the way and at the end, and the time it then takes to
    answer one more state. test/test_load.py runs it for a few seconds in CI.
    """
    domain = domain if domain is not None else 150 + os.getpid() % 50
    params = {"urdf_path": "iiwa", "joints": list(JOINTS), "state_timeout": 3600.0}
    # The controller's log lives as long as the run (its tail is in the errors raised here).
    logs = tempfile.TemporaryDirectory(prefix="jointctl-flood-", dir=scratch_root())
    cmd = node_command("controller", params=params)
    proc = NodeProcess(cmd, ros_env(domain), "flooded", logs.name)
    client = _Client(domain)
    result: dict[str, Any] = {"duration_s": duration, "target_rate_hz": rate}
    try:
        ready = client.wait(
            lambda: (
                client.states.get_subscription_count() > 0
                and client.goals.get_subscription_count() > 0
                and client.node.count_publishers("effort_controller/commands") > 0
            ),
            30.0,
        )
        if not ready:
            raise RuntimeError(f"controller did not come up:\n{proc.output()}")
        t_stamp = 1.0
        # Warm-up: the first answers (imports, first pinocchio calls) are not the flood.
        while client.commands < 100:
            client.states.publish(_state(t_stamp))
            t_stamp += 1e-3
            client.wait(lambda: False, 0.002)
        rss = {"start": rss_kib(proc.pid)}
        statuses_before = len(client.statuses)
        status_commands_before = client.statuses[-1][1].get("commands", 0) if client.statuses else 0
        commands_before = client.commands
        sent = goals = 0
        serialized = _SerializedStates()
        pace = threading.Event()
        t0 = time.monotonic()
        third_taken = False
        while (elapsed := time.monotonic() - t0) < duration:
            # Catch up with the schedule in chunks, so goals and RSS samples interleave.
            for _ in range(min(int(elapsed * rate) - sent, 200)):
                client.states.publish(serialized.at(t_stamp))
                t_stamp += 1.0 / rate
                sent += 1
            if goals < int(elapsed * trajectory_rate):
                client.goals.publish(_goal(goals))
                goals += 1
            if not third_taken and elapsed > duration / 3:
                rss["third"] = rss_kib(proc.pid)
                third_taken = True
            if sent >= int((time.monotonic() - t0) * rate):
                pace.wait(0.0002)  # ahead of schedule: yield the core briefly
        wall = time.monotonic() - t0
        rss["end"] = rss_kib(proc.pid)
        answered = client.commands - commands_before
        handled = (client.statuses[-1][1].get("commands", 0) if client.statuses else 0) - (
            status_commands_before
        )
        heartbeats = len(client.statuses) - statuses_before
        # Still responsive: one more state after the flood is answered.
        client.wait(lambda: False, 0.5)  # let the queues drain
        before = client.commands
        probe_start = time.monotonic()
        # The next stamp, newer than every flood state; not further ahead, or the
        # controller refuses it as stamped in the future (max_state_future).
        client.states.publish(_state(t_stamp))
        answered_probe = client.wait(lambda: client.commands > before, 5.0)
        probe = time.monotonic() - probe_start if answered_probe else None
        last = client.statuses[-1][1] if client.statuses else {}
        result.update(
            states_sent=sent,
            achieved_rate_hz=round(sent / wall, 1),
            trajectories_sent=goals,
            commands_received=answered,
            commands_by_status=handled,
            answered_fraction=round(answered / sent, 4) if sent else 0.0,
            status_heartbeats=heartbeats,
            rss_kib=rss,
            rss_growth_kib=rss["end"] - rss["start"],
            rss_growth_after_third_kib=rss["end"] - rss.get("third", rss["start"]),
            probe_latency_s=None if probe is None else round(probe, 4),
            alive=proc.alive(),
            traceback="Traceback" in proc.output(),
            status=last,
        )
    finally:
        client.close()
        proc.stop()
        logs.cleanup()
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=10.0, help="flood time [s]")
    parser.add_argument("--rate", type=float, default=10_000.0, help="joint states per s")
    parser.add_argument("--trajectory-rate", type=float, default=100.0, help="goals per s")
    parser.add_argument("--domain", type=int, default=None, help="ROS_DOMAIN_ID to use")
    parser.add_argument("--json", default=None, help="also write the result here")
    args = parser.parse_args(argv)
    result = run(args.duration, args.rate, args.trajectory_rate, args.domain)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text + "\n")
    ok = result["alive"] and not result["traceback"] and result["probe_latency_s"] is not None
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
