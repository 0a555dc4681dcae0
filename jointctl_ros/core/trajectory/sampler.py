"""Joint trajectory sampling with joint_trajectory_controller semantics, as plain data.

The node converts ``trajectory_msgs/JointTrajectory`` into :class:`JointTrajectory`;
:class:`TrajectorySampler` validates it, joins it to the current reference and turns it
into a desired motion (q_d, q̇_d, q̈_d) at any instant.

Interpolation follows the fields the points give: positions -> linear, + velocities ->
cubic Hermite, + accelerations -> quintic. After the last point the reference holds the
last positions with zero velocity and acceleration; when the last point has a non-zero
velocity (or the segments are linear) the reference velocity jumps to zero there, as in
joint_trajectory_controller.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from jointctl_ros.core.exceptions import TrajectoryError
from jointctl_ros.core.reference import Reference
from jointctl_ros.core.trajectory.splines import SegmentKind, evaluate, segment_coefficients


@dataclass(frozen=True)
class TrajectoryPoint:
    """One waypoint. Empty ``velocities``/``accelerations`` mean "not given"."""

    time_from_start: float  # [s]
    positions: tuple[float, ...]  # [rad], one per JointTrajectory.joint_names entry
    velocities: tuple[float, ...] = ()  # [rad/s]
    accelerations: tuple[float, ...] = ()  # [rad/s²]


@dataclass(frozen=True)
class JointTrajectory:
    """A goal for some or all of the controller's joints.

    ``start_time`` is absolute [s] in the controller's time base; 0.0 means "start now".
    """

    joint_names: tuple[str, ...]
    points: tuple[TrajectoryPoint, ...]
    start_time: float = 0.0


def _vector(value: npt.ArrayLike, n: int, what: str) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"{what} must have shape ({n},), got {arr.shape}")
    return arr


class TrajectorySampler:
    """Holds the running trajectory of the controller's n joints and samples it.

    Args:
        joint_names: the controller's joints, in its order.
        position_lower, position_upper: shape (n,) [rad]; ±inf for unlimited joints.
        velocity_limit: shape (n,) [rad/s]; 0 or inf means no limit.
    """

    def __init__(
        self,
        joint_names: Sequence[str],
        position_lower: npt.ArrayLike,
        position_upper: npt.ArrayLike,
        velocity_limit: npt.ArrayLike,
    ) -> None:
        names = tuple(joint_names)
        n = len(names)
        if n == 0 or len(set(names)) != n:
            raise ValueError(f"joint_names must be non-empty and unique, got {names}")
        self._names = names
        self._index = {name: i for i, name in enumerate(names)}
        self._lower = _vector(position_lower, n, "position_lower")
        self._upper = _vector(position_upper, n, "position_upper")
        vmax = _vector(velocity_limit, n, "velocity_limit")
        self._vmax = np.where(vmax > 0.0, vmax, np.inf)  # URDFs write 0 for "no limit"
        # Knot times (absolute [s]) and per-segment coefficients, shape (m, 6, 3, n);
        # no knots while merely holding.
        self._times: list[float] = []
        self._coeffs = np.zeros((0, 6, 3, n))
        self._final: np.ndarray | None = None  # held after the end; None = no reference yet
        self._work = np.zeros((3, n))
        # The Reference last given the rest values (_final, 0, 0) since the motion last
        # changed: sampling into it again at rest writes nothing (the steady hold).
        self._at_rest_in: Reference | None = None

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self._names

    @property
    def has_reference(self) -> bool:
        return self._final is not None

    @property
    def end_time(self) -> float | None:
        """Absolute time [s] of the last point of the latest trajectory; None while holding."""
        return self._times[-1] if self._times else None

    def is_active(self, now: float) -> bool:
        """Whether a trajectory is still running at ``now`` [s]."""
        return bool(self._times) and now < self._times[-1]

    # ------------------------------------------------------------------ validation

    def validate(self, traj: JointTrajectory, now: float) -> None:
        """Raise :class:`TrajectoryError` saying what is wrong and where; else return."""
        if not math.isfinite(now):
            raise TrajectoryError(f"now must be finite (got {now})")
        if not math.isfinite(traj.start_time):
            raise TrajectoryError(f"start_time must be finite (got {traj.start_time})")
        if not traj.points:
            raise TrajectoryError("trajectory has no points")
        names = tuple(traj.joint_names)
        if not names:
            raise TrajectoryError("trajectory has no joint_names")
        unknown = [name for name in names if name not in self._index]
        if unknown:
            raise TrajectoryError(
                f"unknown joint(s) {', '.join(map(repr, unknown))}; "
                f"known joints: {', '.join(self._names)}"
            )
        duplicates = sorted({name for name in names if names.count(name) > 1})
        if duplicates:
            raise TrajectoryError(f"duplicate joint name(s): {', '.join(map(repr, duplicates))}")
        cols = [self._index[name] for name in names]
        has_vel = bool(traj.points[0].velocities)
        has_acc = bool(traj.points[0].accelerations)
        previous = -math.inf
        for i, point in enumerate(traj.points):
            fields = {"positions": point.positions}
            if point.velocities:
                fields["velocities"] = point.velocities
            if point.accelerations:
                fields["accelerations"] = point.accelerations
            for field, values in fields.items():
                if len(values) != len(names):
                    raise TrajectoryError(
                        f"point {i}: {field} has {len(values)} values, expected {len(names)} "
                        f"(one per joint name)"
                    )
            if point.accelerations and not point.velocities:
                raise TrajectoryError(f"point {i}: accelerations given without velocities")
            if bool(point.velocities) != has_vel or bool(point.accelerations) != has_acc:
                raise TrajectoryError(
                    f"point {i}: gives different fields than point 0 "
                    f"(all points must give velocities, or none; the same for accelerations)"
                )
            for field, values in fields.items():
                for name, value in zip(names, values, strict=True):
                    if not math.isfinite(value):
                        raise TrajectoryError(
                            f"point {i}: {field} of joint {name!r} is not finite ({value})"
                        )
            t = point.time_from_start
            if not math.isfinite(t) or t < 0.0:
                raise TrajectoryError(
                    f"point {i}: time_from_start must be finite and >= 0 (got {t})"
                )
            if i == 0 and t <= 0.0:
                raise TrajectoryError(
                    "point 0: time_from_start must be > 0 so the motion can leave the current "
                    f"reference without a jump (got {t})"
                )
            if t <= previous:
                raise TrajectoryError(
                    f"times must strictly increase: point {i} time_from_start {t} s "
                    f"is not after point {i - 1} ({previous} s)"
                )
            previous = t
            for name, col, value in zip(names, cols, point.positions, strict=True):
                if not self._lower[col] <= value <= self._upper[col]:
                    raise TrajectoryError(
                        f"point {i}: position of joint {name!r} = {value} is outside its limits "
                        f"[{self._lower[col]}, {self._upper[col]}]"
                    )
            for name, col, value in zip(names, cols, point.velocities, strict=False):
                if abs(value) > self._vmax[col]:
                    raise TrajectoryError(
                        f"point {i}: velocity of joint {name!r} = {value} exceeds its limit "
                        f"±{self._vmax[col]}"
                    )
        if traj.start_time != 0.0:
            end = traj.start_time + traj.points[-1].time_from_start
            # "<=" rather than "<": a trajectory ending exactly now has no segment left to run.
            if end <= now:
                raise TrajectoryError(
                    f"trajectory lies entirely in the past: start_time {traj.start_time} s + "
                    f"last time_from_start {traj.points[-1].time_from_start} s = {end} s "
                    f"is not after now ({now} s)"
                )

    # ------------------------------------------------------------------ commands

    def set_trajectory(self, traj: JointTrajectory, now: float, measured_q: npt.ArrayLike) -> None:
        """Validate ``traj`` and replace the current motion with it.

        The new motion starts from the reference sampled at ``now`` [s] (or from
        ``measured_q``, shape (n,) [rad], at rest when there is no reference yet). When
        invalid, raises :class:`TrajectoryError` and changes nothing.
        """
        self.validate(traj, now)
        n = len(self._names)
        if self._final is None:
            q_meas = np.array(measured_q, dtype=float)
            if q_meas.shape != (n,) or not np.all(np.isfinite(q_meas)):
                raise TrajectoryError(f"measured_q must be {n} finite values, got {q_meas}")
            current = Reference.hold(q_meas)
        else:
            current = self.sample(now, Reference.zeros(n))
        cols = [self._index[name] for name in traj.joint_names]
        start = now if traj.start_time == 0.0 else traj.start_time
        if start > now:
            # Wait at rest where the reference is; the first segment begins at ``start``.
            times, knots = [now, start], [Reference.hold(current.q), Reference.hold(current.q)]
        else:
            # Named joints leave with the reference's velocity and acceleration; the others
            # are held at their reference position, at rest, for the whole trajectory.
            start_knot = Reference.hold(current.q)
            start_knot.dq[cols] = current.dq[cols]
            start_knot.ddq[cols] = current.ddq[cols]
            times, knots = [now], [start_knot]
        for point in traj.points:
            t = start + point.time_from_start
            if t <= now:  # already passed: the first segment heads for the next future point
                continue
            knot = Reference.hold(current.q)
            knot.q[cols] = point.positions
            if point.velocities:
                knot.dq[cols] = point.velocities
            if point.accelerations:
                knot.ddq[cols] = point.accelerations
            times.append(t)
            knots.append(knot)

        first = traj.points[0]
        if first.accelerations:
            kind = SegmentKind.QUINTIC
        elif first.velocities:
            kind = SegmentKind.CUBIC
        else:
            kind = SegmentKind.LINEAR
        coeffs = segment_coefficients(
            np.array([k.q for k in knots]),
            np.array([k.dq for k in knots]),
            np.array([k.ddq for k in knots]),
            np.diff(times),
            kind,
        )
        self._times, self._coeffs, self._final = times, coeffs, knots[-1].q.copy()
        self._at_rest_in = None

    def hold(self, q: npt.ArrayLike) -> None:
        """Stop any trajectory and hold ``q``, shape (n,) [rad], at rest."""
        q_arr = _vector(q, len(self._names), "q")
        if not np.all(np.isfinite(q_arr)):
            raise TrajectoryError(f"hold position must be finite, got {q_arr}")
        self._times, self._coeffs = [], self._coeffs[:0]
        self._final = q_arr
        self._at_rest_in = None

    def hold_current(self, now: float) -> None:
        """Stop any trajectory and hold the reference position sampled at ``now`` [s]."""
        self.hold(self.sample(now, Reference.zeros(len(self._names))).q)

    # ------------------------------------------------------------------ sampling

    def sample(self, now: float, out: Reference) -> Reference:
        """Write q_d [rad], q̇_d [rad/s], q̈_d [rad/s²] at ``now`` [s] into ``out``, shape (n,).

        Times before the trajectory was set are clamped to its start. At rest (holding, or
        past the end) ``out`` is written once: sampling into the same ``out`` again writes
        nothing until the motion changes, so only the sampler may write ``out``'s arrays.
        """
        times = self._times
        if not times or now > times[-1]:
            if out is not self._at_rest_in:
                if self._final is None:
                    raise TrajectoryError("no reference yet: call hold() or set_trajectory() first")
                out.q[:] = self._final
                out.dq.fill(0.0)
                out.ddq.fill(0.0)
                self._at_rest_in = out
            return out
        k = min(max(bisect_right(times, now) - 1, 0), len(times) - 2)
        work = evaluate(self._coeffs[k], max(now - times[k], 0.0), self._work)
        out.q[:] = work[0]
        out.dq[:] = work[1]
        out.ddq[:] = work[2]
        return out
