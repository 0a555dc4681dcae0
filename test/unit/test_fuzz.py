"""Fuzzing the nodes' subscription callbacks in process with hypothesis-generated messages:
no exception escapes, nothing non-finite is published, memory stays bounded."""

from __future__ import annotations

import math
import tracemalloc
from collections.abc import Callable
from typing import Any

import numpy as np
from builtin_interfaces.msg import Duration, Time
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.context import Context
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from jointctl_ros.controller_node import JointSpaceController
from jointctl_ros.ros.stamps import to_time
from sim_bridge.node import SimBridge
from sim_bridge.stepping import COMMAND
from test.support.in_process import bridge_node, controller_node
from test.support.models import iiwa
from test.support.names import HOME, JOINTS, N

# The node objects are built in this process, in a private context and domain, and the
# messages go straight into their callbacks, thousands of them per test.

LIMIT = np.asarray(iiwa().effort_limit)
FUZZ = settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    database=None,  # examples are cheap to regenerate; keep no state between runs
)

# ---------------------------------------------------------------------- strategies
nasty_floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e300, -1e300, 5e-324, math.nan, math.inf, -math.inf]),
    st.floats(-4.0, 4.0),
)
float_lists = st.lists(nasty_floats, max_size=2 * N)
names = st.lists(st.sampled_from([*JOINTS, "gripper", "", "LBR_IIWA_JOINT_1"]), max_size=2 * N)
times = st.builds(Time, sec=st.integers(-(2**31), 2**31 - 1), nanosec=st.integers(0, 2**32 - 1))


@st.composite
def joint_states(draw: st.DrawFn) -> tuple[JointState, bool]:
    """(message, in_order): anything from garbage to a well-formed state with extreme
    values in any joint order; ``in_order`` asks the test to give it the next stamp, so
    that such states are accepted and reach the control law."""
    msg = JointState()
    in_order = draw(st.booleans())
    if in_order:
        msg.name = list(draw(st.permutations(JOINTS)))
        msg.position = draw(st.lists(nasty_floats, min_size=N, max_size=N))
        msg.velocity = draw(st.lists(nasty_floats, min_size=N, max_size=N))
    else:
        msg.name = draw(names)
        msg.position = draw(float_lists)
        msg.velocity = draw(float_lists)
        msg.header.stamp = draw(times)
    msg.effort = draw(float_lists)
    return msg, in_order


@st.composite
def trajectories(draw: st.DrawFn) -> JointTrajectory:
    msg = JointTrajectory()
    msg.header.stamp = draw(times)
    msg.joint_names = draw(st.one_of(names, st.permutations(JOINTS).map(list)))
    m = len(msg.joint_names)
    for _ in range(draw(st.integers(0, 4))):
        p = JointTrajectoryPoint()
        size = st.one_of(st.just(m), st.integers(0, 2 * N))
        p.positions = draw(
            st.one_of(
                st.lists(nasty_floats, min_size=m, max_size=m),
                st.lists(nasty_floats, max_size=2 * N),
            )
        )
        p.velocities = draw(st.lists(nasty_floats, max_size=draw(size)))
        p.accelerations = draw(st.lists(nasty_floats, max_size=draw(size)))
        p.time_from_start = Duration(
            sec=draw(st.integers(-(2**31), 2**31 - 1)), nanosec=draw(st.integers(0, 2**32 - 1))
        )
        msg.points.append(p)
    return msg


# ---------------------------------------------------------------------- in-process nodes
#: topics the nodes publish as CDR bytes from their loop threads: the publishing attribute
RAW_PUBLISHED = {
    "/effort_controller/commands": ("_publish_command", Float64MultiArray),
    "/joint_states": ("_publish_state_bytes", JointState),
}


def capture(node: Node, topic: str) -> list[Any]:
    """Record every message ``node`` publishes on ``topic`` (the publisher is wrapped)."""
    sent: list[Any] = []
    if topic in RAW_PUBLISHED:
        attribute, msg_type = RAW_PUBLISHED[topic]
        publish_raw = getattr(node, attribute)

        def recording_raw(raw: bytes) -> None:
            sent.append(deserialize_message(raw, msg_type))
            publish_raw(raw)

        setattr(node, attribute, recording_raw)
        return sent
    pub = next(p for p in node.publishers if p.topic_name == topic)
    publish = pub.publish

    def recording(msg: Any) -> None:
        sent.append(msg)
        publish(msg)

    pub.publish = recording  # type: ignore[method-assign]
    return sent


