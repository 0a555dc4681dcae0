"""``~/follow_joint_trajectory`` through real processes: the bridge, the controller and a
typed control_msgs action client."""

from __future__ import annotations

import re
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from control_msgs.action import FollowJointTrajectory
from control_msgs.msg import JointTolerance
from geometry_msgs.msg import WrenchStamped
from rclpy.action import ActionClient
from std_srvs.srv import SetBool

from jointctl_ros.ros.stamps import seconds_of
from test.support.commands import loop_bridge_cmd, loop_controller_cmd
from test.support.domains import claim_domain
from test.support.loop import Loop, assert_continuous, running_loop, trajectory_msg
from test.support.names import BRIDGE, CONTROLLER, Q0
from test.support.names import JOINTS as IIWA_JOINTS
from test.support.recorder import WALL_PER_SIM

# One lockstep bridge + controller pair serves every test of the module; each test starts
# from what the previous left (a hold near Q0) and sends absolute goals near Q0. Waits are
# on simulated time and on action futures, with wall-clock timeouts.

pytestmark = pytest.mark.xdist_group("follow_joint_trajectory")

Result = FollowJointTrajectory.Result
RATE_LIMIT = 1000.0  # max_torque_rate [Nm/s]
GOAL_TOLERANCE = 0.01  # constraints.<joint>.goal [rad]
GOAL_TIME = 1.0  # constraints.goal_time [s]
Q0_ARR = np.array(Q0)


class Client:
    """A typed FollowJointTrajectory client on the loop's test node."""

    def __init__(self, loop: Loop) -> None:
        self.loop = loop
        self.node = loop.client.node
        self.action = ActionClient(
            self.node, FollowJointTrajectory, f"{CONTROLLER}/follow_joint_trajectory"
        )
        loop.client.wait_for(lambda: self.action.server_is_ready(), 30.0, "the action server")
        self.feedback: list[Any] = []
        self.wrench = self.node.create_publisher(WrenchStamped, "/sim_bridge/apply_wrench", 10)

    def send(self, goal: Any) -> Any:
        """Send ``goal``; returns the accepted goal handle."""
        with self.loop.client.between_turns():
            future = self.action.send_goal_async(goal, feedback_callback=self.feedback.append)
        self.loop.client.wait_for(future.done, 30.0, "the goal response")
        handle = future.result()
        assert handle.accepted
        return handle

    def result(self, handle: Any, sim_seconds: float = 5.0) -> tuple[int, Any]:
        """(status, result) of a goal expected to end within ``sim_seconds`` of sim time."""
        with self.loop.client.between_turns():
            future = handle.get_result_async()
        self.loop.client.wait_for(future.done, WALL_PER_SIM * sim_seconds + 20.0, "the result")
        reply = future.result()
        return reply.status, reply.result

    def run(self, goal: Any, sim_seconds: float = 5.0) -> tuple[int, Any]:
        return self.result(self.send(goal), sim_seconds)

    def push(self, link: str, force: Sequence[float]) -> None:
        self.loop.client.wait_for(
            lambda: self.wrench.get_subscription_count() > 0, 20.0, "apply_wrench"
        )
        msg = WrenchStamped()
        msg.header.frame_id = link
        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = (float(f) for f in force)
        self.wrench.publish(msg)

    def push_applied(self, link: str, force: Sequence[float]) -> None:
        """:meth:`push`, returning once the bridge has logged the wrench (a push sent
        while it is paused then acts from the first step after the pause)."""
        bridge = self.loop.processes[0]
        line = f"wrench on {link}: force {tuple(float(f) for f in force)} N"
        seen = bridge.output().count(line)
        self.push(link, force)
        self.loop.client.wait_for(
            lambda: bridge.output().count(line) > seen, 20.0, f"the bridge's '{line}'"
        )

    @contextmanager
    def paused(self) -> Iterator[None]:
        """The lockstep bridge paused for the block (no step, so no simulated time)."""
        pause = f"/{BRIDGE}/pause"
        assert self.loop.client.call(SetBool, pause, SetBool.Request(data=True)).success
        try:
            yield
        finally:
            assert self.loop.client.call(SetBool, pause, SetBool.Request(data=False)).success


