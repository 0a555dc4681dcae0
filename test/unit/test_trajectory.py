"""TrajectorySampler: interpolation, joining to the current reference, validation."""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jointctl_ros.core.exceptions import TrajectoryError
from jointctl_ros.core.reference import Reference
from jointctl_ros.core.trajectory import JointTrajectory, TrajectoryPoint, TrajectorySampler

NAMES = tuple(f"j{i}" for i in range(1, 8))
N = len(NAMES)
LOWER = np.full(N, -2.9)
UPPER = np.full(N, 2.9)
VMAX = np.full(N, 10.0)
Q0 = np.linspace(-0.6, 0.6, N)  # where the robot "is" before the first trajectory
KINDS = ("linear", "cubic", "quintic")


def make_sampler(vmax: np.ndarray = VMAX) -> TrajectorySampler:
    return TrajectorySampler(NAMES, LOWER, UPPER, vmax)


def at(sampler: TrajectorySampler, t: float) -> Reference:
    return sampler.sample(t, Reference.zeros(N))


def point(t: float, q, v=None, a=None) -> TrajectoryPoint:
    return TrajectoryPoint(
        t,
        tuple(float(x) for x in q),
        () if v is None else tuple(float(x) for x in v),
        () if a is None else tuple(float(x) for x in a),
    )


def waypoints(kind: str, times=(1.0, 2.5, 3.0), seed: int = 0) -> JointTrajectory:
    """A full-arm trajectory whose points give the fields of ``kind``."""
    rng = np.random.default_rng(seed)
    pts = []
    for t in times:
        q = rng.uniform(-2.0, 2.0, N)
        v = rng.uniform(-1.5, 1.5, N) if kind != "linear" else None
        a = rng.uniform(-3.0, 3.0, N) if kind == "quintic" else None
        pts.append(point(t, q, v, a))
    return JointTrajectory(NAMES, tuple(pts))


def started(kind: str, now: float = 1.0, **kw) -> tuple[TrajectorySampler, JointTrajectory]:
    sampler = make_sampler()
    sampler.hold(Q0)
    traj = waypoints(kind, **kw)
    sampler.set_trajectory(traj, now, Q0)
    return sampler, traj


# ---------------------------------------------------------------------- interpolation


@pytest.mark.parametrize("kind", KINDS)
def test_segments_hit_the_knots(kind: str) -> None:
    now = 1.0
    sampler, traj = started(kind, now)
    start = at(sampler, now)
    np.testing.assert_allclose(start.q, Q0, atol=1e-12)
    for p in traj.points:
        ref = at(sampler, now + p.time_from_start)
        np.testing.assert_allclose(ref.q, p.positions, atol=1e-9)
        if kind != "linear":
            np.testing.assert_allclose(ref.dq, p.velocities, atol=1e-8)
        if kind == "quintic":
            np.testing.assert_allclose(ref.ddq, p.accelerations, atol=1e-7)


@pytest.mark.parametrize("kind", KINDS)
def test_continuity_across_knots(kind: str) -> None:
    now = 1.0
    sampler, traj = started(kind, now)
    h = 1e-7
    # Across a knot a continuous quantity changes by at most 2 h sup|its derivative|;
    # 1e3 bounds every derivative of these trajectories with a wide margin.
    tol = 2 * h * 1e3
    orders = {"linear": 1, "cubic": 2, "quintic": 3}[kind]
    for p in traj.points[:-1]:
        t = now + p.time_from_start
        before, after = at(sampler, t - h), at(sampler, t + h)
        pairs = [(before.q, after.q), (before.dq, after.dq), (before.ddq, after.ddq)]
        for b, a in pairs[:orders]:
            assert np.max(np.abs(a - b)) < tol
        if orders < 3:  # the next derivative does jump: the check above is sensitive
            b, a = pairs[orders]
            assert np.max(np.abs(a - b)) > 100 * tol


@pytest.mark.parametrize("kind", KINDS)
def test_derivatives_match_finite_differences(kind: str) -> None:
    now = 1.0
    sampler, traj = started(kind, now)
    knots = [now] + [now + p.time_from_start for p in traj.points]
    h = 1e-5
    for t0, t1 in itertools.pairwise(knots):
        for s in (0.2, 0.5, 0.8):  # inside the segment, away from the knots
            t = t0 + s * (t1 - t0)
            lo, mid, hi = at(sampler, t - h), at(sampler, t), at(sampler, t + h)
            np.testing.assert_allclose(mid.dq, (hi.q - lo.q) / (2 * h), atol=1e-5)
            np.testing.assert_allclose(mid.ddq, (hi.dq - lo.dq) / (2 * h), atol=1e-5)


