"""Trajectories the scenarios send, as the core's plain JointTrajectory (no ROS here)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from jointctl_ros.core.trajectory import JointTrajectory, TrajectoryPoint

# Times are absolute simulated seconds on the bridge's clock: every trajectory starts at a
# chosen future instant rather than "now", so the arrival time of the message does not
# matter and a run is repeatable to the sample.


def on_grid(t: float, dt: float) -> float:
    """``t`` rounded up to the next multiple of the control period ``dt`` [s]."""
    return math.ceil(t / dt - 1e-6) * dt


def move(
    joint_names: Sequence[str], q_target: npt.ArrayLike, start: float, duration: float
) -> JointTrajectory:
    """A rest-to-rest quintic (minimum-jerk) move to ``q_target`` lasting ``duration`` [s]."""
    n = len(joint_names)
    zeros = (0.0,) * n
    point = TrajectoryPoint(duration, tuple(float(x) for x in np.asarray(q_target)), zeros, zeros)
    return JointTrajectory(tuple(joint_names), (point,), start_time=start)


def via_points(
    joint_names: Sequence[str],
    q_start: npt.ArrayLike,
    waypoints: npt.ArrayLike,
    times: Sequence[float],
    start: float,
) -> JointTrajectory:
    """Quintic segments from ``q_start`` (the held reference, at rest) through
    ``waypoints`` (shape (k, n)) reached at ``times`` [s] after ``start``.

    The velocity at an inner point is the mean of the slopes of its two segments when they
    agree in sign and 0 otherwise (no overshoot between points); the acceleration there is
    0; the last point is reached at rest.
    """
    w = np.asarray(waypoints, dtype=float)
    ts = np.asarray(times, dtype=float)
    if w.ndim != 2 or w.shape[0] != ts.shape[0] or w.shape[1] != len(joint_names):
        raise ValueError(f"waypoints {w.shape} do not match times {ts.shape} / joints")
    knots = np.vstack([np.asarray(q_start, dtype=float)[None, :], w])
    knot_t = np.concatenate([[0.0], ts])
    slopes = np.diff(knots, axis=0) / np.diff(knot_t)[:, None]
    points = []
    for i in range(w.shape[0]):
        if i == w.shape[0] - 1:
            v = np.zeros(w.shape[1])
        else:
            a, b = slopes[i], slopes[i + 1]
            v = np.where(a * b > 0, 0.5 * (a + b), 0.0)
        points.append(
            TrajectoryPoint(
                float(ts[i]),
                tuple(w[i].tolist()),
                tuple(v.tolist()),
                (0.0,) * w.shape[1],
            )
        )
    return JointTrajectory(tuple(joint_names), tuple(points), start_time=start)


def sinusoid_samples(
    q0: npt.ArrayLike, amplitude: npt.ArrayLike, frequency: float, t: npt.ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """q_d = q0 + A(1 − cos 2πft) and its two derivatives at times ``t``, each (m, n).

    Starts at rest at q0 (the shape leaves the held reference without a jump) and stays on
    one side of q0.
    """
    w = 2.0 * math.pi * frequency
    tt = np.asarray(t, dtype=float)[:, None]
    a = np.asarray(amplitude, dtype=float)[None, :]
    q = np.asarray(q0, dtype=float)[None, :] + a * (1.0 - np.cos(w * tt))
    dq = a * w * np.sin(w * tt)
    ddq = a * w * w * np.cos(w * tt)
    return q, dq, ddq


def sinusoid(
    joint_names: Sequence[str],
    q0: npt.ArrayLike,
    amplitude: npt.ArrayLike,
    frequency: float,
    periods: int,
    start: float,
    spacing: float = 0.01,
) -> JointTrajectory:
    """The sinusoid of :func:`sinusoid_samples` as dense points every ``spacing`` [s],
    each with positions, velocities and accelerations (quintic segments in between)."""
    count = round(periods / frequency / spacing)
    t = spacing * np.arange(1, count + 1)
    q, dq, ddq = sinusoid_samples(q0, amplitude, frequency, t)
    points = tuple(
        TrajectoryPoint(
            float(t[i]), tuple(q[i].tolist()), tuple(dq[i].tolist()), tuple(ddq[i].tolist())
        )
        for i in range(count)
    )
    return JointTrajectory(tuple(joint_names), points, start_time=start)
