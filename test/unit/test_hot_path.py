"""The controller's hot path in process: changes land between cycles, whole."""

from __future__ import annotations

import contextlib
import threading
from typing import Any

import numpy as np
from builtin_interfaces.msg import Duration
from rclpy.context import Context
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from jointctl_ros.core.controller import Controller
from jointctl_ros.core.exceptions import TrajectoryError
from jointctl_ros.core.lockstep import answer_tag
from jointctl_ros.ros.codec import CommandEncoder
from jointctl_ros.ros.stamps import to_time
from test.support.in_process import controller_node
from test.support.messages import encode_joint_state
from test.support.names import HOME, JOINTS, N

STATES = 1500
#: states between two points where the driver lets a change round in
CHECKPOINT = 250
GAIN_SETS = [
    [
        Parameter("law", value="pd_gravity"),
        Parameter("pd_gravity.kp", value=[300.0, 500.0, 100.0, 100.0, 5.0, 3.0, 0.4]),
        Parameter("pd_gravity.kd", value=[30.0, 50.0, 10.0, 10.0, 0.5, 0.3, 0.04]),
    ],
    [
        Parameter("law", value="inverse_dynamics"),
        Parameter("inverse_dynamics.omega", value=15.0),
        Parameter("inverse_dynamics.zeta", value=0.9),
    ],
    [
        Parameter("law", value="pd_gravity"),
        Parameter("pd_gravity.kp", value=[600.0, 900.0, 200.0, 200.0, 6.0, 4.0, 0.5]),
        Parameter("pd_gravity.kd", value=[60.0, 90.0, 20.0, 20.0, 0.6, 0.4, 0.05]),
    ],
]


def goal(k: int) -> JointTrajectory:
    msg = JointTrajectory()
    msg.joint_names = list(JOINTS)
    point = JointTrajectoryPoint()
    point.positions = [h + 0.05 * ((k % 3) - 1) for h in HOME]
    point.time_from_start = Duration(sec=0, nanosec=200_000_000)
    msg.points = [point]
    return msg


def test_changes_land_between_cycles_whole(context: Context) -> None:
    """A driver thread feeds serialized joint states to the node's cycle (``handle_state``,
    the code its loop thread runs) back to back, while this thread hammers it with parameter
    changes (gain sets and law switches, several parameters at once) and goals. Every
    operation on the controller is logged in the order it was applied; replaying that log
    offline on a fresh :class:`Controller` must give every published command bit for bit. A
    change applied in the middle of a cycle (half a gain set, a goal half set) would give a
    command that no whole-change order produces.
    """
    node = controller_node(context)
    log: list[tuple[str, Any]] = []  # appended under the node's lock, in applied order
    ctl = node.controller
    first_config = node.config
    update_state, apply_config, set_trajectory = (
        ctl.update_state,
        ctl.apply_config,
        ctl.set_trajectory,
    )

    def logged_update(stamp: float, state: Any, wall: float | None = None) -> Any:
        # The offline replay below runs update(), with every check.
        log.append(("update", (stamp, state[:N].copy(), state[N:].copy(), wall)))
        return update_state(stamp, state, wall)

    def logged_apply(config: Any, model: Any = None) -> None:
        log.append(("config", config))
        apply_config(config, model)

    def logged_trajectory(traj: Any, now: float | None = None, tolerances: Any = None) -> int:
        log.append(("goal", (traj, tolerances)))
        return set_trajectory(traj, now, tolerances)

    ctl.update_state = logged_update  # type: ignore[method-assign,assignment]
    ctl.apply_config = logged_apply  # type: ignore[method-assign]
    ctl.set_trajectory = logged_trajectory  # type: ignore[method-assign]
    sent: list[bytes] = []
    publish = node._publish_command

    def recording(raw: bytes) -> None:
        sent.append(raw)
        publish(raw)

    node._publish_command = recording
    rng = np.random.default_rng(3)
    states = [
        encode_joint_state(
            1 + i // 1000,
            (i % 1000) * 1_000_000,
            list(JOINTS),
            np.asarray(HOME) + rng.normal(0.0, 0.02, N),
            rng.normal(0.0, 0.1, N),
        )
        for i in range(STATES)
    ]
    done = threading.Event()
    rounds = threading.Condition()
    changes = 0

    def drive() -> None:
        # Full rate, but every CHECKPOINT states the driver waits for one more change
        # round: on a busy machine the GIL could otherwise let all states run between two
        # rounds, and the test would check nothing.
        try:
            seen = 0
            for i, raw in enumerate(states[1:], 1):
                node.handle_state(raw)
                if i % CHECKPOINT == 0:
                    with rounds:
                        rounds.wait_for(lambda: changes > seen, 30.0)  # noqa: B023
                        seen = changes
        finally:
            done.set()

    try:
        node.handle_state(states[0])  # a state first: goals need one
        driver = threading.Thread(target=drive, name="driver")
        driver.start()
        while not done.is_set():
            result = node.set_parameters_atomically(GAIN_SETS[changes % len(GAIN_SETS)])
            assert result.successful, result.reason
            node._on_trajectory(goal(changes))
            with rounds:
                changes += 1
                rounds.notify_all()
        driver.join(60.0)
        assert not driver.is_alive()
    finally:
        node.destroy_node()

    assert changes >= 3, f"only {changes} change rounds while {STATES} states ran"
    # Offline: the same operations in the same order, on a fresh controller.
    reference = Controller(first_config, node.model)
    expected: list[bytes] = []
    encoder = CommandEncoder(N)
    for kind, item in log:
        if kind == "config":
            reference.apply_config(item)
        elif kind == "goal":
            traj, tolerances = item
            with contextlib.suppress(TrajectoryError):
                reference.set_trajectory(traj, None, tolerances)
        else:
            stamp, q, dq, wall = item
            tau = reference.update(stamp, q, dq, wall)
            if tau is not None:
                t = to_time(stamp)
                expected.append(encoder.encode(tau, answer_tag(t.sec, t.nanosec)))
    assert len(sent) == len(expected) == STATES
    mismatched = [i for i, (a, b) in enumerate(zip(sent, expected, strict=True)) if a != b]
    assert not mismatched, (
        f"{len(mismatched)} command(s) differ from the replay, first #{mismatched[0]}: "
        f"{deserialize_message(sent[mismatched[0]], Float64MultiArray).data} vs "
        f"{deserialize_message(expected[mismatched[0]], Float64MultiArray).data}"
    )
    assert len({raw[-8 * N :] for raw in sent}) > STATES // 2  # the commands did vary


