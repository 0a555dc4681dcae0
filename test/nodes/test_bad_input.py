"""Bad input to the real controller and bridge processes: refused with a clear, throttled
log line naming the problem, the node running on, nothing non-finite commanded."""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import GetParameters
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from jointctl_ros.ros.stamps import to_time
from test.support.client import RosClient
from test.support.commands import bridge_cmd, controller_cmd
from test.support.driver import FakeDriver, driven_controller
from test.support.loop import trajectory_point
from test.support.models import iiwa
from test.support.names import COMMANDS, CONTROLLER, HOME, JOINTS, N
from test.support.processes import (
    assert_no_traceback,
    lines_matching,
    managed,
    run_to_exit,
    wait_output,
)
from test.support.recorder import RECORD_QOS, Commander, TopicRecorder, record_topics

# The test itself plays the other side: the driver (joint states) for the controller, the
# controller (torque commands) for the bridge.

# ====================================================================== joint states
# (name, how the bad message differs from a good one, what its log line must contain)
BadState = tuple[str, Callable[[FakeDriver], JointState], tuple[str, ...]]


def _with(driver: FakeDriver, **changes: Any) -> JointState:
    msg = driver.message()
    for key, value in changes.items():
        if key == "stamp":
            msg.header.stamp = to_time(value)
        else:
            setattr(msg, key, value)
    return msg


def _nan_position(d: FakeDriver) -> JointState:
    q = list(HOME)
    q[2] = math.nan
    return _with(d, position=q)


def _inf_velocity(d: FakeDriver) -> JointState:
    dq = [0.0] * N
    dq[5] = math.inf
    return _with(d, velocity=dq)


BAD_STATES: list[BadState] = [
    ("NaN position", _nan_position, (JOINTS[2], r"finite|nan")),
    ("Inf velocity", _inf_velocity, (JOINTS[5], r"finite|inf")),
    ("short position array", lambda d: _with(d, position=list(HOME[:6])), (r"position", r"\b6\b")),
    ("short velocity array", lambda d: _with(d, velocity=[0.0] * 3), (r"velocit", r"\b3\b")),
    (
        "missing joint",
        lambda d: d.message(names=JOINTS[:6], position=HOME[:6]),
        (JOINTS[6], r"missing"),
    ),
    (
        "unknown joint instead of a controlled one",
        lambda d: d.message(names=(*JOINTS[:6], "gripper_joint"), position=HOME),
        (JOINTS[6], r"missing"),
    ),
    (
        "duplicate joint name",
        lambda d: d.message(names=(*JOINTS, JOINTS[0]), position=(*HOME, 0.0)),
        (r"twice|duplicate|more than once",),
    ),
    (
        "empty arrays",
        lambda d: d.message(names=(), position=()),
        (r"missing|empty", JOINTS[0]),
    ),
    ("repeated stamp", lambda d: _with(d, stamp=d.t - d.dt), (r"stamp", r"repeated|same")),
    ("stamp out of order", lambda d: _with(d, stamp=d.t - 0.5), (r"stamp", r"order|before|older")),
]
# Bad states per burst: fewer than the controller's reliable keep-last depth (10), so
# none is dropped by the middleware and every one must be counted as rejected.
BURST = 8


def _rejection_lines(text: str) -> list[str]:
    return lines_matching(text, r"joint_states|stamp|rejected")


