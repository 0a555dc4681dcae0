"""Path and goal tolerances of a trajectory goal, with joint_trajectory_controller semantics."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from jointctl_ros.core.exceptions import TrajectoryError

#: outcome codes, equal to control_msgs/action/FollowJointTrajectory_Result's
SUCCESSFUL = 0
INVALID_GOAL = -1
INVALID_JOINTS = -2
OLD_HEADER_TIMESTAMP = -3
PATH_TOLERANCE_VIOLATED = -4
GOAL_TOLERANCE_VIOLATED = -5
#: a goal override that removes a tolerance
ERASE = -1.0


@dataclass(frozen=True)
class JointToleranceOverride:
    """One entry of a goal's path_tolerance or goal_tolerance (JointTolerance.msg)."""

    name: str
    position: float = 0.0  # [rad]
    velocity: float = 0.0  # [rad/s]
    acceleration: float = 0.0  # [rad/s²]; accepted, not checked


def _readonly(values: npt.ArrayLike, n: int, what: str) -> np.ndarray:
    arr = np.array(values, dtype=float)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr < 0.0):
        raise ValueError(f"{what} must be {n} finite values >= 0, got {arr}")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True)
class Tolerances:
    """Per-joint tolerances, shape (n,), in the controller's joint order; 0 = not checked.

    Build with :meth:`create`; the arrays are read-only.
    """

    path_position: np.ndarray  # [rad]
    path_velocity: np.ndarray  # [rad/s]
    goal_position: np.ndarray  # [rad]
    goal_velocity: np.ndarray  # [rad/s], the stopped-velocity tolerance by default
    goal_time: float  # [s] after the last point; 0 = wait for the goal tolerance for ever

    @classmethod
    def create(
        cls,
        path_position: npt.ArrayLike,
        path_velocity: npt.ArrayLike,
        goal_position: npt.ArrayLike,
        goal_velocity: npt.ArrayLike,
        goal_time: float,
    ) -> Tolerances:
        n = np.shape(path_position)[0] if np.ndim(path_position) else 0
        if not (math.isfinite(goal_time) and goal_time >= 0.0):
            raise ValueError(f"goal_time must be finite and >= 0, got {goal_time}")
        return cls(
            _readonly(path_position, n, "path_position"),
            _readonly(path_velocity, n, "path_velocity"),
            _readonly(goal_position, n, "goal_position"),
            _readonly(goal_velocity, n, "goal_velocity"),
            float(goal_time),
        )

    @property
    def n(self) -> int:
        return len(self.path_position)


def resolve(default: float, requested: float, what: str) -> float:
    """JTC's rule for one override: > 0 replaces, 0 keeps ``default``, -1 removes (0)."""
    if not math.isfinite(requested):
        raise TrajectoryError(f"{what} must be finite (got {requested})")
    if requested > 0.0:
        return float(requested)
    if requested == 0.0:
        return default
    # JTC compares against -1 with a float epsilon; the same here.
    if abs(requested - ERASE) < np.finfo(np.float32).eps:
        return 0.0
    raise TrajectoryError(
        f"{what} = {requested} is not a tolerance: use > 0, 0 (default) or -1 (no limit)"
    )


def with_overrides(
    defaults: Tolerances,
    joint_names: Sequence[str],
    path: Iterable[JointToleranceOverride] = (),
    goal: Iterable[JointToleranceOverride] = (),
    goal_time: float = 0.0,
) -> Tolerances:
    """The tolerances of one goal: ``defaults`` overridden by the goal's own entries.

    Raises TrajectoryError naming the entry when a joint is unknown or a value illegal.
    """
    index = {name: i for i, name in enumerate(joint_names)}
    arrays = {
        "path_position": defaults.path_position.copy(),
        "path_velocity": defaults.path_velocity.copy(),
        "goal_position": defaults.goal_position.copy(),
        "goal_velocity": defaults.goal_velocity.copy(),
    }
    for field, entries in (("path", path), ("goal", goal)):
        for entry in entries:
            if entry.name not in index:
                raise TrajectoryError(
                    f"{field}_tolerance names unknown joint {entry.name!r}; "
                    f"known joints: {', '.join(joint_names)}"
                )
            i = index[entry.name]
            for quantity in ("position", "velocity"):
                key = f"{field}_{quantity}"
                arrays[key][i] = resolve(
                    float(arrays[key][i]),
                    getattr(entry, quantity),
                    f"{field}_tolerance {quantity} of joint {entry.name!r}",
                )
            resolve(0.0, entry.acceleration, f"{field}_tolerance acceleration of {entry.name!r}")
    time_tolerance = resolve(defaults.goal_time, goal_time, "goal_time_tolerance")
    return Tolerances.create(goal_time=time_tolerance, **arrays)