def goal_msg(
    offsets: Sequence[float] | float,
    duration: float,
    joints: Sequence[str] = IIWA_JOINTS,
    **fields: Any,
) -> Any:
    """A one-point goal to Q0 + offsets at rest after ``duration`` [s] (cubic)."""
    index = [IIWA_JOINTS.index(j) for j in joints]
    target = Q0_ARR[index] + np.broadcast_to(np.asarray(offsets, dtype=float), (len(joints),))
    goal = FollowJointTrajectory.Goal()
    goal.trajectory = trajectory_msg(joints, [duration], [target.tolist()], [[0.0] * len(joints)])
    for name, value in fields.items():
        setattr(goal, name, value)
    return goal


def tolerances(position: float, velocity: float = 0.0) -> list[JointTolerance]:
    return [JointTolerance(name=j, position=position, velocity=velocity) for j in IIWA_JOINTS]


@pytest.fixture(scope="module")
def loop() -> Iterator[Loop]:
    extra: dict[str, Any] = {
        "max_torque_rate": RATE_LIMIT,
        "constraints.goal_time": GOAL_TIME,
        "action_monitor_rate": 50.0,
        **{f"constraints.{j}.goal": GOAL_TOLERANCE for j in IIWA_JOINTS},
    }
    with (
        claim_domain() as domain,
        running_loop(
            domain, loop_bridge_cmd(), loop_controller_cmd("inverse_dynamics", **extra)
        ) as lp,
    ):
        yield lp


@pytest.fixture
def client(loop: Loop) -> Client:
    loop.commander.hold()
    return Client(loop)


def states_reached(loop: Loop, t: float) -> None:
    """Wait until the recorded joint states reach simulated time ``t`` [s]: they come from
    another process than controller_state and may trail it."""
    rec = loop.recorder
    rec.client.wait_for(
        lambda: bool(rec.states) and rec.states[-1].stamp >= t,
        WALL_PER_SIM * max(t - rec.sim_time, 0.0) + 20.0,
        f"joint states up to t = {t:.3f} s",
    )


def at_rest(loop: Loop, seconds: float = 0.3, since: float = -np.inf) -> tuple[np.ndarray, float]:
    """Wait ``seconds`` of sim time from the later of the recorder's time and ``since``
    [s] (the recorder may trail the loop; an event's own stamp does not); returns
    (last q, largest drift over that time)."""
    rec = loop.recorder
    t0 = max(rec.sim_time, since)
    rec.wait_sim_time(t0 + seconds)
    states_reached(loop, t0 + seconds)
    _t, q = rec.joint_states(t0, t0 + seconds)
    return q[-1], float(np.abs(q - q[0]).max())


def stop_end(loop: Loop, since: float) -> float:
    """The stamp [s] of the first recorded controller cycle after ``since`` whose reference
    is at rest after one that moved: where a stop ended, in the controller's own clock.

    A goal canceled after ``since`` moves its reference from ``since`` until the cancel,
    and the stop moves it on until the hold.
    """
    rec = loop.recorder

    def found() -> float | None:
        moved = False
        for c in list(rec.controller_states):
            if c.stamp < since:
                continue
            if np.any(c.dq_d != 0.0):
                moved = True
            elif moved:
                return c.stamp
        return None

    rec.client.wait_for(lambda: found() is not None, WALL_PER_SIM * 5.0 + 20.0, "the stop's end")
    end = found()
    assert end is not None
    return end


def assert_holds(
    loop: Loop, settle: float = 0.4, seconds: float = 0.2, after: float = -np.inf
) -> np.ndarray:
    """The arm comes to rest on a reference that stays put; returns q.

    A push cleared from here lands an unknown (wall-clock) while later, so the test
    waits, after ``settle`` [s], for 200 controller cycles in a row with the reference
    constant, the arm at rest (every |q̇| < 0.01 rad/s) and within 5 mrad of it; each
    cycle's feedback and reference come from one ``controller_state`` sample, so they
    are judged as the controller saw them. An arm that does not hold never gets there
    and the wait fails; then it must stay put for ``seconds`` more.

    ``settle`` counts from the later of the recorded streams' time and ``after`` [s, the
    controller's time of the event that starts the hold]. The recorded streams trail the
    loop by however long this process was kept from reading them: a window judged from
    their time alone can begin before the event (on a loaded machine, 200 cycles of the
    hold before an abort, and then the abort's new hold looked like a moving reference).
    """
    rec = loop.recorder
    # Only cycles stamped after the event (or now) + settle count.
    since = max(rec.sim_time, rec.states[-1].stamp if rec.states else -1.0, after) + settle
    rec.wait_sim_time(since)

    def resting_on_hold() -> bool:
        recent = list(rec.controller_states)[-200:]
        if len(recent) < 200 or recent[0].stamp < since:
            return False
        q_d = recent[-1].q_d
        return all(
            np.abs(c.q_d - q_d).max() < 1e-9
            and np.abs(c.dq).max() < 0.01
            and np.abs(c.q - q_d).max() < 5e-3
            for c in recent
        )

    rec.client.wait_for(resting_on_hold, WALL_PER_SIM * 5.0 + 20.0, "the arm at rest on the hold")
    held_at = rec.controller_states[-1].q_d
    q, drift = at_rest(loop, seconds)
    held = rec.trace(rec.sim_time - seconds)
    assert np.abs(held.q_d - held_at).max() < 1e-9, "the hold reference moved"
    assert np.abs(q - held_at).max() < 5e-3, "the arm left the hold"
    assert drift < 1e-3, f"drifted {drift:.2e} rad while holding"
    return q


