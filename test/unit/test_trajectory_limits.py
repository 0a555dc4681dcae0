"""What one trajectory may ask for: the caps on points and joint names, the start delay,
each segment's implied velocity and acceleration; the intake's prepare and start."""

from __future__ import annotations

import numpy as np
import pytest

from jointctl_ros.core.config import load
from jointctl_ros.core.exceptions import ConfigError, TrajectoryError
from jointctl_ros.core.reference import Reference
from jointctl_ros.core.trajectory import (
    JointNamesError,
    JointTrajectory,
    TrajectoryLimits,
    TrajectoryPoint,
    TrajectorySampler,
    pack,
)

# The intake splits into a prepare (everything that grows with the trajectory) and an O(1)
# start.

NAMES = tuple(f"j{i}" for i in range(1, 8))
N = len(NAMES)
VMAX = np.full(N, 10.0)
Q0 = np.linspace(-0.6, 0.6, N)
LIMITS = TrajectoryLimits(max_points=50, max_joint_names=10, max_start_delay=10.0)


def sampler(amax: float = np.inf) -> TrajectorySampler:
    s = TrajectorySampler(NAMES, np.full(N, -2.9), np.full(N, 2.9), VMAX, np.full(N, amax), LIMITS)
    s.hold(Q0)
    return s


def line(times, q, v=None, a=None, names=NAMES, start=0.0) -> JointTrajectory:
    pts = tuple(
        TrajectoryPoint(
            float(t),
            tuple(map(float, q[i])),
            () if v is None else tuple(map(float, v[i])),
            () if a is None else tuple(map(float, a[i])),
        )
        for i, t in enumerate(times)
    )
    return JointTrajectory(tuple(names), pts, start)


def at_rest_points(k: int, dt: float = 0.1) -> JointTrajectory:
    t = np.arange(1, k + 1) * dt
    return line(t, np.tile(Q0, (k, 1)))


# ---------------------------------------------------------------------- caps
def test_a_trajectory_over_the_point_cap_is_refused_naming_the_cap() -> None:
    with pytest.raises(
        TrajectoryError, match=r"has 51 points, more than trajectory.max_points = 50"
    ):
        sampler().prepare(at_rest_points(51), 0.0)
    sampler().prepare(at_rest_points(50), 0.0)  # at the cap: taken


def test_the_point_cap_is_checked_before_any_point_is_read() -> None:
    # Rows that would fail on reading: the cap answers first.
    bad_rows = [object()] * 51
    with pytest.raises(TrajectoryError, match=r"trajectory.max_points = 50"):
        pack(NAMES, np.ones(51), bad_rows, bad_rows, bad_rows, 0.0, LIMITS)


def test_a_joint_list_over_the_cap_is_refused_before_the_names_are_compared() -> None:
    names = NAMES * 1500
    with pytest.raises(
        JointNamesError, match=r"names 10500 joints, more than trajectory.max_joint_names = 10"
    ):
        pack(names, [1.0], [[0.0] * len(names)], [[]], [[]], 0.0, LIMITS)


def test_repeated_names_within_the_cap_are_found_with_a_set() -> None:
    s = TrajectorySampler(NAMES, np.full(N, -2.9), np.full(N, 2.9), VMAX)  # default caps
    traj = line([1.0], np.zeros((1, 14)), names=NAMES * 2)
    with pytest.raises(JointNamesError, match=r"duplicate joint name\(s\): 'j1', 'j2', .*'j7'"):
        s.prepare(traj, 0.0)


def test_a_long_sender_chosen_name_is_quoted_truncated() -> None:
    traj = line([1.0], np.zeros((1, 1)), names=("x" * 10_000,))
    with pytest.raises(JointNamesError) as info:
        sampler().prepare(traj, 0.0)
    assert len(str(info.value)) < 300


# ---------------------------------------------------------------------- start time
def test_a_start_too_far_ahead_is_refused_naming_the_parameter() -> None:
    s = sampler()
    later = line([1.0], Q0[None, :], start=5.0 + 10.5)
    with pytest.raises(
        TrajectoryError, match=r"10.5 s after now .* trajectory.max_start_delay = 10 s"
    ):
        s.prepare(later, 5.0)
    s.prepare(line([1.0], Q0[None, :], start=5.0 + 9.5), 5.0)


# ---------------------------------------------------------------------- velocity
def test_a_segment_faster_than_the_urdf_allows_is_refused_naming_joint_and_segment() -> None:
    q = np.tile(Q0, (3, 1))
    q[2, 3] += 1.2  # 1.2 rad in 0.1 s between point 1 and point 2: 12 rad/s > 10
    with pytest.raises(
        TrajectoryError,
        match=r"segment 2 \(point 1 → point 2\): joint 'j4' implied velocity 12 rad/s .*"
        r"exceeds its limit ±10 rad/s \(URDF\)",
    ):
        sampler().prepare(line([1.0, 1.1, 1.2], q), 0.0)


def test_the_first_segment_from_the_reference_is_checked_when_started() -> None:
    s = sampler()
    far = (Q0 + np.where(np.arange(N) == 5, 1.0, 0.0))[None, :]
    prepared = s.prepare(line([0.05], far), 0.0)  # 1 rad in 0.05 s from the hold
    with pytest.raises(
        TrajectoryError, match=r"segment 0 \(the current reference → point 0\): joint 'j6'"
    ):
        s.start(prepared, 0.0, Q0)
    assert s.end_time is None  # refused: still holding
    np.testing.assert_array_equal(s.sample(0.5, Reference.zeros(N)).q, Q0)