@dataclass(frozen=True)
class Outcome:
    """How a goal ended: a FollowJointTrajectory error code, a reason in words, and the
    state: succeeded | aborted | canceled | preempted."""

    code: int
    message: str
    state: str = "succeeded"

    @property
    def succeeded(self) -> bool:
        return self.code == SUCCESSFUL


class ToleranceMonitor:
    """Checks the running goal's tolerances once per cycle; allocates nothing per cycle.

    While the trajectory runs (now < time of its last point) every cycle checks the *path*
    tolerance: |q_d − q| ≤ position and |q̇_d − q̇| ≤ velocity for every joint whose
    tolerance is > 0 (0: not checked). From the last point's time on, the *goal* tolerance
    decides: within it (position, and velocity ≤ the stopped-velocity tolerance) the goal
    succeeds; outside it the goal fails once ``goal_time`` [s] has passed since the last
    point, and waits for ever when ``goal_time`` is 0. Acceleration tolerances are accepted
    and ignored: there is no measured acceleration, as in JTC without an acceleration state
    interface.

    A goal's own tolerances override the defaults per joint and per quantity: > 0 replaces,
    0 keeps the default, -1 removes the check; any other value makes the goal invalid.

    :meth:`arm` at the start of a goal, :meth:`check` every cycle until it returns an
    :class:`Outcome`, :meth:`disarm` when the goal ends another way.
    """

    def __init__(self, joint_names: Sequence[str]) -> None:
        self.joint_names = tuple(joint_names)
        n = len(self.joint_names)
        self.active = False
        self.tolerances: Tolerances | None = None
        self.end_time = 0.0  # [s] absolute time of the last point
        self._abs = np.zeros(n)
        self._over = np.zeros(n, dtype=bool)
        # The limits with "not checked" (0) as +inf: one comparison per quantity per cycle.
        self._limits = np.full((4, n), np.inf)

    def arm(self, tolerances: Tolerances, end_time: float) -> None:
        if tolerances.n != len(self.joint_names):
            raise ValueError(
                f"tolerances for {tolerances.n} joints, expected {len(self.joint_names)}"
            )
        for row, limit in zip(
            self._limits,
            (
                tolerances.path_position,
                tolerances.path_velocity,
                tolerances.goal_position,
                tolerances.goal_velocity,
            ),
            strict=True,
        ):
            row[:] = np.where(limit > 0.0, limit, np.inf)
        self.tolerances, self.end_time, self.active = tolerances, end_time, True

    def disarm(self) -> None:
        self.active = False

    def check(self, now: float, e: np.ndarray, de: np.ndarray) -> Outcome | None:
        """Judge the cycle at ``now`` [s] with errors e = q_d − q [rad], ė [rad/s].

        Returns None while the goal runs (or waits within goal_time), else its Outcome
        (and disarms).
        """
        tol = self.tolerances
        if not self.active or tol is None:
            return None
        path_q, path_dq, goal_q, goal_dq = self._limits
        if now < self.end_time:
            if self._exceeds(e, path_q) or self._exceeds(de, path_dq):
                return self._finish(
                    PATH_TOLERANCE_VIOLATED, self._describe("path", now, e, de, tol)
                )
            return None
        if not (self._exceeds(e, goal_q) or self._exceeds(de, goal_dq)):
            return self._finish(SUCCESSFUL, "")
        late = now - self.end_time
        if tol.goal_time > 0.0 and late > tol.goal_time:
            return self._finish(GOAL_TOLERANCE_VIOLATED, self._describe("goal", now, e, de, tol))
        return None

    def _exceeds(self, error: np.ndarray, limit: np.ndarray) -> bool:
        np.abs(error, out=self._abs)
        np.greater(self._abs, limit, out=self._over)
        return bool(self._over.any())

    def _finish(self, code: int, message: str) -> Outcome:
        self.active = False
        return Outcome(code, message, "succeeded" if code == SUCCESSFUL else "aborted")

    def _describe(
        self, which: str, now: float, e: np.ndarray, de: np.ndarray, tol: Tolerances
    ) -> str:
        """Which joints broke which tolerance and by how much (only on a violation)."""
        position = tol.path_position if which == "path" else tol.goal_position
        velocity = tol.path_velocity if which == "path" else tol.goal_velocity
        parts = []
        for i, name in enumerate(self.joint_names):
            if position[i] > 0.0 and abs(e[i]) > position[i]:
                parts.append(f"{name} position error {e[i]:+.4g} rad exceeds ±{position[i]:g}")
            if velocity[i] > 0.0 and abs(de[i]) > velocity[i]:
                parts.append(f"{name} velocity error {de[i]:+.4g} rad/s exceeds ±{velocity[i]:g}")
        detail = "; ".join(parts)
        if which == "path":
            return f"path tolerance violated at t={now:.3f} s: {detail}"
        return (
            f"goal tolerance violated {now - self.end_time:.3f} s after the last point "
            f"(goal_time {tol.goal_time:g} s): {detail}"
        )