def bridge_command(node: SimBridge, raw: bytes) -> None:
    """One serialized command as the bridge's lockstep loop takes it: offered, and a step
    when it is the answer (the loop's own thread waits meanwhile: a long lockstep_timeout)."""
    with node._lock:
        if node._offer(raw) and not node._closing:
            node._step(COMMAND)


def callback(node: Node, topic: str) -> Callable[[Any], object]:
    """The node's handler of ``topic``; the loop threads' byte handlers take the message
    serialized, as they receive it."""
    if isinstance(node, JointSpaceController) and topic == "/joint_states":
        return lambda msg: node.handle_state(serialize_message(msg))
    if isinstance(node, SimBridge) and topic == "/effort_controller/commands":
        return lambda msg: bridge_command(node, serialize_message(msg))
    return next(s for s in node.subscriptions if s.topic_name == topic).callback


def assert_safe_commands(sent: list[Float64MultiArray]) -> None:
    for msg in sent:
        tau = np.asarray(msg.data, dtype=float)
        assert tau.shape == (N,), tau
        assert np.all(np.isfinite(tau)), f"non-finite torque {tau}"
        assert np.all(np.abs(tau) <= LIMIT + 1e-9), f"torque beyond the limits {tau}"


def good_state(t: float, q: Any = HOME) -> JointState:
    msg = JointState()
    msg.header.stamp = to_time(t)
    msg.name = list(JOINTS)
    msg.position = [float(x) for x in q]
    msg.velocity = [0.0] * N
    return msg


# ---------------------------------------------------------------------- controller
def test_controller_survives_random_joint_states_and_trajectories(context: Context) -> None:
    node = controller_node(context)
    try:
        sent = capture(node, "/effort_controller/commands")
        on_state = callback(node, "/joint_states")
        on_traj = callback(node, f"/{node.get_name()}/joint_trajectory")
        clock = iter(range(10**9))

        @FUZZ
        @given(joint_states())
        def states(example: tuple[JointState, bool]) -> None:
            msg, in_order = example
            if in_order:
                msg.header.stamp = to_time(1.0 + next(clock) * 1e-3)
            before = len(sent)
            on_state(msg)
            assert len(sent) - before <= 1, "more than one command for one state"
            assert_safe_commands(sent[before:])

        @FUZZ
        @given(trajectories(), st.lists(nasty_floats, min_size=N, max_size=N))
        def goals(msg: JointTrajectory, q: list[float]) -> None:
            before = len(sent)
            on_traj(msg)
            # The states after the goal (one at HOME, one anywhere) get finite, limited
            # torques or are refused; none may raise.
            on_state(good_state(1.0 + next(clock) * 1e-3))
            on_state(good_state(1.0 + next(clock) * 1e-3, q))
            assert_safe_commands(sent[before:])

        states()
        goals()
        status = node.controller.status()
        print(f"\ncontroller fuzz: {len(sent)} commands, status {status}")
        assert status["rejected_states"] > 0 and status["rejected_trajectories"] > 0
    finally:
        node.destroy_node()


def test_controller_refuses_random_parameter_values(context: Context) -> None:
    node = controller_node(context)
    try:
        runtime = [
            "law",
            "pd_gravity.kp",
            "inverse_dynamics.omega",
            "impedance.inertia",
            "torque_limits",
            "max_torque_rate",
            "max_tracking_error",
            "fault_damping",
            "state_timeout",
            "state_decimation",
        ]
        sent = capture(node, "/effort_controller/commands")
        on_state = callback(node, "/joint_states")
        clock = iter(range(10**9))
        values = st.one_of(
            nasty_floats,
            float_lists,
            st.text(max_size=12),
            st.sampled_from(["pd_gravity", "impedance", "inverse_dynamics"]),
            st.integers(-5, 5),
            st.booleans(),
        )

        @FUZZ
        @given(st.sampled_from(runtime), values)
        def change(name: str, value: Any) -> None:
            before = len(sent)
            try:
                result = node.set_parameters([Parameter(name, value=value)])[0]
            except InvalidParameterTypeException:
                result = None  # refused by rclpy for the declared type: also a refusal
            if result is not None and not result.successful:
                assert result.reason, f"{name}={value!r} refused without a reason"
            on_state(good_state(1.0 + next(clock) * 1e-3))
            assert len(sent) == before + 1, "no command after a parameter change"
            assert_safe_commands(sent[before:])

        change()
    finally:
        node.destroy_node()


