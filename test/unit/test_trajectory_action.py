"""The action's goal check (ros.trajectory_action.goal_from_msg): which JTC error code
each kind of invalid FollowJointTrajectory goal gets, in process, without DDS."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from control_msgs.action import FollowJointTrajectory
from control_msgs.msg import JointComponentTolerance, JointTolerance
from trajectory_msgs.msg import JointTrajectoryPoint

from jointctl_ros.core.config import load
from jointctl_ros.core.controller import Controller
from jointctl_ros.ros.trajectory_action import InvalidGoalError, goal_from_msg

Q0 = np.array([0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0])
Result = FollowJointTrajectory.Result


@pytest.fixture(scope="module")
def controller() -> Controller:
    config, model = load({"constraints.lbr_iiwa_joint_1.goal": 0.02})
    c = Controller(config, model)
    for k in range(3):
        c.update(1.0 + k * 1e-3, Q0, np.zeros(7))
    return c


def goal(names: list[str] | None = None, t: float = 0.5, **fields: Any) -> Any:
    g = FollowJointTrajectory.Goal()
    names = ["lbr_iiwa_joint_1"] if names is None else names
    g.trajectory.joint_names = names
    sec = int(t)
    point = JointTrajectoryPoint(
        positions=[0.1] * len(names),
        time_from_start=Duration(sec=sec, nanosec=int((t - sec) * 1e9)),
    )
    g.trajectory.points = [point]
    for name, value in fields.items():
        setattr(g, name, value)
    return g


def test_a_valid_goal_gets_the_defaults_overridden_by_its_own_tolerances(
    controller: Controller,
) -> None:
    g = goal(
        path_tolerance=[JointTolerance(name="lbr_iiwa_joint_3", position=0.2)],
        goal_time_tolerance=Duration(sec=1, nanosec=500_000_000),
    )
    traj, tol = goal_from_msg(g, controller)
    assert traj.joint_names == ("lbr_iiwa_joint_1",) and traj.start_time == 0.0
    assert tol.goal_position[0] == 0.02 and tol.path_position[2] == 0.2
    assert tol.goal_time == 1.5


def _old(controller: Controller) -> Any:
    g = goal(t=0.5)
    g.trajectory.header.stamp.sec = 0
    g.trajectory.header.stamp.nanosec = 400_000_000  # ends at 0.9 s; now is 1.002 s
    return g


def _many_points(k: int) -> Any:
    g = goal()
    g.trajectory.points = [
        JointTrajectoryPoint(positions=[0.0], time_from_start=Duration(sec=1 + i)) for i in range(k)
    ]
    return g


def _later(delay: float) -> Any:
    g = goal()
    g.trajectory.header.stamp.sec = int(1.002 + delay)
    return g


CASES = [
    ("unknown joint", lambda c: goal(["elbow"]), Result.INVALID_JOINTS, "unknown joint(s) 'elbow'"),
    ("no joints", lambda c: goal([]), Result.INVALID_JOINTS, "no joint_names"),
    (
        "duplicate joints",
        lambda c: goal(["lbr_iiwa_joint_1", "lbr_iiwa_joint_1"]),
        Result.INVALID_JOINTS,
        "duplicate joint name(s): 'lbr_iiwa_joint_1'",
    ),
    (
        "component tolerance",
        lambda c: goal(component_goal_tolerance=[JointComponentTolerance(joint_name="x")]),
        Result.INVALID_JOINTS,
        "multi-DOF",
    ),
    ("old header stamp", _old, Result.OLD_HEADER_TIMESTAMP, "not after now (1.002 s)"),
    (
        "illegal tolerance",
        lambda c: goal(goal_tolerance=[JointTolerance(name="lbr_iiwa_joint_1", velocity=-3.0)]),
        Result.INVALID_GOAL,
        "goal_tolerance velocity of joint 'lbr_iiwa_joint_1' = -3.0 is not a tolerance",
    ),
    (
        "more tolerance entries than joint names may be",
        lambda c: goal(goal_tolerance=[JointTolerance(name="lbr_iiwa_joint_1")] * 65),
        Result.INVALID_GOAL,
        "goal_tolerance has 65 entries, more than trajectory.max_joint_names = 64",
    ),
    (
        "over the point cap",
        lambda c: _many_points(10_001),
        Result.INVALID_GOAL,
        "trajectory has 10001 points, more than trajectory.max_points = 10000",
    ),
    (
        "over the joint-name cap",
        lambda c: goal(["lbr_iiwa_joint_1"] * 65),
        Result.INVALID_JOINTS,
        "names 65 joints, more than trajectory.max_joint_names = 64",
    ),
    (
        "a start too far ahead",
        lambda c: _later(12.0),
        Result.INVALID_GOAL,
        "later than trajectory.max_start_delay = 10 s",
    ),
    (
        "illegal goal time",
        lambda c: goal(goal_time_tolerance=Duration(sec=-2)),
        Result.INVALID_GOAL,
        "goal_time_tolerance = -2.0 is not a tolerance",
    ),
]


@pytest.mark.parametrize(("what", "make", "code", "words"), CASES, ids=[c[0] for c in CASES])
def test_invalid_goals_get_jtc_error_codes(
    controller: Controller, what: str, make: Any, code: int, words: str
) -> None:
    with pytest.raises(InvalidGoalError) as info:
        goal_from_msg(make(controller), controller)
    assert info.value.code == code, what
    assert words in str(info.value)
