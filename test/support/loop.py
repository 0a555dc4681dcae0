"""The whole loop under test: a driver and the controller running, a recorder on it,
and the goals and checks the whole-loop tests share."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from jointctl_ros.core.trajectory import JointTrajectory as CoreTrajectory
from jointctl_ros.core.trajectory import TrajectoryPoint
from jointctl_ros.ros.processes import NodeProcess
from jointctl_ros.ros.stamps import seconds_of, to_duration
from test.support.client import RosClient
from test.support.names import JOINTS
from test.support.processes import managed
from test.support.recorder import Commander, LoopTrace, TopicRecorder, record_topics


@dataclass
class Loop:
    """A running driver + controller pair and the client watching it."""

    domain: int
    client: RosClient
    recorder: TopicRecorder
    commander: Commander  # goals, hold and parameter changes, judged by ``recorder``
    t_running: float  # simulated time at which the controller reported "running" [s]
    processes: list[NodeProcess]

    def assert_alive(self) -> None:
        for proc in self.processes:
            assert proc.alive(), f"{proc.name} died:\n{proc.output()[-3000:]}"


@contextmanager
def running_loop(
    domain: int,
    driver_cmd: Sequence[str],
    controller_cmd: Sequence[str],
    driver_name: str = "sim_bridge",
    joints: Sequence[str] = JOINTS,
    startup_timeout: float = 60.0,
) -> Iterator[Loop]:
    """Start the driver and the controller, wait for "running", stop both at exit."""
    with ExitStack() as stack:
        driver = stack.enter_context(managed(driver_cmd, domain, driver_name))
        controller = stack.enter_context(managed(controller_cmd, domain, "controller"))
        client = stack.enter_context(RosClient(domain))
        recorder = record_topics(client, joints).listen_loop()
        try:
            recorder.wait_status("running", startup_timeout)
            client.wait_for(lambda: recorder.sim_time >= 0, 30.0, "a first controller_state")
            client.wait_for(lambda: recorder.states, 30.0, "a first joint_states")
        except AssertionError:
            for proc in (driver, controller):
                if not proc.alive():
                    raise AssertionError(f"{proc.name} exited:\n{proc.output()[-3000:]}") from None
            raise
        yield Loop(
            domain, client, recorder, Commander(recorder), recorder.sim_time, [driver, controller]
        )


def assert_continuous(trace: LoopTrace, max_speed: float, what: str = "q_d") -> float:
    """Check no jump in ``trace.<what>`` between consecutive 1-kHz samples.

    |Δx| ≤ max_speed · Δt + 1e-9 for every pair of samples at most 1.5 ms apart (gaps
    from messages the recorder missed are skipped). Returns the largest rate [unit/s].
    """
    x = getattr(trace, what)
    dt = np.diff(trace.t)
    step = np.abs(np.diff(x, axis=0)).max(axis=1)
    near = (dt > 0) & (dt <= 1.5e-3)
    # A recorder starved on an overloaded machine can lose more than half its samples: a
    # third of the pairs, or 100, keeps the check from passing on next to nothing.
    need = min(100, max(len(dt) // 3, 1))
    assert near.sum() >= need, f"too few consecutive samples ({near.sum()}/{len(dt)})"
    rate = step[near] / dt[near]
    worst = int(np.argmax(rate))
    at = trace.t[1:][near][worst]
    assert np.all(step[near] <= max_speed * dt[near] + 1e-9), (
        f"{what} jumps: {rate[worst]:.3g}/s > {max_speed:.3g}/s at t={at:.3f} s"
    )
    return float(rate.max())


def trajectory_point(
    t: float,
    positions: npt.ArrayLike,
    velocities: npt.ArrayLike | None = None,
    accelerations: npt.ArrayLike | None = None,
) -> JointTrajectoryPoint:
    """One trajectory_msgs point at ``t`` [s] from the goal's start; shapes (n,)."""
    point = JointTrajectoryPoint()
    point.positions = np.asarray(positions, dtype=float).tolist()
    if velocities is not None:
        point.velocities = np.asarray(velocities, dtype=float).tolist()
    if accelerations is not None:
        point.accelerations = np.asarray(accelerations, dtype=float).tolist()
    point.time_from_start = to_duration(t)
    return point


def trajectory_msg(
    joint_names: Sequence[str],
    times: npt.ArrayLike,
    positions: npt.ArrayLike,
    velocities: npt.ArrayLike | None = None,
    accelerations: npt.ArrayLike | None = None,
) -> JointTrajectory:
    """trajectory_msgs/JointTrajectory, header stamp 0 ("start now").

    ``times`` has shape (k,) [s]; ``positions`` and the optional derivatives (k, n).
    """
    msg = JointTrajectory()
    msg.joint_names = list(joint_names)
    t = np.asarray(times, dtype=float).reshape(-1)
    q = np.asarray(positions, dtype=float).reshape(t.size, -1)
    dq = None if velocities is None else np.asarray(velocities, dtype=float).reshape(q.shape)
    ddq = None if accelerations is None else np.asarray(accelerations, dtype=float).reshape(q.shape)
    for i in range(t.size):
        msg.points.append(
            trajectory_point(
                float(t[i]),
                q[i],
                None if dq is None else dq[i],
                None if ddq is None else ddq[i],
            )
        )
    return msg


def trajectory_from_msg(msg: JointTrajectory) -> CoreTrajectory:
    """trajectory_msgs/JointTrajectory -> the core's trajectory (stamp 0 = start now), the
    goal as the tests expect the controller to read it."""
    points = tuple(
        TrajectoryPoint(
            time_from_start=seconds_of(p.time_from_start),
            positions=tuple(p.positions),
            velocities=tuple(p.velocities),
            accelerations=tuple(p.accelerations),
        )
        for p in msg.points
    )
    return CoreTrajectory(tuple(msg.joint_names), points, seconds_of(msg.header.stamp))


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
