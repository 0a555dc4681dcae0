"""The controller node as a real process; the test plays the driver.

The test publishes joint_states (reversed joint order plus an extra joint), waits for
each command and checks the node's topics, services and parameter handling.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
from rcl_interfaces.srv import SetParameters
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from jointctl_ros.paths import SOURCE_ROOT
from jointctl_ros.ros.parameter_msgs import set_parameters_request
from jointctl_ros.ros.stamps import to_time
from jointctl_ros.tools.processes import node_command, ros_env
from test.support.client import RosClient, ros_client
from test.support.models import iiwa
from test.support.processes import managed

# A namespace of its own too: other test sessions on this machine may share the domain id.
NS = f"/controller_test_{os.getpid()}"
NODE = f"{NS}/joint_space_controller"
JOINTS = list(iiwa().joint_names)
Q0 = np.array([0.1, 0.5, -0.2, -1.2, 0.3, 0.8, 0.2])
#: state_timeout long: SetParameters calls and waits between two states take well over a
#: second on a busy machine, and a stale spell resets the reference to the measured pose;
#: only the staleness test sets a short one
BASE = {"law": "pd_gravity", "max_torque_rate": float("inf"), "state_timeout": 30.0}


@dataclass
class Driver:
    """The test's side of the loop: publishes states, records what the node sends."""

    client: RosClient
    commands: list[np.ndarray] = field(default_factory=list)
    states: list[JointTrajectory] = field(default_factory=list)
    lyapunov: list[float] = field(default_factory=list)
    status: list[dict[str, Any]] = field(default_factory=list)
    tick: int = 0

    def __post_init__(self) -> None:
        node = self.client.node
        self.pub = node.create_publisher(JointState, f"{NS}/joint_states", 10)
        node.create_subscription(
            Float64MultiArray, f"{NS}/effort_controller/commands", self._on_command, 10
        )
        node.create_subscription(
            JointTrajectory, f"{NODE}/controller_state", self.states.append, 10
        )
        node.create_subscription(Float64, f"{NODE}/lyapunov", self._on_lyapunov, 10)
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        node.create_subscription(String, f"{NODE}/status", self._on_status, latched)
        self.client.wait_for(
            lambda: self.pub.get_subscription_count() > 0 and self.status, 20, "controller up"
        )

    def _on_command(self, msg: Float64MultiArray) -> None:
        self.commands.append(np.array(msg.data))

    def _on_lyapunov(self, msg: Float64) -> None:
        self.lyapunov.append(msg.data)

    def _on_status(self, msg: String) -> None:
        self.status.append(json.loads(msg.data))

    def send(
        self, q: np.ndarray, dq: np.ndarray | None = None, stamp: float | None = None, **kw: Any
    ) -> JointState:
        """Publish one state: joints reversed, plus a joint the controller does not know."""
        self.tick += 1
        t = self.tick * 1e-3 if stamp is None else stamp
        dq = np.zeros(7) if dq is None else dq
        msg = JointState()
        msg.header.stamp = to_time(t)
        msg.name = kw.get("names", [*JOINTS[::-1], "gripper_joint"])
        msg.position = kw.get("position", [*q[::-1].tolist(), 0.04])
        msg.velocity = kw.get("velocity", [*dq[::-1].tolist(), 0.0])
        self.pub.publish(msg)
        return msg

    def step(self, q: np.ndarray, dq: np.ndarray | None = None, **kw: Any) -> np.ndarray:
        """Send a state and wait for its command."""
        count = len(self.commands)
        self.send(q, dq, **kw)
        self.client.wait_for(lambda: len(self.commands) > count, 5, "a command")
        return self.commands[-1]

    def status_where(self, predicate: Any, what: str) -> dict[str, Any]:
        return self.client.wait_for(
            lambda: next((s for s in reversed(self.status) if predicate(s)), None), 10, what
        )

    def set_parameters(self, **values: Any) -> Any:
        request = set_parameters_request(values)
        return self.client.call(SetParameters, f"{NODE}/set_parameters", request).results[0]


@contextmanager
def running_controller(domain: int, **params: Any) -> Iterator[tuple[Any, Driver]]:
    with (
        managed(
            node_command("controller", params={**BASE, **params}, namespace=NS),
            domain,
            "controller",
        ) as p,
        ros_client(domain) as client,
    ):
        yield p, Driver(client)


