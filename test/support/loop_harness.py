"""Whole-loop test helpers: start a driver + controller, record the loop, send goals.

The recorder listens to the controller's ``~/controller_state`` (reference, feedback,
error, output per command), its ``~/status`` JSON and the driver's ``joint_states``
(mapped by name, so the driver's own report is checked independently of the
controller's). Waits are on simulated time (the stamps) with wall-clock timeouts.
"""

from __future__ import annotations

import json
import os
import threading
from collections.abc import Iterator, Mapping, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from jointctl_ros.core import robots
from jointctl_ros.core.gains import inertia_scaled_pd_gains
from jointctl_ros.core.model import RobotModel
from jointctl_ros.ros.qos import LATCHED, deep
from jointctl_ros.tools.processes import node_command
from test.support.ros_harness import REPO, RosClient, managed, ros_client

CONTROLLER = "/joint_space_controller"
IIWA_JOINTS = robots.default_joints("iiwa")
#: a bent iiwa pose away from singularities and limits, with real gravity load [rad]
Q0 = (0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0)
#: lockstep runs at a fraction of real time on this machine; waits on simulated time
#: allow this many wall seconds per simulated second (plus a fixed margin).
WALL_PER_SIM = float(os.environ.get("JOINTCTL_TEST_WALL_PER_SIM", "40"))


def assert_continuous(trace: LoopTrace, max_speed: float, what: str = "q_d") -> float:
    """Check no jump in ``trace.<what>`` between consecutive 1-kHz samples.

    |Δx| ≤ max_speed · Δt + 1e-9 for every pair of samples at most 1.5 ms apart (gaps
    from messages the recorder missed are skipped). Returns the largest rate [unit/s].
    """
    x = getattr(trace, what)
    dt = np.diff(trace.t)
    step = np.abs(np.diff(x, axis=0)).max(axis=1)
    near = (dt > 0) & (dt <= 1.5e-3)
    # A recorder starved on a busy machine loses samples (more than half, at worst, in an
    # overloaded run); 100 consecutive pairs still show a jump if there is one.
    assert near.sum() >= min(100, len(dt)), f"too few consecutive samples ({near.sum()}/{len(dt)})"
    rate = step[near] / dt[near]
    worst = int(np.argmax(rate))
    at = trace.t[1:][near][worst]
    assert np.all(step[near] <= max_speed * dt[near] + 1e-9), (
        f"{what} jumps: {rate[worst]:.3g}/s > {max_speed:.3g}/s at t={at:.3f} s"
    )
    return float(rate.max())


def iiwa_params_file(node: str) -> Path | None:
    """config/iiwa.yaml if it has a section for ``node`` (the shipped numbers are tested)."""
    path = REPO / "config" / "iiwa.yaml"
    if not path.is_file():
        return None
    data = yaml.safe_load(path.read_text()) or {}
    return path if isinstance(data.get(node), dict) else None


def fallback_controller_params() -> dict[str, Any]:
    """Stable iiwa parameters for when the shipped file has no controller section yet.

    PD gains scaled by the joint inertia at Q0 (ω = 20 rad/s, ζ = 1): uniform gains are
    unstable on the light wrist joints at 1 kHz (docs/theory.md, item 7).
    """
    model = RobotModel.from_urdf(robots.urdf_path("iiwa"), IIWA_JOINTS)
    kp, kd = inertia_scaled_pd_gains(model.B(np.array(Q0)), 20.0, 1.0)
    return {
        "urdf_path": "iiwa",
        "joints": list(IIWA_JOINTS),
        "pd_gravity.kp": kp.tolist(),
        "pd_gravity.kd": kd.tolist(),
    }


def stamp_seconds(stamp: Any) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