# ---------------------------------------------------------------------- acceleration
def test_accelerations_are_not_checked_by_default() -> None:
    q = np.tile(Q0, (3, 1))
    v = np.zeros((3, N))
    v[1] = 9.0  # 0 -> 9 -> 0 rad/s within 0.2 s: 90 rad/s² implied
    q[1] += 0.5
    sampler().prepare(line([1.0, 1.1, 1.2], q, v), 0.0)


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        (
            "quintic",
            r"point 1: acceleration: joint 'j1' 60 rad/s² exceeds its "
            r"trajectory.acceleration_limits entry ±50",
        ),
        (
            "cubic",
            r"segment 1 \(point 0 → point 1\): implied acceleration Δv/Δt: joint 'j1' 60 rad/s²",
        ),
        ("linear", r"point 1: implied acceleration \(change of Δq/Δt\): joint 'j1' -60 rad/s²"),
    ],
)
def test_an_implied_acceleration_over_the_limit_is_refused(fields: str, message: str) -> None:
    t = [1.0, 1.1, 1.2]
    q = np.tile(Q0, (3, 1))
    v = np.zeros((3, N))
    a = np.zeros((3, N))
    if fields == "quintic":
        a[1, 0] = 60.0
        traj = line(t, q, v, a)
    elif fields == "cubic":
        v[1, 0] = 6.0  # 0 -> 6 -> 0 rad/s: ±60 rad/s² over 0.1 s
        q[1, 0] += 0.3
        traj = line(t, q, v)
    else:
        q[1, 0] += 0.3  # 3 rad/s up, then 3 rad/s down: a change of 6 rad/s over 0.1 s
        traj = line(t, q)
    with pytest.raises(TrajectoryError, match=message):
        sampler(amax=50.0).prepare(traj, 0.0)
    sampler(amax=70.0).prepare(traj, 0.0)


def test_a_cancel_stops_within_a_low_acceleration_limit() -> None:
    from jointctl_ros.core.controller import Controller

    config, model = load({"trajectory.acceleration_limits": 1.0})
    c = Controller(config, model)
    q = np.array([0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0])
    c.update(1.0, q, np.zeros(7))
    target = q.copy()
    target[0] += 0.3
    goal = c.set_trajectory(JointTrajectory(c.joint_names, (TrajectoryPoint(2.0, tuple(target)),)))
    c.update(1.5, q, np.zeros(7))
    assert c.cancel(goal).startswith("stopping within")


# ---------------------------------------------------------------------- the split
def test_prepare_changes_nothing_and_start_swaps_the_prepared_segments_in() -> None:
    s = sampler()
    big = TrajectorySampler(
        NAMES, np.full(N, -2.9), np.full(N, 2.9), VMAX, limits=TrajectoryLimits(max_points=10_000)
    )
    big.hold(Q0)
    t = np.arange(1, 10_001) * 0.001
    q = Q0 + 0.01 * np.sin(t)[:, None]
    prepared = big.prepare(line(t, q), 0.0)
    np.testing.assert_array_equal(big.sample(0.5, Reference.zeros(N)).q, Q0)  # untouched
    assert big.end_time is None
    big.start(prepared, 0.0, Q0)
    # The segments between the points are the prepared ones, not a copy: the start's
    # cost does not grow with the trajectory.
    assert big._plan is not None and big._plan.body is prepared.body
    assert not prepared.body.flags.writeable
    np.testing.assert_allclose(big.sample(5.0, Reference.zeros(N)).q, q[4999], atol=1e-12)
    s.start(s.prepare(at_rest_points(3), 0.0), 0.0, Q0)


def test_unnamed_joints_hold_their_reference_through_the_prepared_segments() -> None:
    s = sampler()
    t = [1.0, 2.0, 3.0]
    q = np.array([[0.1], [0.2], [0.3]])
    s.set_trajectory(line(t, q, names=("j3",)), 0.0, Q0)
    for now in (0.5, 1.5, 2.5, 4.0):
        ref = s.sample(now, Reference.zeros(N))
        others = [i for i in range(N) if i != 2]
        np.testing.assert_array_equal(ref.q[others], Q0[others])
        np.testing.assert_array_equal(ref.dq[others], 0.0)


# ---------------------------------------------------------------------- parameters
@pytest.mark.parametrize(
    ("name", "value", "rule"),
    [
        ("trajectory.max_points", 0, "must be in 1..1000000"),
        ("trajectory.max_joint_names", 3, "must be >= the number of controlled joints (7)"),
        ("trajectory.max_start_delay", 0.0, "must be > 0 s"),
        ("trajectory.acceleration_limits", -1.0, ""),
    ],
)
def test_bad_limits_are_refused_at_load_naming_the_parameter(name: str, value, rule: str) -> None:
    with pytest.raises(ConfigError, match=name) as info:
        load({name: value})
    assert rule in str(info.value)


def test_the_limits_reach_the_sampler_and_cannot_change_at_runtime() -> None:
    config, model = load({"trajectory.max_points": 123, "trajectory.acceleration_limits": 7.0})
    assert config.trajectory_limits.max_points == 123
    np.testing.assert_array_equal(config.acceleration_limits, np.full(7, 7.0))
    with pytest.raises(ConfigError, match="restart"):
        config.with_changes({"trajectory.max_points": 200_000}, model)
