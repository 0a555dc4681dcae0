"""Helpers of the fault, bad-input, load and loopback tests.

The tests drive the real controller and bridge processes through their topics. Here:
the commands that start them on the KUKA iiwa, a :class:`Recorder` that keeps what they
publish, a :class:`FakeDriver` for tests in which the test itself plays the robot
driver, and small readers of process output and memory.
"""

from __future__ import annotations

import json
import math
import re
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory

from jointctl_ros.core import robots
from jointctl_ros.core.model import RobotModel
from jointctl_ros.ros.lockstep import answered_stamp
from jointctl_ros.ros.qos import LATCHED, deep
from jointctl_ros.tools.processes import NodeProcess, node_command, ros_env
from test.support.ros_harness import REPO, RosClient

ROBOT = "iiwa"
URDF = str(robots.urdf_path(ROBOT))
JOINTS: tuple[str, ...] = robots.default_joints(ROBOT)
N = len(JOINTS)
#: a pose well inside the limits with a large gravity torque on joints 2 and 4
HOME = (0.0, 0.5, 0.0, -1.0, 0.0, 0.6, 0.0)
CONTROLLER = "joint_space_controller"
BRIDGE = "sim_bridge"
COMMANDS = "effort_controller/commands"

#: reliable, deep enough that a test reading at its own pace loses nothing
RECORD_QOS = deep(1000)
LATCHED_QOS = LATCHED


@cache
def model() -> RobotModel:
    """The iiwa model the tests compute their own g(q) with."""
    return RobotModel.from_urdf(URDF, JOINTS)


def controller_cmd(**params: Any) -> list[str]:
    """``python -m jointctl_ros.controller_node`` on the iiwa; ``params`` override.

    ``state_timeout`` is 30 s unless a test sets it: on a busy machine a lockstep loop can
    stall for more than the default 0.5 s, and the restart after a stale spell resets the
    torque filter, which would blur what the other tests measure.
    """
    base: dict[str, Any] = {"urdf_path": URDF, "joints": list(JOINTS), "state_timeout": 30.0}
    return node_command("controller", params={**base, **params})


def bridge_cmd(**params: Any) -> list[str]:
    """``python -m sim_bridge.node`` on the iiwa starting at HOME; ``params`` override."""
    base: dict[str, Any] = {
        "urdf_path": URDF,
        "joints": list(JOINTS),
        "initial_positions": list(HOME),
    }
    return node_command("sim_bridge", params={**base, **params})