# ---------------------------------------------------------------------- outcomes
def test_goal_within_tolerance_succeeds_with_feedback(client: Client, loop: Loop) -> None:
    status, result = client.run(goal_msg(0.05, 0.5))
    assert (status, result.error_code) == (GoalStatus.STATUS_SUCCEEDED, Result.SUCCESSFUL)
    assert result.error_string == ""
    assert client.feedback, "no feedback during the goal"
    # Succeeded: the arm is at the goal within its tolerance once the goal has ended (from
    # the controller's last feedback on; the recorder's own time may trail the loop).
    done = seconds_of(client.feedback[-1].feedback.header.stamp)
    rec = loop.recorder
    rec.client.wait_for(
        lambda: (
            bool(rec.states)
            and rec.states[-1].stamp > done
            and bool(np.abs(rec.states[-1].q - (Q0_ARR + 0.05)).max() < GOAL_TOLERANCE)
        ),
        WALL_PER_SIM * 1.0 + 20.0,
        "the arm at the goal within its tolerance",
    )
    fb = client.feedback[-1].feedback
    assert list(fb.joint_names) == list(IIWA_JOINTS)
    np.testing.assert_allclose(
        np.array(fb.error.positions),
        np.array(fb.desired.positions) - np.array(fb.actual.positions),
        atol=1e-9,
    )
    assert loop.recorder.status is not None and loop.recorder.status["goal"]["state"] == "succeeded"


def test_a_push_beyond_the_path_tolerance_aborts_and_holds(client: Client, loop: Loop) -> None:
    # Goal and push are both in place before the next step, so the push acts during the
    # motion however far a busy machine lets the recorder trail the loop.
    with client.paused():
        handle = client.send(goal_msg(0.1, 1.5, path_tolerance=tolerances(0.005)))
        client.push_applied("lbr_iiwa_link_7", (0.0, 15.0, 0.0))
    try:
        status, result = client.result(handle, 3.0)
    finally:
        client.push("lbr_iiwa_link_7", (0.0, 0.0, 0.0))
    assert (status, result.error_code) == (
        GoalStatus.STATUS_ABORTED,
        Result.PATH_TOLERANCE_VIOLATED,
    )
    assert (
        "path tolerance violated" in result.error_string
        and "rad exceeds ±0.005" in result.error_string
    )
    # Held where the push had taken it, under the active law (no collapse), from the
    # abort's time in the controller's clock (the reason names it), whatever this process
    # has read so far.
    match = re.search(r"violated at t=([0-9.]+) s", result.error_string)
    assert match, result.error_string
    assert_holds(loop, after=float(match.group(1)))
    loop.assert_alive()


def test_an_impossible_goal_time_aborts_with_goal_tolerance_violated(
    client: Client, loop: Loop
) -> None:
    # 0.1 rad from wherever the previous tests left the arm: out of reach in 0.03 s.
    here = loop.recorder.controller_states[-1].q
    goal = goal_msg((here - Q0_ARR + 0.1).tolist(), 0.02, goal_tolerance=tolerances(0.001))
    goal.goal_time_tolerance.nanosec = 10_000_000  # 0.01 s to arrive within 1 mrad
    status, result = client.run(goal, 2.0)
    assert (status, result.error_code) == (
        GoalStatus.STATUS_ABORTED,
        Result.GOAL_TOLERANCE_VIOLATED,
    )
    assert "after the last point (goal_time 0.01 s)" in result.error_string
    # The abort comes in the first cycle more than goal_time after the last point: its
    # time in the controller's clock, whatever this process has read so far.
    status_of_abort = loop.recorder.wait_status(
        lambda s: (s.get("goal") or {}).get("error_code") == Result.GOAL_TOLERANCE_VIOLATED,
        30.0,
        "the aborted goal in ~/status",
        latest=False,
    )
    aborted = float(status_of_abort["goal_start"]) + 0.02 + 0.01
    assert_holds(loop, settle=0.6, after=aborted)
    # From the abort on, one reference: nothing of the goal keeps moving it.
    after_abort = loop.recorder.trace(aborted + 0.002)
    assert np.abs(after_abort.q_d - after_abort.q_d[0]).max() < 1e-9, "moved after the abort"


