"""The one recorder of the topic-level tests: keeps what the nodes publish, and sends
what a test asks the controller for (goals, hold, parameter changes).

It listens on a :class:`~test.support.client.RosClient` to whichever streams a test asks
for: the controller's commands (with the answer tag of each), the driver's
``joint_states`` (mapped by name, so the driver's own report is checked independently of
the controller's), the controller's ``~/status`` JSON and its ``~/controller_state``
(reference, feedback, error and output of every cycle). Callbacks append in the client's
spin thread; the test thread only reads (list appends and ``len`` are atomic in CPython).
Waits are on events with wall-clock timeouts; :meth:`Recorder.wait_sim_time` waits on
simulated time (the stamps).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from control_msgs.msg import JointTrajectoryControllerState
from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import SetParameters
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from jointctl_ros.core.lockstep import answered_stamp
from jointctl_ros.ros.parameter_msgs import set_parameters_request
from jointctl_ros.ros.qos import LATCHED, deep
from jointctl_ros.ros.stamps import seconds_of
from test.support.client import RosClient
from test.support.names import COMMANDS, CONTROLLER, JOINT_STATES, JOINTS

#: reliable, deep enough that a test reading at its own pace loses nothing: 2 s at 1 kHz
#: for a recorder starved by a busy machine
RECORD_QOS = deep(2000)
#: best effort matches both a reliable and a best-effort driver; as deep as RECORD_QOS, so
#: a reader thread starved for a while finds the samples still queued
SENSOR_QOS = QoSProfile(depth=2000, reliability=ReliabilityPolicy.BEST_EFFORT)
#: lockstep runs at a fraction of real time on this machine; waits on simulated time
#: allow this many wall seconds per simulated second (plus a fixed margin)
WALL_PER_SIM = float(os.environ.get("JOINTCTL_TEST_WALL_PER_SIM", "40"))

Status = dict[str, Any]


@dataclass
class StateSample:
    """One ``joint_states`` message, in the recorder's joint order."""

    wall: float  # monotonic receive time [s]
    stamp: float  # header.stamp [s]
    q: np.ndarray
    dq: np.ndarray
    effort: np.ndarray  # NaN where the driver reports none


@dataclass
class ControlArrays:
    """What ``~/controller_state`` carries: reference, feedback, error, output; each of
    shape (n,) in one sample, (k, n) in a trace."""

    q_d: np.ndarray
    dq_d: np.ndarray
    ddq_d: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    e: np.ndarray
    de: np.ndarray
    tau: np.ndarray


@dataclass
class ControllerSample(ControlArrays):
    """One ``~/controller_state`` message."""

    stamp: float  # [s]
    wall: float  # monotonic receive time [s]
    joint_names: list[str]  # the order of the arrays, as the controller sent it


@dataclass
class LoopTrace(ControlArrays):
    """Controller-state samples over a time span; ``t`` (k,) [s]."""

    t: np.ndarray

    def between(self, t0: float, t1: float = np.inf) -> LoopTrace:
        keep = (self.t >= t0) & (self.t <= t1)
        return LoopTrace(**{f.name: getattr(self, f.name)[keep] for f in fields(self)})


_ARRAYS = [f.name for f in fields(ControlArrays)]