def test_commands_state_topics_faulty_input_and_hold(ros_domain: int) -> None:
    with running_controller(ros_domain, state_decimation=2) as (proc, drv):
        model = iiwa()
        # One command per state, each ≈ g(q) while holding, in the controller's order.
        for _ in range(20):
            command = drv.step(Q0)
            np.testing.assert_allclose(command, model.g(Q0), atol=1e-9)
        # state_decimation = 2: every second command has a controller_state.
        drv.client.wait_for(lambda: len(drv.states) >= 10, 5, "controller_state")
        assert len(drv.commands) == 20 and len(drv.states) == 10

        # controller_state: reference, feedback, error, output of one cycle.
        dq = np.linspace(-0.1, 0.1, 7)
        q = Q0 + 0.01
        drv.step(Q0)  # the 21st command; the 22nd is published with its state
        sent = drv.send(q, dq)
        drv.client.wait_for(
            lambda: drv.states[-1].header.stamp == sent.header.stamp, 5, "this cycle's state"
        )
        msg = drv.states[-1]
        ref, fb, err, out = msg.points
        assert list(msg.joint_names) == JOINTS
        np.testing.assert_allclose(ref.positions, Q0, atol=1e-12)
        np.testing.assert_allclose(ref.velocities, 0.0)
        np.testing.assert_allclose(fb.positions, q)
        np.testing.assert_allclose(fb.velocities, dq)
        np.testing.assert_allclose(err.positions, Q0 - q, atol=1e-12)
        np.testing.assert_allclose(err.velocities, -dq)
        drv.client.wait_for(lambda: len(drv.commands) == 22, 5, "the command")
        np.testing.assert_allclose(out.effort, drv.commands[-1])
        kp, kd = 100.0, 10.0  # the law defaults
        np.testing.assert_allclose(
            drv.commands[-1], model.g(q) + kp * (Q0 - q) - kd * dq, atol=1e-9
        )
        # Lyapunov function of that cycle: ½ q̇ᵀB q̇ + ½ eᵀK_P e.
        expected_v = 0.5 * dq @ model.B(q) @ dq + 0.5 * kp * np.sum((Q0 - q) ** 2)
        drv.client.wait_for(
            lambda: drv.lyapunov and abs(drv.lyapunov[-1] - expected_v) < 1e-9, 5, "V"
        )

        # A missing joint, or NaN: no command, the node alive, the joint named.
        count = len(drv.commands)
        drv.send(Q0, names=[*JOINTS[:6], "gripper_joint"], position=[0.0] * 7, velocity=[0.0] * 7)
        drv.status_where(lambda s: "lbr_iiwa_joint_7" in s["last_rejection"], "missing joint")
        bad = Q0.copy()
        bad[2] = np.nan
        drv.send(bad)
        drv.status_where(
            lambda s: "lbr_iiwa_joint_3" in s["last_rejection"] and "finite" in s["last_rejection"],
            "NaN joint",
        )
        assert len(drv.commands) == count and proc.alive()
        drv.client.wait_for(
            lambda: "lbr_iiwa_joint_7" in proc.output() and "lbr_iiwa_joint_3" in proc.output(),
            5,
            "the error lines",
        )
        # A repeated stamp: refused too; the next good state is answered.
        drv.step(Q0)
        drv.send(Q0, stamp=drv.tick * 1e-3)
        drv.status_where(lambda s: "repeated" in s["last_rejection"], "repeated stamp")
        drv.step(Q0)
        assert len(drv.commands) == count + 2

        # ~/hold: holds the current reference.
        reply = drv.client.call(Trigger, f"{NODE}/hold", Trigger.Request())
        assert reply.success and "reference" in reply.message
        np.testing.assert_allclose(drv.step(Q0), model.g(Q0), atol=1e-9)
        drv.status_where(lambda s: s["rejected_states"] == 3, "the rejection count")