@dataclass
class LoopTrace:
    """Controller-state samples, arrays of shape (k, n) except ``t`` (k,) [s]."""

    t: np.ndarray
    q_d: np.ndarray
    dq_d: np.ndarray
    ddq_d: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    e: np.ndarray
    tau: np.ndarray

    def between(self, t0: float, t1: float = np.inf) -> LoopTrace:
        keep = (self.t >= t0) & (self.t <= t1)
        return LoopTrace(*(getattr(self, f)[keep] for f in self.__dataclass_fields__))


@dataclass
class Recorder:
    """Stores what the loop publishes; callbacks run in the client's spin thread."""

    client: RosClient
    joints: Sequence[str] = IIWA_JOINTS
    controller: str = CONTROLLER
    _rows: list[tuple[Any, ...]] = field(default_factory=list)
    _states: list[tuple[float, np.ndarray]] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock)
    status: dict[str, Any] | None = None
    state_index: dict[str, int] | None = None

    def __post_init__(self) -> None:
        node = self.client.node
        node.create_subscription(
            JointTrajectory,
            f"{self.controller}/controller_state",
            self._on_state,
            # The reader's own history: 2 s at 1 kHz for a recorder starved by a busy
            # machine (MONITOR_HISTORY is what the writer keeps for a late reader).
            deep(2000),
        )
        node.create_subscription(String, f"{self.controller}/status", self._on_status, LATCHED)
        # Best effort matches both a reliable and a best-effort driver.
        sensor = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
        node.create_subscription(JointState, "joint_states", self._on_joint_state, sensor)
        self.trajectory_pub = node.create_publisher(
            JointTrajectory, f"{self.controller}/joint_trajectory", 10
        )

    # ---------------------------------------------------------------- callbacks
    def _on_state(self, msg: JointTrajectory) -> None:
        ref, fb, err, out = msg.points[:4]
        row = (
            stamp_seconds(msg.header.stamp),
            np.array(ref.positions),
            np.array(ref.velocities),
            np.array(ref.accelerations),
            np.array(fb.positions),
            np.array(fb.velocities),
            np.array(err.positions),
            np.array(out.effort),
        )
        with self._lock:
            self._rows.append(row)

    def _on_status(self, msg: String) -> None:
        self.status = json.loads(msg.data)

    def _on_joint_state(self, msg: JointState) -> None:
        if self.state_index is None or len(self.state_index) != len(msg.name):
            names = list(msg.name)
            self.state_index = {name: names.index(name) for name in names}
        idx = [self.state_index[name] for name in self.joints]
        q = np.asarray(msg.position)[idx]
        with self._lock:
            self._states.append((stamp_seconds(msg.header.stamp), q))

    # ---------------------------------------------------------------- reading
    @property
    def sim_time(self) -> float:
        """Stamp of the last controller_state received [s]; -1 before any."""
        with self._lock:
            return self._rows[-1][0] if self._rows else -1.0

    def trace(self, t0: float = -np.inf, t1: float = np.inf) -> LoopTrace:
        with self._lock:
            rows = [r for r in self._rows if t0 <= r[0] <= t1]
        if not rows:
            raise AssertionError(f"no controller_state between {t0} and {t1} s")
        cols = list(zip(*rows, strict=True))
        return LoopTrace(np.array(cols[0]), *(np.vstack(c) for c in cols[1:]))

    def control_time(self) -> float:
        """Stamp of the newest controller_state received [s] (-inf before the first)."""
        with self._lock:
            return self._rows[-1][0] if self._rows else -np.inf

    def joint_states(
        self, t0: float = -np.inf, t1: float = np.inf
    ) -> tuple[np.ndarray, np.ndarray]:
        """Driver-reported (t (k,), q (k, n)) in ``joints`` order."""
        with self._lock:
            rows = [r for r in self._states if t0 <= r[0] <= t1]
        if not rows:
            raise AssertionError(f"no joint_states between {t0} and {t1} s")
        return np.array([r[0] for r in rows]), np.vstack([r[1] for r in rows])

    # ---------------------------------------------------------------- waiting
    def wait_status(self, state: str, timeout: float = 30.0) -> dict[str, Any]:
        return self.client.wait_for(
            lambda: self.status if self.status and self.status.get("state") == state else None,
            timeout,
            f"controller status {state!r} (last: {self.status})",
        )

    def wait_sim_time(self, t: float, margin: float = 10.0) -> float:
        """Wait until the loop has reached simulated time ``t`` [s]; returns it."""
        ahead = max(t - self.sim_time, 0.0)
        self.client.wait_for(
            lambda: self.sim_time >= t,
            WALL_PER_SIM * ahead + margin,
            f"simulated time {t:.3f} s (at {self.sim_time:.3f} s)",
        )
        return self.sim_time

    def wait_for_subscriber(self, timeout: float = 10.0) -> None:
        self.client.wait_for(
            lambda: self.trajectory_pub.get_subscription_count() > 0,
            timeout,
            "the controller's joint_trajectory subscription",
        )

    # ---------------------------------------------------------------- commanding
    def send(self, msg: JointTrajectory, accepted: bool = True) -> float:
        """Publish a goal; returns when it started [s, simulated].

        For a goal the controller is expected to accept, that is the ``goal_start`` its
        status reports: on a busy machine a reliable message can be lost on the way and
        repaired seconds later, and a stamp-0 goal then starts long after it was sent.
        For a goal meant to be refused: the simulated time at which it was sent.
        """
        self.wait_for_subscriber()
        before = self.accepted()
        now = self.sim_time
        self.trajectory_pub.publish(msg)
        if not accepted:
            return now
        status = self.client.wait_for(
            lambda: self.status if self.accepted() > before else None,
            30.0,
            f"the controller to accept the goal (status {self.status})",
        )
        return float(status["goal_start"])

    def accepted(self) -> int:
        """Goals the controller has accepted so far (from its latest status)."""
        return int((self.status or {}).get("accepted_trajectories", 0))

    def hold(self) -> None:
        reply = self.client.call(Trigger, f"{self.controller}/hold", Trigger.Request())
        assert reply.success, reply.message

    def set_parameters(self, values: Mapping[str, Any]) -> list[Any]:
        """SetParameters on the controller; returns the per-parameter results."""
        request = SetParameters.Request()
        request.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        reply = self.client.call(SetParameters, f"{self.controller}/set_parameters", request)
        return list(reply.results)