def test_cancel_stops_smoothly_and_holds(client: Client, loop: Loop) -> None:
    rec = loop.recorder
    # Slow enough that the cancel (sent a wall-clock while later) lands well before the
    # goal's end.
    handle = client.send(goal_msg(0.3, 6.0))
    start = rec.sim_time
    rec.wait_sim_time(start + 0.5)
    with loop.client.between_turns():
        cancel = handle.cancel_goal_async()
    loop.client.wait_for(cancel.done, 30.0, "the cancel response")
    assert len(cancel.result().goals_canceling) == 1
    status, result = client.result(handle, 2.0)
    assert (status, result.error_code) == (GoalStatus.STATUS_CANCELED, Result.SUCCESSFUL)
    # The recorded streams may trail the loop by more than the goal's first half second:
    # the stop is found in the controller's own record, not by this process's clock.
    stopped_at = stop_end(loop, start + 0.5)
    rec.wait_sim_time(stopped_at + 0.3)
    trace = rec.trace(start, stopped_at + 0.3)
    # No torque step beyond the rate limit, no reference jump, then a hold at rest.
    assert_continuous(trace, RATE_LIMIT * 1.0001, what="tau")
    assert_continuous(trace, 1.0, what="q_d")
    q = assert_holds(loop, settle=0.0, after=stopped_at)
    assert np.all(np.abs(q - Q0_ARR) < 0.3 - 0.02), "stopped before the goal"


def test_a_second_goal_preempts_without_a_reference_jump(client: Client, loop: Loop) -> None:
    rec = loop.recorder
    # Long enough that the second goal (sent a wall-clock while later) always arrives
    # before the first one ends.
    first = client.send(goal_msg(0.2, 6.0))
    start = rec.sim_time
    rec.wait_sim_time(start + 0.3)
    status, result = client.run(goal_msg(-0.05, 0.6))
    assert status == GoalStatus.STATUS_SUCCEEDED
    status, result = client.result(first, 0.5)
    assert status == GoalStatus.STATUS_ABORTED
    assert result.error_string == "preempted by a newer goal"
    assert_continuous(rec.trace(start, rec.sim_time), 1.0, what="q_d")


def test_a_goal_for_a_subset_of_the_joints_holds_the_others(client: Client, loop: Loop) -> None:
    rec = loop.recorder
    joints = [IIWA_JOINTS[1], IIWA_JOINTS[3]]
    named, others = [1, 3], [0, 2, 4, 5, 6]
    client.feedback.clear()
    status, result = client.run(goal_msg(0.04, 0.4, joints=joints))
    assert (status, result.error_code) == (GoalStatus.STATUS_SUCCEEDED, Result.SUCCESSFUL)
    # The feedback (taken during the goal, by the controller itself) shows the others held.
    desired = np.array([f.feedback.desired.positions for f in client.feedback])
    assert len(desired) >= 2, "too little feedback"
    np.testing.assert_allclose(desired[:, others], desired[[0]][:, others].repeat(len(desired), 0))
    # The recorder may trail the result: read the reference once it has passed the end.
    stamp = client.feedback[-1].feedback.header.stamp
    end = seconds_of(stamp) + 0.45
    loop.client.wait_for(lambda: rec.sim_time >= end, 30.0, "controller_state after the end")
    final = rec.trace(end).q_d[0]
    np.testing.assert_allclose(final[named], Q0_ARR[named] + 0.04, atol=1e-9)
    np.testing.assert_allclose(final[others], desired[0, others], atol=1e-9)