def test_bad_joint_states_are_rejected_and_logged(ros_domain: int) -> None:
    with driven_controller(ros_domain) as (ctl, rec, driver):
        driver.prime()
        driver.drain()
        sent_bad = 0
        log_start = len(ctl.output())
        for name, make_bad, patterns in BAD_STATES:
            since = len(ctl.output())
            logged = False
            # Bursts of BURST bad states, each followed by a good one that must be the only
            # one answered. The log is throttled (possibly across problems): keep sending
            # until this problem's line shows.
            for burst in range(12):
                before = len(rec.commands)
                for _ in range(BURST):
                    driver.publish(make_bad(driver))
                sent_bad += BURST
                driver.step()  # answered in order, after the bad ones
                assert len(rec.commands) == before + 1, (
                    f"{name}: {len(rec.commands) - before - 1} command(s) for rejected states"
                )
                text = ctl.output()[since:]
                logged = any(
                    all(lines_matching(line, p) for p in patterns) for line in text.splitlines()
                )
                if logged and burst >= 2:
                    break
                if not logged and burst >= 2:
                    with contextlib.suppress(AssertionError):
                        wait_output(ctl, patterns[0], timeout=0.5, since=since)
            assert logged, (
                f"{name}: no log line matching all of {patterns}:\n{ctl.output()[since:]}"
            )

        # Extra (uncontrolled) joints and another order are fine: one command per state.
        # Each waits for its answer: a state still unread when the next arrives is skipped
        # (the controller answers the newest), which is not what is tested here.
        before = len(rec.commands)
        for i, (names, q) in enumerate(
            (
                ((*JOINTS, "gripper_joint"), (*HOME, 0.01)),
                (tuple(reversed(JOINTS)), tuple(reversed(HOME))),
            )
        ):
            driver.publish(driver.message(names=names, position=q))
            driver.t += driver.dt
            rec.wait_commands(before + i + 1, 5.0)
        # The same pose in another order gives the same torque as in the controller's order.
        assert np.allclose(rec.commands[-1][1], rec.commands[-2][1], atol=1e-6)

        # Bad states are counted. Bursts stay below the subscription depth, yet on a
        # loaded machine the middleware may still drop some, so only bounds are exact.
        status = rec.wait_status(
            lambda s: s.get("rejected_states", 0) >= len(BAD_STATES),
            5.0,
            f"rejected_states >= {len(BAD_STATES)}",
        )
        assert status["rejected_states"] <= sent_bad, status
        assert status["state"] == "running", status
        commands = rec.command_array()
        assert np.all(np.isfinite(commands)), "a non-finite torque was commanded"
        rejected_lines = _rejection_lines(ctl.output()[log_start:])
        print(
            f"\n{sent_bad} bad joint states sent, {status['rejected_states']} counted as "
            f"rejected, {len(rejected_lines)} log lines, "
            f"{len(commands)} commands, all finite"
        )
        assert len(rejected_lines) <= sent_bad / 5, "rejections are not throttled"
        assert ctl.alive()
        assert_no_traceback(ctl)


# ====================================================================== trajectories
def _traj(
    points: list[JointTrajectoryPoint], names: tuple[str, ...] = JOINTS, stamp: float = 0.0
) -> JointTrajectory:
    msg = JointTrajectory()
    msg.header.stamp = to_time(stamp)
    msg.joint_names = list(names)
    msg.points = points
    return msg


def _goal(delta: float) -> list[float]:
    """HOME with joint 1 moved by ``delta``."""
    q = list(HOME)
    q[0] += delta
    return q


UPPER = float(iiwa().position_upper[1])
VMAX = float(iiwa().velocity_limit[0])


def bad_trajectories(now: float) -> list[tuple[str, JointTrajectory, str]]:
    """(what, message, pattern its log line must contain); each would move joint 1 to
    HOME − 1 rad, the opposite way from the good trajectory."""
    away = _goal(-1.0)
    beyond = list(away)
    beyond[1] = UPPER + 0.1
    nan = list(away)
    nan[3] = math.nan
    return [
        ("no points", _traj([]), r"no points|empty"),
        ("no joint names", _traj([trajectory_point(1.0, [])], names=()), r"joint"),
        (
            "non-increasing times",
            _traj([trajectory_point(1.0, away), trajectory_point(1.0, away)]),
            r"increas",
        ),
        ("NaN position", _traj([trajectory_point(1.0, nan)]), r"finite|nan"),
        ("wrong length", _traj([trajectory_point(1.0, away[:5])]), r"\b5\b"),
        (
            "unknown joint",
            _traj([trajectory_point(1.0, away)], names=(*JOINTS[:6], "elbow_of_another_robot")),
            r"elbow_of_another_robot",
        ),
        ("position beyond the URDF limit", _traj([trajectory_point(1.0, beyond)]), JOINTS[1]),
        (
            "velocity beyond the limit",
            _traj([trajectory_point(1.0, away, [VMAX * 1.5] + [0.0] * (N - 1))]),
            r"velocity",
        ),
        ("stamp in the past", _traj([trajectory_point(0.5, away)], stamp=now - 2.0), r"past"),
    ]


