"""The controller node as a real process; the test plays the driver."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import pytest
from rcl_interfaces.msg import SetParametersResult
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from jointctl_ros.harness.recorder import pair_lyapunov
from jointctl_ros.paths import SOURCE_ROOT
from jointctl_ros.ros.processes import NodeProcess, node_command, ros_env
from jointctl_ros.ros.stamps import seconds_of
from test.support.client import RosClient
from test.support.driver import FakeDriver
from test.support.models import iiwa
from test.support.names import JOINTS, PD_GAINS
from test.support.processes import managed
from test.support.recorder import RECORD_QOS, Commander, ControllerSample, Status, record_topics

# The test publishes joint_states (reversed joint order plus an extra joint), waits for each
# command and checks the node's topics, services and parameter handling.

# A namespace of its own too: other test sessions on this machine may share the domain id.
NS = f"/controller_test_{os.getpid()}"
NODE = f"{NS}/joint_space_controller"
Q0 = np.array([0.1, 0.5, -0.2, -1.2, 0.3, 0.8, 0.2])
#: state_timeout long: SetParameters calls and waits between two states take well over a
#: second on a busy machine, and a stale spell resets the reference to the measured pose;
#: only the staleness test sets a short one
BASE = {"law": "pd_gravity", **PD_GAINS, "max_torque_rate": float("inf"), "state_timeout": 30.0}
KP, KD = PD_GAINS["pd_gravity.kp"], PD_GAINS["pd_gravity.kd"]


@contextmanager
def running_controller(domain: int, **params: Any) -> Iterator[tuple[NodeProcess, FakeDriver]]:
    """The controller in NS; the test's driver publishes the joints reversed, plus a joint
    the controller does not know."""
    with (
        managed(
            node_command("controller", params={**BASE, **params}, namespace=NS),
            domain,
            "controller",
        ) as p,
        RosClient(domain) as client,
    ):
        rec = record_topics(client, ns=NS).listen_commands().listen_status()
        rec.listen_controller_state().listen_lyapunov()
        drv = FakeDriver(client, rec, order=JOINTS[::-1], extra={"gripper_joint": 0.04})
        drv.connect()
        rec.wait_status(lambda s: bool(s), 20.0, "controller up")
        yield p, drv


def status_where(drv: FakeDriver, predicate: Callable[[Status], bool], what: str) -> Status:
    """The newest status that satisfies ``predicate`` (waited for)."""
    return drv.recorder.wait_status(predicate, 10.0, what, latest=False)


def set_parameter(drv: FakeDriver, name: str, value: Any) -> SetParametersResult:
    return Commander(drv.recorder).set_parameters({name: value})[0]


def last_command(drv: FakeDriver) -> np.ndarray:
    return drv.recorder.commands[-1][1]


def test_commands_state_topics_faulty_input_and_hold(ros_domain: int) -> None:
    with running_controller(ros_domain, state_decimation=2) as (proc, drv):
        rec, client = drv.recorder, drv.client
        model = iiwa()
        # One command per state, each ≈ g(q) while holding, in the controller's order.
        for _ in range(20):
            command = drv.step(Q0)
            np.testing.assert_allclose(command, model.g(Q0), atol=1e-9)
        # state_decimation = 2: every second command has a controller_state.
        client.wait_for(lambda: len(rec.controller_states) >= 10, 5, "controller_state")
        assert len(rec.commands) == 20 and len(rec.controller_states) == 10

        # controller_state: reference, feedback, error, output of one cycle.
        dq = np.linspace(-0.1, 0.1, 7)
        q = Q0 + 0.01
        drv.step(Q0)  # the 21st command; the 22nd is published with its state
        state = drv.message(position=q, velocity=dq)
        drv.publish(state)
        drv.t += drv.dt
        sent = seconds_of(state.header.stamp)
        client.wait_for(lambda: rec.controller_states[-1].stamp == sent, 5, "this cycle's state")
        cycle = rec.controller_states[-1]
        assert cycle.joint_names == list(JOINTS)
        # JTC's state message, so rqt_joint_trajectory_controller and plotters read it.
        types = dict(client.node.get_topic_names_and_types())
        assert types[f"{rec.controller}/controller_state"] == [
            "control_msgs/msg/JointTrajectoryControllerState"
        ]
        np.testing.assert_allclose(cycle.q_d, Q0, atol=1e-12)
        np.testing.assert_allclose(cycle.dq_d, 0.0)
        np.testing.assert_allclose(cycle.q, q)
        np.testing.assert_allclose(cycle.dq, dq)
        np.testing.assert_allclose(cycle.e, Q0 - q, atol=1e-12)
        np.testing.assert_allclose(cycle.de, -dq)
        client.wait_for(lambda: len(rec.commands) == 22, 5, "the command")
        np.testing.assert_allclose(cycle.tau, last_command(drv))
        kp, kd = KP, KD
        np.testing.assert_allclose(
            last_command(drv), model.g(q) + kp * (Q0 - q) - kd * dq, atol=1e-9
        )
        # Lyapunov function of that cycle: ½ q̇ᵀB q̇ + ½ eᵀK_P e.
        expected_v = 0.5 * dq @ model.B(q) @ dq + 0.5 * kp * np.sum((Q0 - q) ** 2)
        client.wait_for(lambda: rec.lyapunov and abs(rec.lyapunov[-1] - expected_v) < 1e-9, 5, "V")

        # A missing joint, or NaN: no command, the node alive, the joint named.
        count = len(rec.commands)
        drv.publish(
            drv.message(
                names=[*JOINTS[:6], "gripper_joint"], position=[0.0] * 7, velocity=[0.0] * 7
            )
        )
        drv.t += drv.dt
        status_where(drv, lambda s: "lbr_iiwa_joint_7" in s["last_rejection"], "missing joint")
        bad = Q0.copy()
        bad[2] = np.nan
        drv.publish(drv.message(position=bad))
        drv.t += drv.dt
        status_where(
            drv,
            lambda s: "lbr_iiwa_joint_3" in s["last_rejection"] and "finite" in s["last_rejection"],
            "NaN joint",
        )
        assert len(rec.commands) == count and proc.alive()
        client.wait_for(
            lambda: "lbr_iiwa_joint_7" in proc.output() and "lbr_iiwa_joint_3" in proc.output(),
            5,
            "the error lines",
        )
        # A repeated stamp: refused too; the next good state is answered.
        drv.step(Q0)
        drv.publish(drv.message(position=Q0, stamp=drv.t - drv.dt))
        status_where(drv, lambda s: "repeated" in s["last_rejection"], "repeated stamp")
        drv.step(Q0)
        assert len(rec.commands) == count + 2

        # ~/hold: holds the current reference.
        reply = client.call(Trigger, f"{NODE}/hold", Trigger.Request())
        assert reply.success and "reference" in reply.message
        np.testing.assert_allclose(drv.step(Q0), model.g(Q0), atol=1e-9)
        status_where(drv, lambda s: s["rejected_states"] == 3, "the rejection count")


def test_each_lyapunov_value_is_recorded_with_the_controller_state_of_its_cycle(
    ros_domain: int,
) -> None:
    """Each state answered before the next is sent (every cycle runs), while the
    recorder's two readers take controller_state and ~/lyapunov at their own pace; a law
    without V in the middle. Every V the recorder pairs is the V of the state it is
    paired with: consecutive states differ, so a value filed one cycle off would not
    match."""
    with running_controller(ros_domain) as (_proc, drv):
        rec, client = drv.recorder, drv.client
        model = iiwa()
        kp = KP
        drv.step(Q0)  # the reference holds Q0 from here on

        with_v: set[int] = set()  # stamps [µs] of the cycles whose V must be paired

        def cycles(count: int, v: bool = True) -> None:
            for _ in range(count):
                if v:
                    with_v.add(round(drv.t * 1e6))
                phase = 0.37 * drv.t * 1000
                q = Q0 + 0.02 * np.sin(phase + np.arange(7))
                drv.step(q, 0.05 * np.cos(phase - np.arange(7)))

        cycles(60)
        assert set_parameter(drv, "law", "inverse_dynamics").successful
        status_where(drv, lambda s: s["law"] == "inverse_dynamics", "no V for a while")
        no_v_from = drv.t
        cycles(30, v=False)
        no_v_to = drv.t - drv.dt
        assert set_parameter(drv, "law", "pd_gravity").successful
        status_where(drv, lambda s: s["law"] == "pd_gravity", "V again")
        cycles(60)
        drv.step(Q0)  # a successor for the last cycle with V

        def paired() -> list[tuple[ControllerSample, float]]:
            return pair_lyapunov(list(rec.controller_states), list(rec.lyapunov_samples))

        def missing() -> set[int]:
            return with_v - {round(c.stamp * 1e6) for c, _v in paired()}

        # Either reader may trail the commands: wait for every V.
        client.wait_for(lambda: not missing(), 30, "the V of every cycle")
        pairs = paired()
        for c, v in pairs:
            expected = 0.5 * c.dq @ model.B(c.q) @ c.dq + 0.5 * kp * np.sum(c.e**2)
            assert abs(v - expected) <= 1e-9 * max(expected, 1.0), (c.stamp, v, expected)
            assert not no_v_from - 1e-9 <= c.stamp <= no_v_to + 1e-9, c.stamp
        # Consecutive values differ by far more than that tolerance: a shift would show.
        values = np.array([v for _c, v in pairs])
        assert np.min(np.abs(np.diff(values))) > 1e-6


def test_runtime_law_switch_gain_change_and_refusals(ros_domain: int) -> None:
    with running_controller(ros_domain) as (proc, drv):
        model = iiwa()
        drv.step(Q0)
        q = Q0.copy()
        q[0] -= 0.02  # a position error, so the gains show in the torque

        result = set_parameter(drv, "pd_gravity.kp", 40.0)
        assert result.successful, result.reason
        np.testing.assert_allclose(drv.step(q), model.g(q) + 40.0 * (Q0 - q), atol=1e-9)

        for name, value, words in [
            ("pd_gravity.kp", -5.0, "pd_gravity.kp: entry 0 must be > 0"),
            ("inverse_dynamics.omega", [1.0, 2.0], "a list of 7 values"),
            ("law", "bang_bang", "law: must be one of"),
            ("max_tracking_error", 0.0, "max_tracking_error"),
            # Safety limits may only be tightened at runtime; gains must stay stable.
            ("max_tracking_error", 1.0, "max_tracking_error: may only be lowered at runtime"),
            ("fault_damping", 0.1, "fault_damping: may only be raised at runtime"),
            ("state_timeout", 60.0, "30 s in force, 60 s requested"),
            ("pd_gravity.kd", 10.0, "kd of lbr_iiwa_joint_7 must be < 1.88 (is 10)"),
        ]:
            result = set_parameter(drv, name, value)
            assert not result.successful and words in result.reason, (name, result.reason)
        # Tightening goes through (and a config file at start set the loose values).
        assert set_parameter(drv, "state_timeout", 20.0).successful
        assert set_parameter(drv, "torque_limits", 250.0).successful
        result = set_parameter(drv, "torque_limits", [])
        assert not result.successful and "250 Nm in force, 300 Nm requested" in result.reason
        # Read-only at runtime.
        result = set_parameter(drv, "joints", ["a"])
        assert not result.successful and result.reason
        # The refusals changed nothing: still PD with kp = 40.
        np.testing.assert_allclose(drv.step(q), model.g(q) + 40.0 * (Q0 - q), atol=1e-9)

        # A law switch: the reference (Q0) stays, the torque is now inverse dynamics'.
        result = set_parameter(drv, "law", "inverse_dynamics")
        assert result.successful, result.reason
        status_where(drv, lambda s: s["law"] == "inverse_dynamics", "law in status")
        y = np.zeros(7)
        y[:] = 20.0**2 * (Q0 - q)  # ω = 20 rad/s default, q̇ = q̇_d = 0
        np.testing.assert_allclose(drv.step(q), model.rnea(q, np.zeros(7), y), atol=1e-8)
        assert proc.alive()


def test_fault_stale_and_resume(ros_domain: int) -> None:
    with running_controller(
        ros_domain, max_tracking_error=0.05, fault_damping=1.5, state_timeout=0.4
    ) as (proc, drv):
        model = iiwa()
        drv.step(Q0)
        q, dq = Q0 + 0.1, np.full(7, 0.2)
        np.testing.assert_allclose(drv.step(q, dq), model.g(q) - 1.5 * dq, atol=1e-9)
        fault = status_where(drv, lambda s: s["state"] == "fault", "fault")
        assert "max_tracking_error" in fault["fault_reason"]
        reply = drv.client.call(Trigger, f"{NODE}/hold", Trigger.Request())
        assert reply.success and "fault cleared" in reply.message
        np.testing.assert_allclose(drv.step(q), model.g(q), atol=1e-9)  # holds where it is

        # No states for longer than state_timeout: stale; then a restarted driver
        # (its clock back at 0.5 s, before every stamp so far) is accepted and held where
        # its arm is.
        status_where(drv, lambda s: s["state"] == "stale", "stale")
        q2 = Q0 - 0.1
        np.testing.assert_allclose(drv.step(q2, stamp=0.5), model.g(q2), atol=1e-9)
        status_where(drv, lambda s: s["state"] == "running", "running again")
        assert proc.alive()


def test_a_state_stamped_far_ahead_is_refused_and_the_commands_go_on(ros_domain: int) -> None:
    """Anyone may publish on joint_states: one state stamped 1000 s ahead gets no command,
    and every real state after it is answered as before (it does not become the newest)."""
    with running_controller(ros_domain) as (proc, drv):
        rec, client = drv.recorder, drv.client
        intruder = client.node.create_publisher(JointState, rec.states_topic, RECORD_QOS)
        client.wait_for(lambda: intruder.get_subscription_count() > 0, 10, "intruder matched")
        for _ in range(20):
            drv.step(Q0)
        before = len(rec.commands)
        intruder.publish(drv.message(position=Q0 + 0.3, stamp=drv.t + 1000.0))
        refused = status_where(
            drv, lambda s: "max_state_future" in s["last_rejection"], "the future state refused"
        )
        assert f"stamp {drv.t + 1000.0:.9f} s" in refused["last_rejection"]
        assert "ahead of the state stream" in refused["last_rejection"]
        assert refused["rejected_states"] == 1
        assert len(rec.commands) == before, "the future state was answered"
        # The real states right after it: each answered at once, holding Q0.
        gaps = []
        for _ in range(200):
            sent = time.monotonic()
            np.testing.assert_allclose(drv.step(Q0, timeout=5.0), iiwa().g(Q0), atol=1e-9)
            gaps.append(time.monotonic() - sent)
        assert len(rec.commands) == before + 200
        assert rec.answered[-1] == pytest.approx(drv.t - drv.dt, abs=1e-9)
        final = status_where(drv, lambda s: s["state"] == "running", "still running")
        assert final["rejected_states"] == 1, final
        print(f"\nafter the future state: 200 answers, slowest {max(gaps) * 1e3:.1f} ms")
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


# ---------------------------------------------------------------------- friction, q̇ filter
FRICTION_FC = np.array([1.0, 1.0, 0.5, 0.5, 0.2, 0.2, 0.1])  # [Nm]
FRICTION_FV = 0.3  # [Nm·s/rad]
FRICTION_EPS = 0.5  # [rad/s]: wide, so the tanh is far from its ±1 and a wrong v would show
FILTER_CUTOFF = 20.0  # [Hz]
FILTER_DQ = np.linspace(-0.4, 0.4, 7)  # the measured q̇ [rad/s], constant


def test_filtered_velocity_reaches_the_d_term_and_friction(ros_domain: int) -> None:
    params = {"velocity_filter.cutoff": FILTER_CUTOFF, "friction.velocity_source": "measured"}
    with running_controller(ros_domain, **params) as (proc, drv):
        g = iiwa().g(Q0)
        np.testing.assert_allclose(drv.step(Q0), g, atol=1e-9)  # holds Q0, y = 0
        for name, value in (
            ("friction.coulomb", FRICTION_FC.tolist()),
            ("friction.viscous", FRICTION_FV),
            ("friction.epsilon", FRICTION_EPS),
            ("friction.enabled", True),
        ):
            result = set_parameter(drv, name, value)
            assert result.successful, (name, result.reason)
        a = math.exp(-2.0 * math.pi * FILTER_CUTOFF * drv.dt)
        for k in range(1, 11):
            y = FILTER_DQ * (1.0 - a**k)  # the low-pass of a step from 0, at 1 ms
            tau_f = FRICTION_FC * np.tanh(y / FRICTION_EPS) + FRICTION_FV * y
            np.testing.assert_allclose(drv.step(Q0, FILTER_DQ), g - KD * y + tau_f, atol=1e-9)
        result = set_parameter(drv, "friction.velocity_source", "encoder")
        assert not result.successful and "friction.velocity_source" in result.reason
        assert set_parameter(drv, "friction.enabled", False).successful
        y = FILTER_DQ * (1.0 - a**11)
        np.testing.assert_allclose(drv.step(Q0, FILTER_DQ), g - KD * y, atol=1e-9)
        assert proc.alive()
