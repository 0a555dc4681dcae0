"""The ``~/joint_trajectory`` topic's bytes read without message objects
(ros.messages.packed_from_cdr), against rclpy's own deserialization."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import serialize_message
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from jointctl_ros.core.exceptions import TrajectoryError
from jointctl_ros.core.trajectory import PackedTrajectory, TrajectoryLimits
from jointctl_ros.ros import messages as ros_messages
from jointctl_ros.ros.messages import packed_from_cdr, packed_from_msg

# The same arrays as rclpy's own deserialization, the caps answered from the counts, and
# malformed bytes refused with a TrajectoryError only.

LIMITS = TrajectoryLimits(max_points=100, max_joint_names=20)
#: what a C string holds: no NUL, no lone surrogate
TEXT = st.characters(blacklist_categories=["Cs"], blacklist_characters="\x00")
floats = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def messages(draw: st.DrawFn) -> JointTrajectory:
    m = draw(st.integers(0, 8))
    k = draw(st.integers(0, 6))
    msg = JointTrajectory()
    msg.header.frame_id = draw(st.text(TEXT, max_size=9))
    msg.header.stamp.sec = draw(st.integers(0, 2**31 - 1))
    msg.header.stamp.nanosec = draw(st.integers(0, 999_999_999))
    name = st.text(TEXT, max_size=12)  # C strings
    msg.joint_names = draw(st.lists(name, min_size=m, max_size=m))
    given_v, given_a = draw(st.booleans()), draw(st.booleans())
    for _ in range(k):
        p = JointTrajectoryPoint()
        p.positions = draw(st.lists(floats, min_size=m, max_size=m))
        if given_v:
            p.velocities = draw(st.lists(floats, min_size=m, max_size=m))
        if given_v and given_a:
            p.accelerations = draw(st.lists(floats, min_size=m, max_size=m))
        p.effort = draw(st.lists(floats, max_size=3))  # any length, point by point
        p.time_from_start = Duration(
            sec=draw(st.integers(-(2**31), 2**31 - 1)), nanosec=draw(st.integers(0, 999_999_999))
        )
        msg.points.append(p)
    return msg


def assert_same(a: PackedTrajectory, b: PackedTrajectory) -> None:
    assert a.joint_names == b.joint_names and a.start_time == b.start_time
    np.testing.assert_array_equal(a.times, b.times)
    np.testing.assert_array_equal(a.positions, b.positions)
    for x, y in ((a.velocities, b.velocities), (a.accelerations, b.accelerations)):
        assert (x is None) == (y is None)
        if x is not None and y is not None:
            np.testing.assert_array_equal(x, y)


@settings(max_examples=300, deadline=None)
@given(messages())
def test_the_bytes_give_what_the_message_gives(msg: JointTrajectory) -> None:
    assert_same(packed_from_cdr(serialize_message(msg), LIMITS), packed_from_msg(msg, LIMITS))


@settings(max_examples=300, deadline=None)
@given(messages(), st.data())
def test_cut_or_damaged_bytes_raise_a_trajectory_error_only(msg: JointTrajectory, data) -> None:
    raw = bytearray(serialize_message(msg))
    if data.draw(st.booleans()):
        raw = raw[: data.draw(st.integers(0, len(raw)))]
    for _ in range(data.draw(st.integers(0, 4))):
        if raw:
            raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    with contextlib.suppress(TrajectoryError):  # any other exception fails the test
        packed_from_cdr(bytes(raw), LIMITS)


def test_the_caps_are_answered_from_the_counts() -> None:
    msg = JointTrajectory()
    msg.joint_names = ["a"] * 21
    with pytest.raises(
        TrajectoryError, match=r"names 21 joints, more than trajectory.max_joint_names = 20"
    ):
        packed_from_cdr(serialize_message(msg), LIMITS)
    msg = JointTrajectory()
    msg.joint_names = ["a"]
    msg.points = [JointTrajectoryPoint(positions=[0.0]) for _ in range(101)]
    raw = serialize_message(msg)
    with pytest.raises(
        TrajectoryError, match=r"has 101 points, more than trajectory.max_points = 100"
    ):
        packed_from_cdr(raw, LIMITS)
    # A count claiming billions of points in a few bytes: the cap answers, nothing is read.
    names_end = raw.index(b"a\x00") + 4  # the name, its NUL and the padding to 4
    with pytest.raises(TrajectoryError, match=r"has 4294967295 points"):
        packed_from_cdr(raw[:names_end] + b"\xff\xff\xff\xff", LIMITS)


@pytest.mark.parametrize("fields", ["positions", "velocities", "accelerations"])
@pytest.mark.parametrize("k", [1, 2, 3, 4, 7])
@pytest.mark.parametrize("m", [1, 2, 7])
def test_regular_points_are_read_in_one_gather_per_field(
    monkeypatch: pytest.MonkeyPatch, fields: str, k: int, m: int
) -> None:
    # Every layout phase sequence (constant, alternating, first point apart) stays on the
    # fast path: reading point by point is only for points that differ.
    def walked(*_args: object) -> None:
        raise AssertionError("read point by point")

    monkeypatch.setattr(ros_messages, "_packed_by_walking", walked)
    msg = JointTrajectory()
    msg.joint_names = [f"j{i}" for i in range(m)]
    rng = np.random.default_rng(k * 10 + m)
    for i in range(k):
        p = JointTrajectoryPoint(positions=rng.normal(size=m).tolist())
        if fields != "positions":
            p.velocities = rng.normal(size=m).tolist()
        if fields == "accelerations":
            p.accelerations = rng.normal(size=m).tolist()
        p.time_from_start = Duration(sec=i + 1)
        msg.points.append(p)
    assert_same(packed_from_cdr(serialize_message(msg), LIMITS), packed_from_msg(msg, LIMITS))


def test_a_point_that_differs_from_point_0_is_named() -> None:
    msg = JointTrajectory()
    msg.joint_names = ["a", "b"]
    msg.points = [
        JointTrajectoryPoint(positions=[0.0, 0.0], time_from_start=Duration(sec=1)),
        JointTrajectoryPoint(positions=[0.0, 0.0], time_from_start=Duration(sec=2)),
        JointTrajectoryPoint(positions=[0.0], time_from_start=Duration(sec=3)),
    ]
    with pytest.raises(TrajectoryError, match=r"point 2: positions has 1 values, expected 2"):
        packed_from_cdr(serialize_message(msg), LIMITS)