def test_bad_trajectories_are_rejected_and_motion_continues(ros_domain: int) -> None:
    with driven_controller(ros_domain) as (ctl, rec, driver):
        client = rec.client
        rec.listen_controller_state()
        traj_pub = client.node.create_publisher(
            JointTrajectory, f"/{CONTROLLER}/joint_trajectory", RECORD_QOS
        )
        client.wait_for(lambda: traj_pub.get_subscription_count() > 0, 10.0, "trajectory sub")
        driver.prime()
        driver.drain()
        for _ in range(5):
            driver.step()
        # The good motion: joint 1 from HOME to HOME + 0.4 rad in 1 s (the test's driver
        # keeps the measured pose at HOME; max_tracking_error 0.5 rad is not reached).
        traj_pub.publish(_traj([trajectory_point(1.0, _goal(0.4))]))
        rec.wait_status(lambda s: s.get("rejected_trajectories") == 0, 5.0, "no rejection")
        start_stamp = driver.t
        _drive_until(driver, lambda: _moving(rec))

        bad = bad_trajectories(now=driver.t)
        offsets = []  # where the controller's output stood when each bad goal was sent
        for k, (what, msg, _pattern) in enumerate(bad, start=1):
            offsets.append(len(ctl.output()))
            traj_pub.publish(msg)

            # The log line is written before the status that counts the rejection.
            def counted(s: dict[str, Any], k: int = k) -> bool:
                return int(s.get("rejected_trajectories", 0)) >= k

            status = rec.wait_status(
                counted,
                5.0,
                f"{what} rejected (rejected_trajectories={k})",
            )
            assert status["rejected_trajectories"] == k, f"{what}: {status}"
            for _ in range(20):  # time goes on between the bad goals
                driver.step()
        offsets.append(len(ctl.output()))
        output = ctl.output()
        unlogged = [
            f"{what}: no line /{pattern}/ in {output[a:b]!r}"
            for (what, _msg, pattern), a, b in zip(bad, offsets, offsets[1:], strict=False)
            if not any(
                lines_matching(line, pattern) and lines_matching(line, r"reject")
                for line in output[a:b].splitlines()
            )
        ]

        # The good motion runs to its end untouched by the rejected goals.
        while driver.t < start_stamp + 1.2:
            driver.step()
        rec.client.wait_for(
            lambda: (
                rec.controller_states and rec.controller_states[-1].q_d[0] > HOME[0] + 0.4 - 1e-6
            ),
            5.0,
            "the good goal",
        )
        q_d1 = np.array([s.q_d[0] for s in rec.controller_states])
        assert q_d1.min() >= HOME[0] - 1e-9, "a rejected goal moved the reference"
        assert np.all(np.diff(q_d1) >= -1e-9), "the good motion was disturbed"
        assert abs(q_d1[-1] - (HOME[0] + 0.4)) < 1e-6
        assert np.all(np.isfinite(rec.command_array()))
        print(f"\n{len(bad)} bad trajectories rejected; the good one reached its goal")
        assert ctl.alive()
        assert_no_traceback(ctl)
        # Each refused goal says why, also when another was refused just before.
        assert not unlogged, "rejected trajectories without their log line:\n" + "\n".join(unlogged)


def _moving(rec: TopicRecorder) -> bool:
    return bool(rec.controller_states) and rec.controller_states[-1].q_d[0] > HOME[0] + 1e-6


