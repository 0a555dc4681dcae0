"""Path and goal tolerances (core.trajectory.tolerances) and their use in Controller.update."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from jointctl_ros.core.config import load, usage
from jointctl_ros.core.controller import Controller
from jointctl_ros.core.exceptions import ConfigError, TrajectoryError
from jointctl_ros.core.trajectory import JointTrajectory, TrajectoryPoint
from jointctl_ros.core.trajectory.tolerances import (
    GOAL_TOLERANCE_VIOLATED,
    PATH_TOLERANCE_VIOLATED,
    SUCCESSFUL,
    JointToleranceOverride,
    ToleranceMonitor,
    Tolerances,
    resolve,
    with_overrides,
)
from test.support.names import PD_GAINS

# Every expected outcome is worked out by hand from joint_trajectory_controller's rules: > 0
# is a limit, 0 is "not checked"; a goal's 0 keeps the default and -1 removes it.

Q0 = np.array([0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0])
DT = 1e-3
NAMES = ("a", "b")
J1 = "lbr_iiwa_joint_1"


def two_joint(path=(0.1, 0.0), goal=(0.02, 0.02), stopped=0.01, goal_time=0.0) -> Tolerances:
    return Tolerances.create(path, (0.0, 0.0), goal, (stopped, stopped), goal_time)


# ---------------------------------------------------------------------- overrides
@pytest.mark.parametrize(
    ("default", "requested", "expected"),
    [(0.1, 0.2, 0.2), (0.1, 0.0, 0.1), (0.1, -1.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.3, 0.3)],
)
def test_resolve_follows_jtc_meaning_of_0_and_minus_1(
    default: float, requested: float, expected: float
) -> None:
    assert resolve(default, requested, "x") == expected


@pytest.mark.parametrize("requested", [-0.5, -2.0, float("nan"), float("inf")])
def test_resolve_refuses_other_values_naming_the_field(requested: float) -> None:
    with pytest.raises(TrajectoryError, match="path_tolerance position of joint 'a'"):
        resolve(0.1, requested, "path_tolerance position of joint 'a'")


def test_goal_overrides_apply_per_joint_and_quantity() -> None:
    defaults = two_joint(goal_time=1.0)
    tol = with_overrides(
        defaults,
        NAMES,
        path=[JointToleranceOverride("b", position=-1.0, velocity=0.5)],
        goal=[JointToleranceOverride("a", position=0.005)],
        goal_time=2.5,
    )
    np.testing.assert_array_equal(tol.path_position, [0.1, 0.0])
    np.testing.assert_array_equal(tol.path_velocity, [0.0, 0.5])
    np.testing.assert_array_equal(tol.goal_position, [0.005, 0.02])
    np.testing.assert_array_equal(tol.goal_velocity, [0.01, 0.01])
    assert tol.goal_time == 2.5
    assert with_overrides(defaults, NAMES, goal_time=-1.0).goal_time == 0.0
    assert with_overrides(defaults, NAMES).goal_time == 1.0
    with pytest.raises(ValueError, match="read-only"):
        tol.path_position[0] = 1.0


def test_goal_overrides_refuse_unknown_joints() -> None:
    with pytest.raises(TrajectoryError, match="goal_tolerance names unknown joint 'c'"):
        with_overrides(two_joint(), NAMES, goal=[JointToleranceOverride("c", 0.1)])


# ---------------------------------------------------------------------- the monitor
def test_path_tolerance_checks_only_joints_with_a_limit() -> None:
    monitor = ToleranceMonitor(NAMES)
    monitor.arm(two_joint(), end_time=1.0)
    zero = np.zeros(2)
    # Joint b has no path limit (0): any error passes; joint a passes at its limit.
    assert monitor.check(0.5, np.array([0.1, 5.0]), zero) is None
    outcome = monitor.check(0.6, np.array([-0.11, 0.0]), zero)
    assert outcome is not None and outcome.code == PATH_TOLERANCE_VIOLATED
    assert outcome.state == "aborted"
    assert "a position error -0.11 rad exceeds ±0.1" in outcome.message
    assert not monitor.active and monitor.check(0.7, np.array([1.0, 1.0]), zero) is None


def test_goal_needs_position_and_stopped_velocity_and_waits_within_goal_time() -> None:
    monitor = ToleranceMonitor(NAMES)
    monitor.arm(two_joint(goal_time=0.5), end_time=1.0)
    e = np.array([0.01, -0.02])
    moving = np.array([0.0, 0.02])  # above the stopped-velocity tolerance 0.01
    assert monitor.check(1.0, e, moving) is None
    assert monitor.check(1.4, e, moving) is None  # late, but within goal_time
    outcome = monitor.check(1.51, e, moving)
    assert outcome is not None and outcome.code == GOAL_TOLERANCE_VIOLATED
    assert "b velocity error +0.02 rad/s exceeds ±0.01" in outcome.message
    assert "0.510 s after the last point" in outcome.message

    monitor.arm(two_joint(goal_time=0.5), end_time=1.0)
    outcome = monitor.check(1.2, e, np.array([0.0, -0.01]))
    assert outcome is not None and (outcome.code, outcome.state) == (SUCCESSFUL, "succeeded")


def test_goal_time_zero_waits_for_ever() -> None:
    monitor = ToleranceMonitor(NAMES)
    monitor.arm(two_joint(goal_time=0.0), end_time=1.0)
    assert monitor.check(1e6, np.array([1.0, 1.0]), np.zeros(2)) is None
    assert monitor.active


def test_the_per_cycle_check_allocates_nothing() -> None:
    monitor = ToleranceMonitor(NAMES)
    monitor.arm(two_joint(), end_time=1e9)
    e, de = np.array([0.05, 0.0]), np.zeros(2)
    monitor.check(0.0, e, de)
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    for k in range(2000):
        monitor.check(k * DT, e, de)
    after = tracemalloc.take_snapshot()
    tracemalloc.stop()
    growth = sum(stat.size_diff for stat in after.compare_to(before, "filename"))
    assert growth < 2048, f"{growth} bytes kept over 2000 checks"


# ---------------------------------------------------------------------- configuration
def test_constraint_parameters_become_the_default_tolerances() -> None:
    config, _ = load({f"constraints.{J1}.trajectory": 0.05, f"constraints.{J1}.goal": 0.01})
    tol = config.tolerances
    assert tol.path_position[0] == 0.05 and tol.goal_position[0] == 0.01
    np.testing.assert_array_equal(tol.path_position[1:], 0.0)
    np.testing.assert_array_equal(tol.goal_velocity, 0.01)  # stopped_velocity_tolerance
    assert tol.goal_time == 0.0
    assert "constraints.<joint>.trajectory" in usage()


def test_constraint_parameters_are_validated_and_change_at_runtime() -> None:
    with pytest.raises(ConfigError, match=r"constraints\.elbow\.goal: names no controlled joint"):
        load({"constraints.elbow.goal": 0.1})
    with pytest.raises(ConfigError, match=r"constraints\.goal_time: must be finite and >= 0"):
        load({"constraints.goal_time": -1.0})
    config, model = load()
    changed = config.with_changes({f"constraints.{J1}.trajectory": 0.2}, model)
    assert changed.tolerances.path_position[0] == 0.2
    with pytest.raises(ConfigError, match="must be finite and >= 0"):
        config.with_changes({f"constraints.{J1}.goal": -0.1}, model)


# ---------------------------------------------------------------------- in the pipeline
def make(**params: object) -> Controller:
    config, model = load({"law": "pd_gravity", **PD_GAINS, **params})
    return Controller(config, model)


def linear_move(c: Controller, offset: float, duration: float) -> JointTrajectory:
    """Joint 1 moves by ``offset`` [rad] in ``duration`` [s], linearly (positions only)."""
    target = Q0.copy()
    target[0] += offset
    return JointTrajectory(c.joint_names, (TrajectoryPoint(duration, tuple(target)),))


def run(c: Controller, t0: float, t1: float, q: np.ndarray) -> float:
    """Feed states with position ``q`` at rest from t0 to t1 [s]; return the next time."""
    t = t0
    while t <= t1 + 1e-12:
        assert c.update(t, q, np.zeros(c.n)) is not None
        t += DT
    return t


def test_path_violation_aborts_and_holds_the_measured_position() -> None:
    c = make(**{f"constraints.{J1}.trajectory": 0.01})
    c.update(0.0, Q0, np.zeros(7))
    goal = c.set_trajectory(linear_move(c, 0.1, 1.0))
    # The arm does not follow: the error 0.1·t [rad] passes 0.01 just after t = 0.1 s.
    t = DT
    while c.outcome(goal) is None:
        c.update(t, Q0, np.zeros(7))
        t += DT
    outcome = c.outcome(goal)
    assert outcome is not None and outcome.code == PATH_TOLERANCE_VIOLATED
    assert 0.1 < t - DT < 0.1 + 2 * DT
    assert J1 in outcome.message
    # The same cycle already holds where the arm is, at rest, under the active law.
    np.testing.assert_allclose(c.ref.q, Q0)
    np.testing.assert_array_equal(c.ref.dq, 0.0)
    run(c, t, t + 0.05, Q0)
    np.testing.assert_allclose(c.command, c.model.g(Q0), atol=1e-9)
    assert c.state == "running"
    assert c.status()["goal"]["state"] == "aborted"


def test_goal_succeeds_when_the_arm_arrives_and_rests() -> None:
    c = make(**{f"constraints.{J1}.goal": 0.001})
    c.update(0.0, Q0, np.zeros(7))
    goal = c.set_trajectory(linear_move(c, 0.1, 0.2))
    target = Q0.copy()
    target[0] += 0.1
    run(c, DT, 0.199, Q0 + 0.0)
    assert c.outcome(goal) is None  # path not checked (no limit), goal not reached yet
    run(c, 0.2, 0.21, target)
    outcome = c.outcome(goal)
    assert outcome is not None and (outcome.code, outcome.state) == (SUCCESSFUL, "succeeded")
    assert c.status()["goal"] == {
        "id": goal,
        "state": "succeeded",
        "error_code": 0,
        "error_string": "",
    }


def test_goal_time_exceeded_aborts_and_holds() -> None:
    c = make(**{f"constraints.{J1}.goal": 0.001, "constraints.goal_time": 0.1})
    c.update(0.0, Q0, np.zeros(7))
    goal = c.set_trajectory(linear_move(c, 0.1, 0.2))
    short = Q0.copy()
    short[0] += 0.09  # 0.01 rad short of the goal
    run(c, DT, 0.299, short)
    assert c.outcome(goal) is None  # within goal_time (0.2 s + 0.1 s)
    run(c, 0.3, 0.302, short)
    outcome = c.outcome(goal)
    assert outcome is not None and outcome.code == GOAL_TOLERANCE_VIOLATED
    np.testing.assert_allclose(c.ref.q, short)


def test_goal_override_of_the_path_tolerance_removes_the_default() -> None:
    c = make(**{f"constraints.{J1}.trajectory": 0.01})
    c.update(0.0, Q0, np.zeros(7))
    tol = with_overrides(
        c.config.tolerances, c.joint_names, path=[JointToleranceOverride(J1, position=-1.0)]
    )
    goal = c.set_trajectory(linear_move(c, 0.1, 0.3), tolerances=tol)
    run(c, DT, 0.29, Q0)
    assert c.outcome(goal) is None


def test_a_new_goal_preempts_the_running_one() -> None:
    c = make()
    c.update(0.0, Q0, np.zeros(7))
    first = c.set_trajectory(linear_move(c, 0.1, 1.0))
    run(c, DT, 0.1, Q0)
    second = c.set_trajectory(linear_move(c, -0.1, 1.0))
    outcome = c.outcome(first)
    assert outcome is not None and outcome.state == "preempted" and second == first + 1
    assert c.outcome(second) is None and c.status()["goal"]["state"] == "running"


def test_cancel_stops_smoothly_from_the_current_reference_and_holds() -> None:
    c = make()
    c.update(0.0, Q0, np.zeros(7))
    goal = c.set_trajectory(linear_move(c, 0.2, 1.0))
    t = run(c, DT, 0.5, Q0)
    before = c.sampler.sample(t - DT, c.ref.zeros(7))
    assert c.cancel(goal).startswith("stopping within")
    outcome = c.outcome(goal)
    assert outcome is not None and outcome.state == "canceled"
    # No reference jump at the cancel instant: position and velocity continue.
    after = c.sampler.sample(t - DT, c.ref.zeros(7))
    np.testing.assert_allclose(after.q, before.q, atol=1e-12)
    np.testing.assert_allclose(after.dq, before.dq, atol=1e-12)
    # 0.2 rad/s at 4 rad/s² stops within 0.1 s, 0.2·0.1/2 = 0.01 rad further on.
    end = c.sampler.end_time
    assert end is not None and end == pytest.approx(t - DT + 0.1)
    rest = c.sampler.sample(end + 0.01, c.ref.zeros(7))
    np.testing.assert_array_equal(rest.dq, 0.0)
    assert rest.q[0] == pytest.approx(before.q[0] + 0.01)
    assert c.cancel(goal) == "goal is not running"