class Recorder:
    """Keeps what the nodes publish, with the wall time of arrival; sends goals and calls.

    Args:
        client: the test's node the subscriptions live on.
        joints: the order joint states are recorded in (mapped by name).
        controller: the controller's node name.
        ns: the namespace of the driver's topics and the controller (``""``: the root).
    """

    def __init__(
        self,
        client: RosClient,
        joints: Sequence[str] = JOINTS,
        controller: str = CONTROLLER,
        ns: str = "",
    ) -> None:
        self.client = client
        self.joints = tuple(joints)
        #: the controller's full node name, the prefix of its own topics and services
        self.controller = f"{ns}/{controller}"
        self.commands_topic = f"{ns}/{COMMANDS}" if ns else COMMANDS
        self.states_topic = f"{ns}/{JOINT_STATES}" if ns else JOINT_STATES
        self.lyapunov: list[float] = []
        self.commands: list[tuple[float, np.ndarray]] = []
        #: the stamp [s] each tagged command answers (jointctl_ros.core.lockstep), in order
        self.answered: list[float] = []
        self.states: list[StateSample] = []
        self.statuses: list[tuple[float, Status]] = []
        self.controller_states: list[ControllerSample] = []
        self._state_order: tuple[list[str], list[int]] | None = None
        self._trajectory_pub: Publisher | None = None

    # ---------------------------------------------------------------- listening
    def _listen(
        self, msg_type: Any, topic: str, callback: Callable[[Any], None], qos: QoSProfile
    ) -> Recorder:
        self.client.read_topic(msg_type, topic, callback, qos)
        return self

    def listen_commands(self) -> Recorder:
        return self._listen(Float64MultiArray, self.commands_topic, self._on_command, RECORD_QOS)

    def listen_states(self, reliable: bool = True) -> Recorder:
        """``joint_states``; ``reliable=False`` also hears a best-effort driver."""
        qos = RECORD_QOS if reliable else SENSOR_QOS
        return self._listen(JointState, self.states_topic, self._on_state, qos)

    def listen_status(self) -> Recorder:
        return self._listen(String, f"{self.controller}/status", self._on_status, LATCHED)

    def listen_controller_state(self) -> Recorder:
        topic = f"{self.controller}/controller_state"
        return self._listen(
            JointTrajectoryControllerState, topic, self._on_controller_state, RECORD_QOS
        )

    def listen_lyapunov(self) -> Recorder:
        """``~/lyapunov``: V of each cycle, published right after its controller_state."""
        topic = f"{self.controller}/lyapunov"
        return self._listen(Float64, topic, self._on_lyapunov, RECORD_QOS)

    def listen_loop(self) -> Recorder:
        """What the whole-loop tests read: controller state, status, the driver's states."""
        return self.listen_controller_state().listen_status().listen_states(reliable=False)

    # ---------------------------------------------------------------- callbacks
    def _on_command(self, msg: Float64MultiArray) -> None:
        self.commands.append((time.monotonic(), np.array(msg.data, dtype=float)))
        stamp = answered_stamp(msg.layout.dim[0].label) if msg.layout.dim else None
        if stamp is not None:
            self.answered.append(stamp)

    def _columns(self, names: Sequence[str]) -> list[int]:
        """Indices of the recorder's joints in an incoming name list (cached per list)."""
        cached = self._state_order
        if cached is not None and cached[0] == list(names):
            return cached[1]
        lookup = {name: i for i, name in enumerate(names)}
        missing = [j for j in self.joints if j not in lookup]
        assert not missing, f"joint_states without {missing}: {list(names)}"
        index = [lookup[j] for j in self.joints]
        self._state_order = (list(names), index)
        return index

    def _on_state(self, msg: JointState) -> None:
        idx = self._columns(msg.name)
        effort = np.asarray(msg.effort, dtype=float)
        self.states.append(
            StateSample(
                time.monotonic(),
                seconds_of(msg.header.stamp),
                np.asarray(msg.position, dtype=float)[idx],
                np.asarray(msg.velocity, dtype=float)[idx],
                effort[idx] if effort.size else np.full(len(idx), np.nan),
            )
        )

    def _on_lyapunov(self, msg: Float64) -> None:
        self.lyapunov.append(msg.data)

    def _on_status(self, msg: String) -> None:
        self.statuses.append((time.monotonic(), json.loads(msg.data)))

    def _on_controller_state(self, msg: JointTrajectoryControllerState) -> None:
        ref, fb, err, out = msg.reference, msg.feedback, msg.error, msg.output
        self.controller_states.append(
            ControllerSample(
                q_d=np.array(ref.positions, dtype=float),
                dq_d=np.array(ref.velocities, dtype=float),
                ddq_d=np.array(ref.accelerations, dtype=float),
                q=np.array(fb.positions, dtype=float),
                dq=np.array(fb.velocities, dtype=float),
                e=np.array(err.positions, dtype=float),
                de=np.array(err.velocities, dtype=float),
                tau=np.array(out.effort, dtype=float),
                stamp=seconds_of(msg.header.stamp),
                wall=time.monotonic(),
                joint_names=list(msg.joint_names),
            )
        )

    # ---------------------------------------------------------------- reading
    @property
    def state_names(self) -> list[str] | None:
        """The joint names of the last ``joint_states``, in the driver's order."""
        return None if self._state_order is None else list(self._state_order[0])

    @property
    def status(self) -> Status:
        """The latest status ({} before the first)."""
        return self.statuses[-1][1] if self.statuses else {}

    @property
    def sim_time(self) -> float:
        """Stamp of the last controller_state received [s]; -1 before any."""
        return self.controller_states[-1].stamp if self.controller_states else -1.0

    def sim_time_at(self, wall: float) -> float:
        """Stamp of the last controller_state received before monotonic time ``wall`` [s]
        (-1 if none): the loop's simulated time when something else arrived."""
        return max((s.stamp for s in list(self.controller_states) if s.wall < wall), default=-1.0)

    def trace(self, t0: float = -np.inf, t1: float = np.inf) -> LoopTrace:
        """The controller_state samples stamped in [t0, t1]."""
        rows = [s for s in list(self.controller_states) if t0 <= s.stamp <= t1]
        if not rows:
            raise AssertionError(f"no controller_state between {t0} and {t1} s")
        arrays = {name: np.vstack([getattr(s, name) for s in rows]) for name in _ARRAYS}
        return LoopTrace(t=np.array([s.stamp for s in rows]), **arrays)

    def joint_states(
        self, t0: float = -np.inf, t1: float = np.inf
    ) -> tuple[np.ndarray, np.ndarray]:
        """Driver-reported (t (k,), q (k, n)) stamped in [t0, t1], in ``joints`` order.

        With a finite ``t1`` it first waits until the recorded states reach it: they come
        from the driver, not the controller, and may trail the controller_state stream.
        """
        if math.isfinite(t1):
            ahead = max(t1 - (self.states[-1].stamp if self.states else 0.0), 0.0)
            with contextlib.suppress(AssertionError):  # a gap: the check below says so
                self.client.wait_for(
                    lambda: bool(self.states) and self.states[-1].stamp >= t1,
                    WALL_PER_SIM * ahead + 10.0,
                    f"joint_states up to {t1:.3f} s",
                )
        rows = [s for s in list(self.states) if t0 <= s.stamp <= t1]
        if not rows:
            raise AssertionError(f"no joint_states between {t0} and {t1} s")
        return np.array([s.stamp for s in rows]), np.vstack([s.q for s in rows])

    def command_array(self, start: int = 0) -> np.ndarray:
        """Recorded commands from index ``start`` as an (m, n) array."""
        n = len(self.joints)
        return np.array([c for _, c in self.commands[start:]], dtype=float).reshape(-1, n)

    def accepted(self) -> int:
        """Goals the controller has accepted so far (from its latest status)."""
        return int(self.status.get("accepted_trajectories", 0))

    # ---------------------------------------------------------------- waiting
    def wait_status(
        self,
        want: str | Callable[[Status], bool],
        timeout: float = 30.0,
        what: str = "",
        since: float = -math.inf,
        latest: bool = True,
    ) -> Status:
        """Wait for the latest status received after ``since`` (monotonic [s]) to have the
        state ``want`` (or to satisfy it); return it. ``latest=False``: the newest status
        that does, of all received since. ``since`` keeps a dead node's latched status from
        answering for its successor."""
        if isinstance(want, str):
            what = what or f"state {want!r}"

        def satisfied(status: Status) -> bool:
            return status.get("state") == want if isinstance(want, str) else want(status)

        def fresh() -> Status | None:
            candidates = self.statuses[-1:] if latest else self.statuses[::-1]
            for received, status in candidates:
                if received <= since:
                    return None
                if satisfied(status):
                    return status
            return None

        return self.client.wait_for(fresh, timeout, f"status {what} (last: {self.status})")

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

    def wait_sim_time(self, t: float, margin: float = 10.0) -> float:
        """Wait until the loop has reached simulated time ``t`` [s]; returns it."""
        ahead = max(t - self.sim_time, 0.0)
        self.client.wait_for(
            lambda: self.sim_time >= t,
            WALL_PER_SIM * ahead + margin,
            f"simulated time {t:.3f} s (at {self.sim_time:.3f} s)",
        )
        return self.sim_time

    # ---------------------------------------------------------------- commanding
    @property
    def trajectory_pub(self) -> Publisher:
        """The publisher of goals (created on first use: most tests send none)."""
        if self._trajectory_pub is None:
            self._trajectory_pub = self.client.node.create_publisher(
                JointTrajectory, f"{self.controller}/joint_trajectory", 10
            )
        return self._trajectory_pub

    def wait_for_subscriber(self, timeout: float = 10.0) -> None:
        pub = self.trajectory_pub
        self.client.wait_for(
            lambda: pub.get_subscription_count() > 0,
            timeout,
            "the controller's joint_trajectory subscription",
        )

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

    def hold(self) -> None:
        reply = self.client.call(Trigger, f"{self.controller}/hold", Trigger.Request())
        assert reply.success, reply.message

    def set_parameters(self, values: Mapping[str, Any]) -> list[SetParametersResult]:
        """SetParameters on the controller; returns the per-parameter results."""
        request = set_parameters_request(values)
        reply = self.client.call(SetParameters, f"{self.controller}/set_parameters", request)
        return list(reply.results)