def _drive_until(driver: FakeDriver, done: Callable[[], bool]) -> None:
    """Step the fake driver until ``done()`` (at most 2000 states)."""
    for _ in range(2000):
        if done():
            return
        driver.step()
    raise AssertionError("condition not reached within 2000 states")


# ====================================================================== parameters
BAD_PARAMETERS: list[tuple[str, Any, str]] = [
    ("law", "sliding_mode", r"law"),
    ("pd_gravity.kp", -1.0, r"kp"),
    ("pd_gravity.kd", 0.0, r"kd"),
    ("pd_gravity.kp", math.nan, r"kp"),
    ("inverse_dynamics.omega", [20.0, 20.0, math.nan, 20.0, 20.0, 20.0, 20.0], r"omega"),
    ("inverse_dynamics.zeta", [1.0, 1.0, 1.0], r"zeta|7|3"),
    ("impedance.stiffness", [-5.0] * N, r"stiffness"),
    ("impedance.inertia", 0.0, r"inertia"),
    ("inverse_dynamics.omega", math.inf, r"omega"),
]


def test_bad_parameters_are_refused_with_a_reason(ros_domain: int) -> None:
    with driven_controller(ros_domain) as (ctl, rec, driver):
        driver.prime()
        driver.drain()
        commander = Commander(rec)
        law = rec.wait_status(lambda s: "law" in s, 5.0, "law")["law"]
        before = driver.step()
        for name, value, pattern in BAD_PARAMETERS:
            result = commander.set_parameters({name: value})[0]
            assert not result.successful, f"{name}={value} was accepted"
            assert lines_matching(result.reason, pattern), f"{name}: reason {result.reason!r}"
            # Unaffected: same law, same torque for the same state.
            assert np.allclose(driver.step(), before, atol=1e-9), f"{name} changed the output"
        get = GetParameters.Request(names=["law", "pd_gravity.kp"])
        values = rec.client.call(GetParameters, f"/{CONTROLLER}/get_parameters", get).values
        assert values[0].string_value == law
        assert rec.wait_status(lambda s: "law" in s, 5.0, "law")["law"] == law
        # A valid change goes through (so the refusals above were about the values).
        assert commander.set_parameters({"pd_gravity.kp": [50.0] * N})[0].successful
        assert ctl.alive()
        assert_no_traceback(ctl)