def test_topic_and_action_goals_preempt_each_other_the_later_wins(
    client: Client, loop: Loop
) -> None:
    rec = loop.recorder
    handle = client.send(goal_msg(0.1, 1.0))
    rec.wait_sim_time(rec.sim_time + 0.1)
    topic_goal = goal_msg(-0.05, 0.4).trajectory
    loop.commander.send(topic_goal)
    status, result = client.result(handle, 0.5)
    assert (status, result.error_string) == (GoalStatus.STATUS_ABORTED, "preempted by a newer goal")
    assert rec.status is not None  # send waited for the status that accepts it
    topic_id = int(rec.status["goal"]["id"])
    # The topic goal's own outcome (JTC's tolerances, default ones) appears in ~/status.
    final = loop.client.wait_for(
        lambda: rec.status if rec.status and rec.status["goal"]["state"] != "running" else None,
        WALL_PER_SIM * 1.5 + 20.0,
        "the topic goal's outcome in ~/status",
    )
    assert final is not None
    assert final["goal"] == {
        "id": topic_id,
        "state": "succeeded",
        "error_code": 0,
        "error_string": "",
    }
    # And an action goal preempts a running topic goal.
    loop.commander.send(goal_msg(0.05, 1.0).trajectory)
    status, _result = client.run(goal_msg(0.0, 0.4))
    assert status == GoalStatus.STATUS_SUCCEEDED
    assert rec.status is not None and rec.status["goal"]["id"] == topic_id + 2


# ---------------------------------------------------------------------- invalid goals
def _named(joints: Sequence[str]) -> Any:
    """A goal whose joint names are ``joints`` (known or not), 0.05 rad off Q0's first."""
    goal = FollowJointTrajectory.Goal()
    target = [[Q0[0] + 0.05] * len(joints)]
    goal.trajectory = trajectory_msg(joints, [0.5], target, [[0.0] * len(joints)])
    return goal


def _old_stamp(loop: Loop) -> Any:
    loop.recorder.wait_sim_time(0.2)  # a fresh loop may still be before 0.1 s
    goal = goal_msg(0.05, 0.1)
    goal.trajectory.header.stamp.sec = 0
    goal.trajectory.header.stamp.nanosec = 1  # 1 ns + 0.1 s: long over
    return goal


def _bad_point_time() -> Any:
    goal = goal_msg(0.05, 0.5)
    goal.trajectory.points[0].time_from_start.sec = 0
    goal.trajectory.points[0].time_from_start.nanosec = 0
    return goal


def _unknown_tolerance_joint() -> Any:
    return goal_msg(0.05, 0.5, goal_tolerance=[JointTolerance(name="elbow", position=0.1)])


INVALID = [
    (
        "unknown joint",
        lambda lp: _named(["elbow"]),
        Result.INVALID_JOINTS,
        "unknown joint(s) 'elbow'",
    ),
    ("no joints", lambda lp: FollowJointTrajectory.Goal(), Result.INVALID_JOINTS, "no joint_names"),
    (
        "duplicate joint",
        lambda lp: _named([IIWA_JOINTS[0], IIWA_JOINTS[0]]),
        Result.INVALID_JOINTS,
        "duplicate joint name(s)",
    ),
    ("old header stamp", _old_stamp, Result.OLD_HEADER_TIMESTAMP, "not after now"),
    (
        "point 0 at time 0",
        lambda lp: _bad_point_time(),
        Result.INVALID_GOAL,
        "point 0: time_from_start must be > 0",
    ),
    ("beyond a limit", lambda lp: goal_msg(5.0, 0.5), Result.INVALID_GOAL, "outside its limits"),
    (
        "illegal tolerance",
        lambda lp: goal_msg(0.05, 0.5, path_tolerance=tolerances(-0.5)),
        Result.INVALID_GOAL,
        "is not a tolerance",
    ),
    (
        "tolerance for an unknown joint",
        lambda lp: _unknown_tolerance_joint(),
        Result.INVALID_GOAL,
        "unknown joint 'elbow'",
    ),
]


def test_invalid_goals_end_at_once_with_the_reason_and_leave_the_motion_alone(
    client: Client, loop: Loop
) -> None:
    running = client.send(goal_msg(0.05, 1.0))
    # All at once: each ends at once, and none may disturb the running goal.
    handles = [client.send(make(loop)) for _what, make, _code, _words in INVALID]
    for (what, _make, code, words), handle in zip(INVALID, handles, strict=True):
        status, result = client.result(handle, 0.5)
        assert (status, result.error_code) == (GoalStatus.STATUS_ABORTED, code), what
        assert words in result.error_string, f"{what}: {result.error_string!r}"
    status, result = client.result(running, 2.0)
    assert (status, result.error_code) == (GoalStatus.STATUS_SUCCEEDED, Result.SUCCESSFUL), (
        result.error_string
    )