def stamp_of(seconds: float) -> Time:
    ns = round(seconds * 1e9)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def seconds_of(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


# ---------------------------------------------------------------------- recording
@dataclass
class StateSample:
    wall: float  # monotonic receive time [s]
    stamp: float  # header.stamp [s]
    q: np.ndarray
    dq: np.ndarray
    effort: np.ndarray


@dataclass
class ControllerSample:
    """One ``~/controller_state`` message."""

    stamp: float
    q_d: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    e: np.ndarray
    tau: np.ndarray


@dataclass
class Recorder:
    """Keeps what the nodes publish, with the wall time of arrival.

    Appends happen in the client's spin thread; the test thread only reads (list
    appends and len() are atomic in CPython).
    """

    client: RosClient
    commands: list[tuple[float, np.ndarray]] = field(default_factory=list)
    #: the stamp [s] each tagged command answers (jointctl_ros.ros.lockstep), in arrival order
    answered: list[float] = field(default_factory=list)
    states: list[StateSample] = field(default_factory=list)
    statuses: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    controller_states: list[ControllerSample] = field(default_factory=list)

    def listen_commands(self) -> Recorder:
        self.client.node.create_subscription(
            Float64MultiArray, COMMANDS, self._on_command, RECORD_QOS
        )
        return self

    def listen_states(self) -> Recorder:
        self.client.node.create_subscription(JointState, "joint_states", self._on_state, RECORD_QOS)
        return self

    def listen_status(self, node: str = CONTROLLER) -> Recorder:
        self.client.node.create_subscription(
            String, f"/{node}/status", self._on_status, LATCHED_QOS
        )
        return self

    def listen_controller_state(self, node: str = CONTROLLER) -> Recorder:
        self.client.node.create_subscription(
            JointTrajectory, f"/{node}/controller_state", self._on_controller_state, RECORD_QOS
        )
        return self

    def _on_command(self, msg: Float64MultiArray) -> None:
        self.commands.append((time.monotonic(), np.array(msg.data, dtype=float)))
        stamp = answered_stamp(msg.layout.dim[0].label) if msg.layout.dim else None
        if stamp is not None:
            self.answered.append(stamp)

    def _on_state(self, msg: JointState) -> None:
        self.states.append(
            StateSample(
                time.monotonic(),
                seconds_of(msg.header.stamp),
                np.array(msg.position, dtype=float),
                np.array(msg.velocity, dtype=float),
                np.array(msg.effort, dtype=float),
            )
        )

    def _on_status(self, msg: String) -> None:
        self.statuses.append((time.monotonic(), json.loads(msg.data)))

    def _on_controller_state(self, msg: JointTrajectory) -> None:
        ref, fb, err, out = msg.points[:4]
        self.controller_states.append(
            ControllerSample(
                seconds_of(msg.header.stamp),
                np.array(ref.positions, dtype=float),
                np.array(fb.positions, dtype=float),
                np.array(fb.velocities, dtype=float),
                np.array(err.positions, dtype=float),
                np.array(out.effort, dtype=float),
            )
        )

    # ---------------------------------------------------------------- waiting
    def status(self) -> dict[str, Any]:
        return self.statuses[-1][1] if self.statuses else {}

    def wait_status(
        self,
        predicate: Callable[[dict[str, Any]], bool],
        timeout: float,
        what: str,
        since: float = -math.inf,
    ) -> dict[str, Any]:
        """Wait for a status message received after ``since`` (monotonic [s]) that
        satisfies ``predicate``; return it. ``since`` keeps a dead node's latched status
        from answering for its successor."""

        def fresh() -> dict[str, Any] | None:
            if not self.statuses:
                return None
            received, status = self.statuses[-1]
            return status if received > since and predicate(status) else None

        return self.client.wait_for(fresh, timeout, f"status {what} (last: {self.status()})")

    def wait_commands(self, count: int, timeout: float) -> None:
        self.client.wait_for(
            lambda: len(self.commands) >= count,
            timeout,
            f"{count} commands (have {len(self.commands)})",
        )

    def wait_states(self, count: int, timeout: float) -> None:
        self.client.wait_for(
            lambda: len(self.states) >= count, timeout, f"{count} joint states ({len(self.states)})"
        )

    def command_array(self, start: int = 0) -> np.ndarray:
        """Recorded commands from index ``start`` as an (m, n) array."""
        return np.array([c for _, c in self.commands[start:]], dtype=float).reshape(-1, N)


# ---------------------------------------------------------------------- fake driver
class FakeDriver:
    """The test plays the robot driver: it publishes joint states with chosen stamps."""

    def __init__(self, client: RosClient, recorder: Recorder) -> None:
        self.client = client
        self.recorder = recorder
        self.pub = client.node.create_publisher(JointState, "joint_states", RECORD_QOS)
        self.t = 1.0  # [s] stamp of the next good state
        self.dt = 0.001

    def message(
        self,
        names: Sequence[str] = JOINTS,
        position: Iterable[float] = HOME,
        velocity: Iterable[float] | None = None,
        effort: Iterable[float] = (),
        stamp: float | None = None,
    ) -> JointState:
        msg = JointState()
        msg.header.stamp = stamp_of(self.t if stamp is None else stamp)
        msg.name = list(names)
        msg.position = [float(x) for x in position]
        msg.velocity = (
            [0.0] * len(msg.position) if velocity is None else [float(x) for x in velocity]
        )
        msg.effort = [float(x) for x in effort]
        return msg

    def publish(self, msg: JointState) -> None:
        self.pub.publish(msg)

    def connect(self, timeout: float = 20.0) -> None:
        """Wait until the controller listens to us and we listen to its commands."""
        node = self.client.node
        self.client.wait_for(
            lambda: self.pub.get_subscription_count() > 0 and node.count_publishers(COMMANDS) > 0,
            timeout,
            "the controller to match joint_states and commands",
        )

    def step(
        self, q: Iterable[float] = HOME, dq: Iterable[float] | None = None, timeout: float = 5.0
    ) -> np.ndarray:
        """Publish one good state (next stamp) and return the command it produced."""
        before = len(self.recorder.commands)
        self.publish(self.message(position=q, velocity=dq))
        self.t += self.dt
        self.recorder.wait_commands(before + 1, timeout)
        return self.recorder.commands[before][1]

    def drain(self, timeout: float = 20.0) -> None:
        """Wait until the answer to the last state published here has arrived.

        ``prime`` may publish a second state while the answer to the first is still on its
        way; that answer must not be counted later as one for another state. The
        controller answers every state it gets, one writer delivers in order, and each
        command names the state it answers: once the last state's answer is here, so is
        every earlier one that will ever come. (Comparing with the controller's own
        command count fails when it answered a state before our reader was matched.)
        """
        last = self.t - self.dt

        def arrived() -> bool:
            answered = self.recorder.answered
            return bool(answered) and abs(answered[-1] - last) < 1e-7

        self.client.wait_for(arrived, timeout, f"the answer to the state of t = {last:.3f} s")

    def prime(self, timeout: float = 20.0) -> None:
        """Publish good states until one is answered (early ones may precede matching)."""
        deadline = time.monotonic() + timeout
        while True:
            before = len(self.recorder.commands)
            self.publish(self.message())
            self.t += self.dt
            try:
                self.client.wait_for(lambda n=before: len(self.recorder.commands) > n, 0.5)
                return
            except AssertionError:
                if time.monotonic() > deadline:
                    raise AssertionError(f"no command within {timeout} s of joint states") from None


# ---------------------------------------------------------------------- processes
def start(cmd: Sequence[str], domain: int, name: str) -> NodeProcess:
    return NodeProcess(cmd, ros_env(domain), name, cwd=REPO)


def run_to_exit(
    cmd: Sequence[str], domain: int, name: str, timeout: float = 60.0
) -> tuple[int, str]:
    """Run a process that should refuse to start; its exit code and output."""
    proc = start(cmd, domain, name)
    try:
        code = proc.wait(timeout)
    except Exception:
        proc.stop()
        raise AssertionError(f"{name} still running after {timeout} s:\n{proc.output()}") from None
    out = proc.output()
    proc.stop()
    return code, out


def wait_output(
    proc: NodeProcess, pattern: str, timeout: float, count: int = 1, since: int = 0
) -> str:
    """Wait until ``pattern`` (regex, case-insensitive) occurs ``count`` times in the output
    after character ``since``; return that part of the output. Polls a log file, no events
    exist for it."""
    regex = re.compile(pattern, re.IGNORECASE)
    deadline = time.monotonic() + timeout
    event = threading.Event()
    while True:
        text = proc.output()[since:]
        if len(regex.findall(text)) >= count:
            return text
        if time.monotonic() > deadline or not proc.alive():
            raise AssertionError(
                f"{proc.name}: {count}× /{pattern}/ not seen in {timeout} s; output:\n{text}"
            )
        event.wait(0.05)


def lines_matching(text: str, pattern: str) -> list[str]:
    regex = re.compile(pattern, re.IGNORECASE)
    return [line for line in text.splitlines() if regex.search(line)]


def rss_kib(pid: int) -> int:
    """Resident memory of a process [KiB] (VmRSS of /proc/<pid>/status)."""
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise AssertionError(f"no VmRSS for pid {pid}")


def assert_no_traceback(proc: NodeProcess) -> None:
    out = proc.output()
    assert "Traceback" not in out, f"{proc.name} printed a Python traceback:\n{out}"


def gravity(q: np.ndarray) -> np.ndarray:
    return model().g(q)