def trajectory_msg(
    joint_names: Sequence[str],
    times: Sequence[float],
    positions: Sequence[Sequence[float]],
    velocities: Sequence[Sequence[float]] | None = None,
    accelerations: Sequence[Sequence[float]] | None = None,
) -> JointTrajectory:
    """trajectory_msgs/JointTrajectory, header stamp 0 ("start now")."""
    msg = JointTrajectory()
    msg.joint_names = list(joint_names)
    for i, t in enumerate(times):
        point = JointTrajectoryPoint()
        point.positions = [float(x) for x in positions[i]]
        if velocities is not None:
            point.velocities = [float(x) for x in velocities[i]]
        if accelerations is not None:
            point.accelerations = [float(x) for x in accelerations[i]]
        sec = int(t)
        point.time_from_start.sec = sec
        point.time_from_start.nanosec = round((t - sec) * 1e9)
        msg.points.append(point)
    return msg


def sinusoid_points(
    center: Sequence[float], amplitude: float, frequency: float, duration: float, spacing: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Dense samples of q_d = center + A (1 − cos ωt) with exact q̇_d, q̈_d.

    Starts at rest on ``center`` (q̇_d(0) = 0 matches a holding arm); returns
    (times (k,), q (k, n), dq (k, n), ddq (k, n)) with times from ``spacing`` to ``duration``.
    """
    w = 2 * np.pi * frequency
    t = np.arange(1, round(duration / spacing) + 1) * spacing
    c = np.asarray(center, dtype=float)
    q = c + amplitude * (1 - np.cos(w * t))[:, None]
    dq = np.repeat((amplitude * w * np.sin(w * t))[:, None], c.size, axis=1)
    ddq = np.repeat((amplitude * w * w * np.cos(w * t))[:, None], c.size, axis=1)
    return t, q, dq, ddq


def sinusoid_reference(
    center: Sequence[float], amplitude: float, frequency: float, t: np.ndarray
) -> np.ndarray:
    """The exact q_d(t) of :func:`sinusoid_points`, shape (k, n)."""
    w = 2 * np.pi * frequency
    return np.asarray(center, dtype=float) + amplitude * (1 - np.cos(w * t))[:, None]


@dataclass
class Loop:
    """A running driver + controller pair and the client watching it."""

    domain: int
    client: RosClient
    recorder: Recorder
    t_running: float  # simulated time at which the controller reported "running" [s]
    processes: list[Any]

    def assert_alive(self) -> None:
        for proc in self.processes:
            assert proc.alive(), f"{proc.name} died:\n{proc.output()[-3000:]}"


def controller_command(law: str, extra: Mapping[str, Any] | None = None) -> list[str]:
    params_file = iiwa_params_file("joint_space_controller")
    params = fallback_controller_params() if params_file is None else {}
    # Every cycle recorded; and a lockstep stall of a starved process (longer than the
    # shipped 0.5 s state_timeout on a busy machine) must not restart the controller in
    # the middle of a motion: these tests are about tracking, not staleness.
    params.update(law=law, state_decimation=1, state_timeout=30.0)
    params.update(extra or {})
    return node_command("controller", params_file=params_file, params=params)


#: wall time the lockstep bridge waits for an answer before stepping anyway [s]. Long on
#: purpose: a miss steps with the previous command (one step of delay, and before the
#: answer tags of jointctl_ros.ros.lockstep every later command stayed one step late, which
#: after ~5 misses destabilised the stiff PD gains). On a loaded test machine answers can
#: take well over the shipped 50 ms; with 2 s the tests see no misses, so runs repeat.
LOCKSTEP_TIMEOUT = 2.0


def bridge_command(extra: Mapping[str, Any] | None = None) -> list[str]:
    params: dict[str, Any] = {
        "mode": "lockstep",
        "initial_positions": list(Q0),
        "lockstep_timeout": LOCKSTEP_TIMEOUT,
        "command_timeout": 2 * LOCKSTEP_TIMEOUT,
    }
    params_file = iiwa_params_file("sim_bridge")
    if params_file is None:
        params.update(urdf_path="iiwa")
    params.update(extra or {})
    return node_command("sim_bridge", params_file=params_file, params=params)


@contextmanager
def running_loop(
    domain: int,
    driver_cmd: Sequence[str],
    controller_cmd: Sequence[str],
    driver_name: str = "sim_bridge",
    joints: Sequence[str] = IIWA_JOINTS,
    startup_timeout: float = 60.0,
) -> Iterator[Loop]:
    """Start the driver and the controller, wait for "running", stop both at exit."""
    with ExitStack() as stack:
        driver = stack.enter_context(managed(driver_cmd, domain, driver_name))
        controller = stack.enter_context(managed(controller_cmd, domain, "controller"))
        client = stack.enter_context(ros_client(domain))
        recorder = Recorder(client, joints)
        try:
            recorder.wait_status("running", startup_timeout)
            client.wait_for(lambda: recorder.sim_time >= 0, 30.0, "a first controller_state")
            client.wait_for(lambda: recorder.state_index, 30.0, "a first joint_states")
        except AssertionError:
            for proc in (driver, controller):
                if not proc.alive():
                    raise AssertionError(f"{proc.name} exited:\n{proc.output()[-3000:]}") from None
            raise
        yield Loop(domain, client, recorder, recorder.sim_time, [driver, controller])