def test_runtime_law_switch_gain_change_and_refusals(ros_domain: int) -> None:
    with running_controller(ros_domain) as (proc, drv):
        model = iiwa()
        drv.step(Q0)
        q = Q0.copy()
        q[0] -= 0.02  # a position error, so the gains show in the torque

        result = drv.set_parameters(**{"pd_gravity.kp": 40.0})
        assert result.successful, result.reason
        np.testing.assert_allclose(drv.step(q), model.g(q) + 40.0 * (Q0 - q), atol=1e-9)

        for name, value, words in [
            ("pd_gravity.kp", -5.0, "pd_gravity.kp: entry 0 must be > 0"),
            ("inverse_dynamics.omega", [1.0, 2.0], "a list of 7 values"),
            ("law", "bang_bang", "law: must be one of"),
            ("max_tracking_error", 0.0, "max_tracking_error"),
        ]:
            result = drv.set_parameters(**{name: value})
            assert not result.successful and words in result.reason, (name, result.reason)
        # Read-only at runtime.
        request = set_parameters_request({"joints": ["a"]})
        reply = drv.client.call(SetParameters, f"{NODE}/set_parameters", request)
        assert not reply.results[0].successful and reply.results[0].reason
        # The refusals changed nothing: still PD with kp = 40.
        np.testing.assert_allclose(drv.step(q), model.g(q) + 40.0 * (Q0 - q), atol=1e-9)

        # A law switch: the reference (Q0) stays, the torque is now inverse dynamics'.
        result = drv.set_parameters(law="inverse_dynamics")
        assert result.successful, result.reason
        drv.status_where(lambda s: s["law"] == "inverse_dynamics", "law in status")
        y = np.zeros(7)
        y[:] = 20.0**2 * (Q0 - q)  # ω = 20 rad/s default, q̇ = q̇_d = 0
        np.testing.assert_allclose(drv.step(q), model.rnea(q, np.zeros(7), y), atol=1e-8)
        assert proc.alive()


def test_fault_stale_and_resume(ros_domain: int) -> None:
    with running_controller(
        ros_domain, max_tracking_error=0.05, fault_damping=1.5, state_timeout=0.4
    ) as (
        proc,
        drv,
    ):
        model = iiwa()
        drv.step(Q0)
        q, dq = Q0 + 0.1, np.full(7, 0.2)
        np.testing.assert_allclose(drv.step(q, dq), model.g(q) - 1.5 * dq, atol=1e-9)
        fault = drv.status_where(lambda s: s["state"] == "fault", "fault")
        assert "max_tracking_error" in fault["fault_reason"]
        reply = drv.client.call(Trigger, f"{NODE}/hold", Trigger.Request())
        assert reply.success and "fault cleared" in reply.message
        np.testing.assert_allclose(drv.step(q), model.g(q), atol=1e-9)  # holds where it is

        # No states for longer than state_timeout: stale; then a restarted driver
        # (its clock back at 0.5 s) is accepted and held where its arm is.
        drv.status_where(lambda s: s["state"] == "stale", "stale")
        q2 = Q0 - 0.1
        np.testing.assert_allclose(drv.step(q2, stamp=0.5), model.g(q2), atol=1e-9)
        drv.status_where(lambda s: s["state"] == "running", "running again")
        assert proc.alive()


def _run(args: list[str], domain: int) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "jointctl_ros.controller_node", *args],
        env=ros_env(domain),
        cwd=SOURCE_ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_help_exits_zero_without_ros(ros_domain: int) -> None:
    done = _run(["--help"], ros_domain)
    assert done.returncode == 0, done.stderr
    assert "pd_gravity.kp" in done.stdout and "state_timeout" in done.stdout


@pytest.mark.parametrize(
    ("params", "words"),
    [
        (["-p", "law:=bang_bang"], "law: must be one of"),
        (["-p", "joints:=[lbr_iiwa_joint_1, nope]"], "'nope' is not a movable joint"),
        (["-p", "urdf_path:=/no/such/robot.urdf"], "urdf_path"),
        (["-p", "state_decimation:=fast"], "state_decimation"),
    ],
)
def test_invalid_startup_config_exits_with_one_clear_line(
    ros_domain: int, params: list[str], words: str
) -> None:
    done = _run(["--ros-args", *params], ros_domain)
    assert done.returncode != 0
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, done.stderr
    assert words in lines[0] and "Traceback" not in done.stderr + done.stdout


def test_sigterm_exits_cleanly(ros_domain: int) -> None:
    with running_controller(ros_domain) as (proc, drv):
        drv.step(Q0)
        proc.proc.terminate()
        code = proc.wait(20)
        assert code == 0, f"exit code {code}: {proc.output()}"