def test_quintic_rest_to_rest_is_minimum_jerk() -> None:
    sampler = make_sampler()
    sampler.hold(Q0)
    q1 = -Q0 + 0.3
    duration, now = 2.0, 5.0
    zeros = np.zeros(N)
    sampler.set_trajectory(JointTrajectory(NAMES, (point(duration, q1, zeros, zeros),)), now, Q0)
    for s in np.linspace(0.0, 1.0, 41):
        ref = at(sampler, now + s * duration)
        step = q1 - Q0
        np.testing.assert_allclose(
            ref.q, Q0 + step * (10 * s**3 - 15 * s**4 + 6 * s**5), atol=1e-12
        )
        dq = step * (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
        ddq = step * (60 * s - 180 * s**2 + 120 * s**3) / duration**2
        np.testing.assert_allclose(ref.dq, dq, atol=1e-11)
        np.testing.assert_allclose(ref.ddq, ddq, atol=1e-10)


@pytest.mark.parametrize("kind", KINDS)
def test_holds_last_point_after_the_end(kind: str) -> None:
    now = 1.0
    sampler, traj = started(kind, now)
    end = now + traj.points[-1].time_from_start
    assert sampler.end_time == pytest.approx(end)
    dirty = Reference(np.full(N, 7.0), np.full(N, 7.0), np.full(N, 7.0))  # reused buffer
    for t in (end + 1e-6, end + 0.5, end + 100.0):
        ref = sampler.sample(t, dirty)
        np.testing.assert_array_equal(ref.q, traj.points[-1].positions)
        np.testing.assert_array_equal(ref.dq, np.zeros(N))
        np.testing.assert_array_equal(ref.ddq, np.zeros(N))


def test_holds_current_reference_until_a_future_start() -> None:
    sampler = make_sampler()
    sampler.hold(Q0)
    q1 = Q0 + 0.5
    sampler.set_trajectory(JointTrajectory(NAMES, (point(1.0, q1),), start_time=3.0), 1.0, Q0)
    for t in (1.0, 1.7, 2.999):
        ref = at(sampler, t)
        np.testing.assert_array_equal(ref.q, Q0)
        np.testing.assert_array_equal(ref.dq, np.zeros(N))
    np.testing.assert_allclose(at(sampler, 3.0).q, Q0, atol=1e-12)  # the motion leaves from here
    np.testing.assert_allclose(at(sampler, 3.5).q, Q0 + 0.25, atol=1e-12)  # linear from t=3
    np.testing.assert_allclose(at(sampler, 4.0).q, q1, atol=1e-12)
    assert sampler.end_time == pytest.approx(4.0)


# ---------------------------------------------------------------------- joining


@pytest.mark.parametrize("kind", KINDS)
def test_replacement_mid_motion_is_continuous(kind: str) -> None:
    sampler, _ = started(kind, 1.0)
    t_r = 2.7  # inside the second segment, everything moving
    before = at(sampler, t_r)
    assert np.max(np.abs(before.dq)) > 0.1
    new = waypoints(kind, times=(0.8, 1.6), seed=7)
    sampler.set_trajectory(new, t_r, np.full(N, 9.0))  # measured_q is unused once referenced
    after = at(sampler, t_r)
    np.testing.assert_allclose(after.q, before.q, atol=1e-12)
    if kind != "linear":
        np.testing.assert_allclose(after.dq, before.dq, atol=1e-12)
    if kind == "quintic":
        np.testing.assert_allclose(after.ddq, before.ddq, atol=1e-12)
    np.testing.assert_allclose(at(sampler, t_r + 0.8).q, new.points[0].positions, atol=1e-9)


@pytest.mark.parametrize("kind", ["cubic", "quintic"])
def test_partial_goal_keeps_other_joints_at_their_reference(kind: str) -> None:
    sampler, _ = started(kind, 1.0)
    t_r = 2.0
    before = at(sampler, t_r)
    goal = JointTrajectory(
        ("j5", "j2"),
        (point(0.5, [0.1, -0.2], [0.3, 0.0], [0.0, 0.0] if kind == "quintic" else None),),
    )
    sampler.set_trajectory(goal, t_r, Q0)
    named, others = [4, 1], [0, 2, 3, 5, 6]
    for t in (t_r, t_r + 0.25, t_r + 0.5, t_r + 3.0):
        ref = at(sampler, t)
        np.testing.assert_array_equal(ref.q[others], before.q[others])
        np.testing.assert_array_equal(ref.dq[others], np.zeros(len(others)))
        np.testing.assert_array_equal(ref.ddq[others], np.zeros(len(others)))
    np.testing.assert_allclose(at(sampler, t_r).dq[named], before.dq[named], atol=1e-12)
    np.testing.assert_allclose(at(sampler, t_r + 0.5).q[named], [0.1, -0.2], atol=1e-12)
    np.testing.assert_allclose(at(sampler, t_r + 0.5).dq[named], [0.3, 0.0], atol=1e-12)


def test_stamp_in_the_past_drops_passed_points_without_a_jump() -> None:
    sampler = make_sampler()
    sampler.hold(Q0)
    now = 10.0
    far, q2, q3 = np.full(N, 2.5), np.full(N, 0.4), np.full(N, -0.4)
    traj = JointTrajectory(NAMES, (point(1.0, far), point(3.0, q2), point(4.0, q3)), start_time=8.0)
    sampler.set_trajectory(traj, now, Q0)
    np.testing.assert_allclose(at(sampler, now).q, Q0, atol=1e-12)  # no jump to ``far``
    np.testing.assert_allclose(at(sampler, 10.5).q, (Q0 + q2) / 2, atol=1e-12)  # now -> point 1
    np.testing.assert_allclose(at(sampler, 11.0).q, q2, atol=1e-12)
    np.testing.assert_allclose(at(sampler, 12.0).q, q3, atol=1e-12)
    assert sampler.end_time == pytest.approx(12.0)


def test_first_trajectory_starts_from_measured_q() -> None:
    sampler = make_sampler()
    with pytest.raises(TrajectoryError, match=r"no reference yet: call hold\(\)"):
        at(sampler, 0.0)
    measured = Q0 - 0.1
    sampler.set_trajectory(waypoints("cubic"), 2.0, measured)
    ref = at(sampler, 2.0)
    np.testing.assert_allclose(ref.q, measured, atol=1e-12)
    np.testing.assert_array_equal(ref.dq, np.zeros(N))


def test_bad_measured_q_is_refused_without_a_reference() -> None:
    sampler = make_sampler()
    with pytest.raises(TrajectoryError, match="measured_q"):
        sampler.set_trajectory(waypoints("linear"), 0.0, np.full(N, np.nan))
    with pytest.raises(TrajectoryError, match="no reference yet"):
        at(sampler, 0.0)


def test_hold_and_hold_current() -> None:
    sampler, _ = started("quintic", 1.0)
    mid = at(sampler, 2.0)
    sampler.hold_current(2.0)
    assert sampler.end_time is None
    for t in (2.0, 50.0):
        ref = at(sampler, t)
        np.testing.assert_array_equal(ref.q, mid.q)
        np.testing.assert_array_equal(ref.dq, np.zeros(N))
    sampler.hold(Q0)
    np.testing.assert_array_equal(at(sampler, 3.0).q, Q0)
    assert sampler.joint_names == NAMES


def test_sample_writes_into_out() -> None:
    sampler, _ = started("cubic", 1.0)
    out = Reference.zeros(N)
    q_buf = out.q
    assert sampler.sample(1.5, out) is out
    assert out.q is q_buf and np.all(out.q != 0.0)


def test_zero_or_inf_velocity_limit_means_unlimited() -> None:
    vmax = VMAX.copy()
    vmax[0], vmax[1] = 0.0, np.inf
    sampler = make_sampler(vmax)
    v = np.zeros(N)
    v[0], v[1] = 50.0, -50.0
    sampler.validate(JointTrajectory(NAMES, (point(1.0, Q0, v),)), 0.0)
    v[2] = 10.5
    with pytest.raises(TrajectoryError, match=r"velocity of joint 'j3' = 10.5 exceeds"):
        sampler.validate(JointTrajectory(NAMES, (point(1.0, Q0, v),)), 0.0)


# ---------------------------------------------------------------------- rejection


def _with(index: int, value: float, q=Q0) -> tuple[float, ...]:
    out = [float(x) for x in q]
    out[index] = value
    return tuple(out)


Z = (0.0,) * N
P = tuple(float(x) for x in Q0)
REJECTIONS: dict[str, tuple[Callable[[], JointTrajectory], str]] = {
    "no points": (lambda: JointTrajectory(NAMES, ()), r"trajectory has no points"),
    "no names": (lambda: JointTrajectory((), (TrajectoryPoint(1.0, ()),)), r"no joint_names"),
    "unknown joint": (
        lambda: JointTrajectory(("j1", "elbow"), (TrajectoryPoint(1.0, (0.0, 0.0)),)),
        r"unknown joint\(s\) 'elbow'; known joints: j1, j2, j3, j4, j5, j6, j7",
    ),
    "duplicate joint": (
        lambda: JointTrajectory(("j2", "j2"), (TrajectoryPoint(1.0, (0.0, 0.0)),)),
        r"duplicate joint name\(s\): 'j2'",
    ),
    "positions length": (
        lambda: JointTrajectory(NAMES, (TrajectoryPoint(1.0, P), TrajectoryPoint(2.0, P[:3]))),
        r"point 1: positions has 3 values, expected 7",
    ),
    "velocities length": (
        lambda: JointTrajectory(NAMES, (TrajectoryPoint(1.0, P, Z[:2]),)),
        r"point 0: velocities has 2 values, expected 7",
    ),
    "accelerations length": (
        lambda: JointTrajectory(NAMES, (TrajectoryPoint(1.0, P, Z, Z[:6]),)),
        r"point 0: accelerations has 6 values, expected 7",
    ),
    "accelerations without velocities": (
        lambda: JointTrajectory(NAMES, (TrajectoryPoint(1.0, P, (), Z),)),
        r"point 0: accelerations given without velocities",
    ),
    "mixed velocities": (
        lambda: JointTrajectory(NAMES, (TrajectoryPoint(1.0, P, Z), TrajectoryPoint(2.0, P))),
        r"point 1: gives different fields than point 0",
    ),
    "mixed accelerations": (
        lambda: JointTrajectory(NAMES, (TrajectoryPoint(1.0, P, Z), TrajectoryPoint(2.0, P, Z, Z))),
        r"point 1: gives different fields than point 0",
    ),
    "nan position": (
        lambda: JointTrajectory(NAMES, (TrajectoryPoint(1.0, _with(3, np.nan)),)),
        r"point 0: positions of joint 'j4' is not finite \(nan\)",
    ),
    "inf velocity": (
        lambda: JointTrajectory(
            NAMES, (TrajectoryPoint(1.0, P, Z), TrajectoryPoint(2.0, P, _with(6, np.inf, Z)))
        ),
        r"point 1: velocities of joint 'j7' is not finite \(inf\)",
    ),
    "nan acceleration": (
        lambda: JointTrajectory(NAMES, (TrajectoryPoint(1.0, P, Z, _with(0, np.nan, Z)),)),
        r"point 0: accelerations of joint 'j1' is not finite",
    ),
    "nan time": (
        lambda: JointTrajectory(NAMES, (TrajectoryPoint(1.0, P), TrajectoryPoint(np.nan, P))),
        r"point 1: time_from_start must be finite and >= 0 \(got nan\)",
    ),
    "negative time": (
        lambda: JointTrajectory(NAMES, (TrajectoryPoint(-1.0, P),)),
        r"point 0: time_from_start must be finite and >= 0 \(got -1.0\)",
    ),
    "first time zero": (
        lambda: JointTrajectory(NAMES, (TrajectoryPoint(0.0, P), TrajectoryPoint(1.0, P))),
        r"point 0: time_from_start must be > 0",
    ),
    "times not increasing": (
        lambda: JointTrajectory(
            NAMES, (TrajectoryPoint(1.0, P), TrajectoryPoint(2.0, P), TrajectoryPoint(2.0, P))
        ),
        r"times must strictly increase: point 2 time_from_start 2.0 s is not after point 1 "
        r"\(2.0 s\)",
    ),
    "times decreasing": (
        lambda: JointTrajectory(NAMES, (TrajectoryPoint(1.5, P), TrajectoryPoint(0.5, P))),
        r"point 1 time_from_start 0.5 s is not after point 0 \(1.5 s\)",
    ),
    "above upper limit": (
        lambda: JointTrajectory(NAMES, (TrajectoryPoint(1.0, _with(2, 3.0)),)),
        r"point 0: position of joint 'j3' = 3.0 is outside its limits \[-2.9, 2.9\]",
    ),
    "below lower limit": (
        lambda: JointTrajectory(
            ("j6",), (TrajectoryPoint(1.0, (0.0,)), TrajectoryPoint(2, (-3.5,)))
        ),
        r"point 1: position of joint 'j6' = -3.5 is outside its limits",
    ),
    "velocity limit": (
        lambda: JointTrajectory(NAMES, (TrajectoryPoint(1.0, P, _with(4, -12.0, Z)),)),
        r"point 0: velocity of joint 'j5' = -12.0 exceeds its limit ±10.0",
    ),
    "entirely in the past": (
        lambda: JointTrajectory(NAMES, (TrajectoryPoint(1.0, P),), start_time=2.0),
        r"trajectory lies entirely in the past: .* = 3.0 s is not after now \(4.0 s\)",
    ),
    "non-finite start_time": (
        lambda: JointTrajectory(NAMES, (TrajectoryPoint(1.0, P),), start_time=np.inf),
        r"start_time must be finite",
    ),
}


@pytest.mark.parametrize("case", list(REJECTIONS))
def test_rejections_name_what_and_where(case: str) -> None:
    make, message = REJECTIONS[case]
    now = 4.0
    with pytest.raises(TrajectoryError, match=message):
        make_sampler().validate(make(), now)


@pytest.mark.parametrize("case", list(REJECTIONS))
def test_rejected_trajectory_leaves_the_motion_unchanged(case: str) -> None:
    make, message = REJECTIONS[case]
    now = 4.0
    sampler, _ = started("quintic", now - 1.0)
    probes = [now, now + 0.3, now + 1.0, now + 10.0]
    before = [at(sampler, t) for t in probes]
    end = sampler.end_time
    with pytest.raises(TrajectoryError, match=message):
        sampler.set_trajectory(make(), now, Q0 + 1.0)
    assert sampler.end_time == end
    for t, ref in zip(probes, before, strict=True):
        after = at(sampler, t)
        np.testing.assert_array_equal(after.q, ref.q)
        np.testing.assert_array_equal(after.dq, ref.dq)
        np.testing.assert_array_equal(after.ddq, ref.ddq)


def test_rejected_first_trajectory_leaves_no_reference() -> None:
    sampler = make_sampler()
    with pytest.raises(TrajectoryError):
        sampler.set_trajectory(REJECTIONS["velocity limit"][0](), 0.0, Q0)
    with pytest.raises(TrajectoryError, match="no reference yet"):
        at(sampler, 0.0)


# ---------------------------------------------------------------------- property


@st.composite
def trajectories(draw: st.DrawFn, now: float) -> JointTrajectory:
    names = tuple(draw(st.permutations(NAMES))[: draw(st.integers(1, N))])
    kind = draw(st.sampled_from(KINDS))
    count = draw(st.integers(1, 5))
    gaps = draw(st.lists(st.floats(0.02, 3.0), min_size=count, max_size=count))
    times = np.cumsum(gaps)
    vals = st.floats(-2.9, 2.9)
    pts = []
    for t in times:
        q = draw(st.lists(vals, min_size=len(names), max_size=len(names)))
        v = draw(st.lists(st.floats(-10, 10), min_size=len(names), max_size=len(names)))
        a = draw(st.lists(st.floats(-100, 100), min_size=len(names), max_size=len(names)))
        pts.append(
            point(float(t), q, v if kind != "linear" else None, a if kind == "quintic" else None)
        )
    # start now, in the future, or in the past but ending after now
    offset = draw(st.one_of(st.just(None), st.floats(-float(times[-1]) + 1e-3, 5.0)))
    start = 0.0 if offset is None else now + offset
    return JointTrajectory(names, tuple(pts), start_time=start)


@settings(max_examples=200, deadline=None)
@given(trajectories(now=20.0), trajectories(now=20.5))
def test_random_trajectories_are_finite_and_hit_their_knots(traj, traj2) -> None:
    # Random knots imply any speed: the limits have tests of their own.
    sampler = make_sampler(np.full(N, np.inf))
    now, t_r = 20.0, 20.5
    sampler.set_trajectory(traj, now, Q0)
    # replace mid-motion by a second random trajectory, so it starts from a moving reference
    before = at(sampler, t_r)
    sampler.set_trajectory(traj2, t_r, Q0)
    np.testing.assert_allclose(at(sampler, t_r).q, before.q, atol=1e-9)
    start = t_r if traj2.start_time == 0.0 else traj2.start_time
    cols = [NAMES.index(name) for name in traj2.joint_names]
    end = sampler.end_time
    assert end is not None
    for t in np.linspace(t_r - 0.1, end + 1.0, 97):
        ref = at(sampler, float(t))
        assert np.all(np.isfinite(ref.q)) and np.all(np.isfinite(ref.dq))
        assert np.all(np.isfinite(ref.ddq))
    for p in traj2.points:
        t = start + p.time_from_start
        if t <= t_r:
            continue  # passed before the trajectory arrived: dropped
        ref = at(sampler, t)
        np.testing.assert_allclose(ref.q[cols], p.positions, atol=1e-8)
        if p.velocities:
            np.testing.assert_allclose(ref.dq[cols], p.velocities, atol=1e-6)
        if p.accelerations:
            np.testing.assert_allclose(ref.ddq[cols], p.accelerations, atol=1e-4)