# ====================================================================== bridge commands
def test_bad_commands_to_the_bridge(ros_domain: int) -> None:
    limit = np.asarray(iiwa().effort_limit)
    with (
        # 60 rejected sends, each stepped by the lockstep timer (lockstep_timeout 0.1 s):
        # the command timeout must outlast them, or 'brake' replaces the kept command.
        managed(bridge_cmd(command_timeout=30.0), ros_domain, "bridge") as bridge,
        RosClient(ros_domain) as client,
    ):
        rec = record_topics(client).listen_states()
        diagnostics: list[DiagnosticArray] = []
        client.node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
        pub = client.node.create_publisher(Float64MultiArray, COMMANDS, RECORD_QOS)
        client.wait_for(lambda: pub.get_subscription_count() > 0, 20.0, "bridge command sub")
        rec.wait_states(1, 10.0)

        def apply(data: list[float], expected: list[float] | np.ndarray) -> int:
            """Publish a valid command; return the index of the first state showing it.

            Which state is the first stepped with it is not known here (the lockstep timer
            may step with the previous command before the bridge reads this one), so the
            test waits for it; every state in between shows the previous command."""
            count = len(rec.states)
            pub.publish(Float64MultiArray(data=data))
            return client.wait_for(
                lambda: next(
                    (
                        i
                        for i in range(count, len(rec.states))
                        if np.allclose(rec.states[i].effort, expected)
                    ),
                    None,
                ),
                5.0,
                f"a state with effort {expected}",
            )

        good = [10.0, -20.0, 5.0, 8.0, -1.0, 2.0, 0.5]
        apply(good, good)
        huge = [1e12, -1e300, 400.0, -301.0, 1.0, 1.0, 1.0]
        apply(huge, np.clip(huge, -limit, limit))
        start = apply(good, good)
        bad = {
            "NaN": [math.nan, *good[1:]],
            "Inf": [*good[:4], math.inf, *good[5:]],
            "-Inf": [*good[:6], -math.inf],
            "too short": good[:3],
            "empty": [],
            "too long": [*good, 0.0],
        }
        since = len(bridge.output())
        began = time.monotonic()
        for data in bad.values():
            for _ in range(10):
                count = len(rec.states)
                pub.publish(Float64MultiArray(data=data))
                rec.wait_states(count + 1, 5.0)  # the lockstep timer steps with the kept command
        # One writer, reliable: the bridge reads the rejected commands before this one.
        after = [x + 1.0 for x in good]
        end = apply(after, after)
        kept = np.array([s.effort for s in rec.states[start:end]])
        assert len(kept) >= 60, len(kept)
        for i, effort in enumerate(kept):
            assert np.allclose(effort, good), f"state {start + i}: applied {effort}"
        text = bridge.output()[since:]
        assert lines_matching(text, rf"non-finite.*{JOINTS[0]}"), text
        assert lines_matching(text, r"3 values, expected 7"), text
        # Throttled to one line per second at each of the two call sites (wrong length,
        # non-finite), however slowly the machine works through the 60 commands.
        allowed = 2 * (1 + math.ceil(time.monotonic() - began))
        lines = lines_matching(text, r"rejected command")
        assert len(lines) <= allowed, f"not throttled ({allowed} lines allowed):\n" + text
        rejected = 10 * len(bad)
        client.wait_for(
            lambda: any(
                kv.key == "commands_rejected" and int(kv.value) == rejected
                for msg in diagnostics[-1:]
                for status in msg.status
                for kv in status.values
            ),
            5.0,
            f"diagnostics commands_rejected={rejected}",
        )
        efforts = np.array([s.effort for s in rec.states])
        assert np.all(np.isfinite(efforts)) and np.all(np.abs(efforts) <= limit + 1e-9)
        assert bridge.alive()
        assert_no_traceback(bridge)


# ====================================================================== refusing to start
def _bad_urdf(tmp: Path) -> str:
    path = tmp / "broken.urdf"
    path.write_text("<robot name='broken'><link name='base'></robot>")
    return str(path)


CASES: dict[str, Callable[[Path], tuple[dict[str, Any], str]]] = {
    "missing URDF": lambda tmp: ({"urdf_path": str(tmp / "no_such_robot.urdf")}, "no_such_robot"),
    "unparsable URDF": lambda tmp: ({"urdf_path": _bad_urdf(tmp)}, "broken.urdf"),
    "unknown joint": lambda tmp: (
        {"joints": [*JOINTS[:6], "lbr_iiwa_joint_99"]},
        "lbr_iiwa_joint_99",
    ),
}


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("node", ["controller", "sim_bridge"])
def test_refuses_to_start_with_one_clear_line(
    node: str, case: str, ros_domain: int, tmp_path: Path
) -> None:
    params, needle = CASES[case](tmp_path)
    cmd = controller_cmd(**params) if node == "controller" else bridge_cmd(**params)
    code, out = run_to_exit(cmd, ros_domain, node)
    assert code != 0, f"{node} exited 0 on {case}:\n{out}"
    assert "Traceback" not in out, f"{node} printed a traceback on {case}:\n{out}"
    lines = lines_matching(out, needle)
    assert len(lines) == 1, f"{node}: expected one error line naming {needle!r}:\n{out}"
    key = "joints" if case == "unknown joint" else "urdf"
    assert key in lines[0].lower(), f"the line does not name the parameter: {lines[0]}"
    print(f"\n{node} / {case}: exit {code}: {lines[0].strip()}")