def test_controller_memory_is_bounded(context: Context) -> None:
    """Batches of 1000 mixed good and bad states: no growth between the 2nd and 3rd
    batch (the node's 1 Hz status timer, which reports and clears the cycle times, is
    called every 500 states, as it would run at 500 Hz or faster)."""
    node = controller_node(context)
    try:
        on_state = callback(node, "/joint_states")
        rng = np.random.default_rng(7)
        t = 1.0

        def batch(count: int = 1000) -> None:
            nonlocal t
            for i in range(count):
                q = np.array(HOME) + rng.normal(0.0, 0.1, N)
                msg = good_state(t, q)
                kind = i % 5
                if kind == 1:
                    msg.position[i % N] = math.nan
                elif kind == 2:
                    msg.name = msg.name[:-1]
                elif kind == 3:
                    msg.header.stamp = to_time(t - 1.0)
                else:
                    t += 1e-3
                on_state(msg)
                if i % 500 == 499:
                    node._on_status_timer()

        batch()  # warm-up: caches, throttle table, lazily built buffers
        tracemalloc.start()
        try:
            batch()
            first = tracemalloc.take_snapshot()
            batch()
            second = tracemalloc.take_snapshot()
        finally:
            tracemalloc.stop()
        total = sum(s.size_diff for s in second.compare_to(first, "filename"))
        # rclpy's publish() keeps a varying pool of small conversion objects (±50 KiB
        # between batches, not growing with the count); judge what the project's code keeps.
        ours = [tracemalloc.Filter(False, "*/rclpy/*"), tracemalloc.Filter(False, "*/hypothesis/*")]
        diff = second.filter_traces(ours).compare_to(first.filter_traces(ours), "lineno")
        growth = sum(s.size_diff for s in diff)
        print(
            f"\ncontroller: {growth / 1024:.1f} KiB heap growth over 1000 states outside rclpy "
            f"({total / 1024:.1f} KiB with rclpy's own)"
        )
        assert growth < 16 * 1024, diff[:10]
    finally:
        node.destroy_node()


# ---------------------------------------------------------------------- bridge
def test_bridge_survives_random_commands(context: Context) -> None:
    node = bridge_node(context, lockstep_timeout=60.0)
    try:
        states = capture(node, "/joint_states")
        on_command = callback(node, "/effort_controller/commands")
        big = st.one_of(nasty_floats, st.floats(-400.0, 400.0))

        @FUZZ
        @given(st.one_of(st.lists(big, max_size=2 * N), st.lists(big, min_size=N, max_size=N)))
        def commands(data: list[float]) -> None:
            before = len(states)
            on_command(Float64MultiArray(data=data))
            for msg in states[before:]:
                for field in (msg.position, msg.velocity, msg.effort):
                    assert np.all(np.isfinite(field)), f"bridge published {list(field)}"
                assert np.all(np.abs(msg.effort) <= LIMIT + 1e-9), list(msg.effort)
            valid = len(data) == N and all(math.isfinite(x) for x in data)
            assert len(states) - before == (1 if valid else 0), "lockstep: one step per command"
            if valid:
                np.testing.assert_allclose(states[-1].effort, np.clip(data, -LIMIT, LIMIT))
            # Stop the arm between examples so accumulated speed cannot hide a blow-up.
            node.sim.reset()

        commands()
        print(f"\nbridge fuzz: {len(states)} states published, stats {node.stepping.counters}")
        assert node.stepping.counters.commands_rejected > 0
    finally:
        node.destroy_node()