def test_the_goal_monitor_ticks_only_while_a_goal_is_to_report(context: Context) -> None:
    """An idle controller's executor has no 20 Hz timer to serve (each of its wake-ups
    competes with the joint-state loop): the action monitor runs from a goal's start
    until its end is reported, and staleness is judged in the loop thread."""
    node = controller_node(context)
    action = node.trajectory_action
    try:
        ticking = [t.timer_period_ns for t in node.timers if not t.is_canceled()]
        assert ticking == [1_000_000_000]  # the status and diagnostics timer only
        zeros = np.zeros(N)

        def state(i: int) -> bytes:
            return encode_joint_state(1, i * 1_000_000, list(JOINTS), np.asarray(HOME), zeros)

        assert node.handle_state(state(0))
        node._on_trajectory(goal(1))  # 0.2 s to HOME, where the arm is
        assert not action._timer.is_canceled()
        goal_id = node.controller.goal_id
        for i in range(1, 400):  # 0.4 s of states: past the goal's end
            assert node.handle_state(state(i))
        outcome = node.controller.outcome(goal_id)
        assert outcome is not None and outcome.succeeded, outcome
        action._on_tick()  # reports the end ...
        assert action._timer.is_canceled()  # ... and stops
        assert node._last_status[1] == "running" and "succeeded" in node._last_status[-1]
    finally:
        node.destroy_node()


def test_the_cycle_yields_the_cpu_between_the_command_and_the_observers(
    context: Context,
    monkeypatch: Any,
) -> None:
    """Per state: the command is published, then the CPU is offered to what the publish
    woke (the driver waiting for it), and only then ``~/controller_state`` is sent; a
    refused state neither publishes nor yields."""
    node = controller_node(context)
    events: list[str] = []
    monkeypatch.setattr("jointctl_ros.ros.wait_loop.yield_cpu", lambda: events.append("yield"))
    monkeypatch.setattr(node, "_publish_command", lambda raw: events.append("command"))
    monkeypatch.setattr(
        node, "_publish_controller_state_raw", lambda raw: events.append("controller_state")
    )
    try:
        zeros = np.zeros(N)
        every = node.config.state_decimation
        assert every >= 1
        for i in range(every):
            raw = encode_joint_state(1, i * 1_000_000, list(JOINTS), np.asarray(HOME), zeros)
            assert node.handle_state(raw)
        assert events == ["command", "yield"] * (every - 1) + [
            "command",
            "yield",
            "controller_state",
        ]
        events.clear()
        stale = encode_joint_state(0, 0, list(JOINTS), np.asarray(HOME), zeros)  # out of order
        assert not node.handle_state(stale)
        assert events == []
    finally:
        node.destroy_node()
