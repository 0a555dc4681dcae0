"""Joint trajectory sampling with joint_trajectory_controller semantics, as plain data."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from jointctl_ros.core.exceptions import TrajectoryError
from jointctl_ros.core.reference import Reference
from jointctl_ros.core.trajectory.splines import SegmentKind, evaluate, segment_coefficients

#: longest joint name quoted in a refusal [characters]: names come from the sender
QUOTED_NAME = 64


def _quote(name: str) -> str:
    text = repr(name)
    return text if len(text) <= QUOTED_NAME else text[: QUOTED_NAME - 4] + "…'"


class JointNamesError(TrajectoryError):
    """The joint names are unusable (none, too many, unknown, repeated)."""


class StartTimeError(TrajectoryError):
    """The trajectory ends before now: its header stamp is too old."""


@dataclass(frozen=True)
class TrajectoryLimits:
    """Bounds on what one trajectory may ask for, beyond the model's limits.

    The parameter names are those of jointctl_ros.core.config, quoted in each refusal.
    """

    max_points: int = 10_000
    max_joint_names: int = 64
    max_start_delay: float = 10.0  # [s] header.stamp − now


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


@dataclass(frozen=True, eq=False)
class PackedTrajectory:
    """A trajectory as arrays: k points of m named joints (build with :func:`pack`).

    ``velocities`` / ``accelerations`` are None when the points do not give them.
    """

    joint_names: tuple[str, ...]
    times: np.ndarray  # (k,) time_from_start [s]
    positions: np.ndarray  # (k, m) [rad]
    velocities: np.ndarray | None  # (k, m) [rad/s]
    accelerations: np.ndarray | None  # (k, m) [rad/s²]
    start_time: float = 0.0  # [s] absolute; 0: start now


def check_caps(names: int, points: int, limits: TrajectoryLimits) -> None:
    """Refuse a trajectory over a cap, before any of its content is read."""
    if names > limits.max_joint_names:
        raise JointNamesError(
            f"trajectory names {names} joints, more than trajectory.max_joint_names = "
            f"{limits.max_joint_names}"
        )
    if points > limits.max_points:
        raise TrajectoryError(
            f"trajectory has {points} points, more than trajectory.max_points = {limits.max_points}"
        )


def _field(rows: Sequence[Any], field: str, m: int, optional: bool) -> np.ndarray | None:
    """One field of every point as a (k, m) array; None if no point gives it."""
    lengths = np.fromiter(map(len, rows), dtype=np.int64, count=len(rows))
    if optional and not lengths.any():
        return None
    wrong = np.flatnonzero(lengths != m)
    if wrong.size:
        i = int(wrong[0])
        if optional and (lengths[0] == 0 or lengths[i] == 0):
            raise TrajectoryError(
                f"point {i if lengths[0] else int(np.flatnonzero(lengths)[0])}: gives "
                "different fields than point 0 (all points must give velocities, or none; "
                "the same for accelerations)"
            )
        raise TrajectoryError(
            f"point {i}: {field} has {lengths[i]} values, expected {m} (one per joint name)"
        )
    try:
        # float64 buffers (array('d'), as rclpy gives them): one copy in C. numpy's own
        # conversion of a list of them walks every element, one long call holding the GIL.
        flat = np.frombuffer(b"".join(rows), dtype=np.float64)
    except TypeError:
        flat = np.array(rows, dtype=float)
    return flat.reshape(len(rows), m)


def pack(
    joint_names: Sequence[str],
    times: npt.ArrayLike,
    positions: Sequence[Any],
    velocities: Sequence[Any],
    accelerations: Sequence[Any],
    start_time: float,
    limits: TrajectoryLimits,
) -> PackedTrajectory:
    """Arrays from per-point field values (``positions[i]``: point i's positions, a
    sequence of floats, ...).

    The caps are checked first; the lengths with one pass in C per field. Raises
    TrajectoryError naming the cap, or the point and field.
    """
    names = tuple(joint_names)
    k = len(positions)
    check_caps(len(names), k, limits)
    m = len(names)
    q = _field(positions, "positions", m, False)
    assert q is not None
    dq = _field(velocities, "velocities", m, True)
    ddq = _field(accelerations, "accelerations", m, True)
    if ddq is not None and dq is None:
        raise TrajectoryError("point 0: accelerations given without velocities")
    t = np.array(times, dtype=float).reshape(k)
    return PackedTrajectory(names, t, q, dq, ddq, float(start_time))


def pack_points(traj: JointTrajectory, limits: TrajectoryLimits) -> PackedTrajectory:
    """:func:`pack` of a :class:`JointTrajectory`."""
    points = traj.points
    return pack(
        traj.joint_names,
        [p.time_from_start for p in points],
        [p.positions for p in points],
        [p.velocities for p in points],
        [p.accelerations for p in points],
        traj.start_time,
        limits,
    )


@dataclass(frozen=True, eq=False)
class PreparedTrajectory:
    """A checked trajectory with the coefficients of the segments between its points.

    Built by :meth:`TrajectorySampler.prepare`; started by :meth:`TrajectorySampler.start`.
    ``body`` has shape (k − 1, 6, 3, n) over all n joints (zero in the joints not named:
    they hold wherever the reference is when the trajectory starts).
    """

    trajectory: PackedTrajectory
    columns: np.ndarray  # (m,) the named joints' indices among the controller's
    kind: SegmentKind
    body: np.ndarray
    segment_velocity: np.ndarray  # (k − 1, m) Δq/Δt between the points [rad/s]

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.trajectory.joint_names

    @property
    def start_time(self) -> float:
        return self.trajectory.start_time

    @property
    def points(self) -> int:
        return len(self.trajectory.times)


class _Plan(NamedTuple):
    """The running motion: a head of one or two segments from the reference at the
    start (full width), then the prepared body from point ``first`` on."""

    head_times: tuple[float, ...]  # absolute knot times [s] of the head, 2 or 3
    head: np.ndarray  # (h, 6, 3, n)
    t0: float  # absolute time [s] of time_from_start 0
    times: np.ndarray  # (k,) time_from_start of the points [s]
    body: np.ndarray  # (k − 1, 6, 3, n)
    first: int  # the first body segment that runs starts at point ``first``
    offset: np.ndarray  # (n,) added to the body's q_d: the unnamed joints' hold
    end: float  # absolute time [s] of the last point


def _vector(value: npt.ArrayLike, n: int, what: str) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"{what} must have shape ({n},), got {arr.shape}")
    return arr


def _first(bad: np.ndarray) -> tuple[int, int] | None:
    """(row, column) of the first True of a (k, m) mask, row-major; None if none."""
    flat = np.flatnonzero(bad)
    if not flat.size:
        return None
    row, col = divmod(int(flat[0]), bad.shape[1])
    return row, col


class TrajectorySampler:
    """Holds the running trajectory of the controller's n joints and samples it.

    A trajectory arrives as :class:`JointTrajectory` (points) or is packed straight into
    arrays (:func:`pack`, :class:`PackedTrajectory`). :meth:`TrajectorySampler.prepare`
    checks it once, vectorised, and computes the coefficients of every segment between its
    points: the work that grows with the trajectory, done in whatever thread the caller
    chooses. :meth:`TrajectorySampler.start` then joins it to the current reference (one
    segment, O(1)) and swaps it in; sampling gives the desired motion (q_d, q̇_d, q̈_d) at
    any instant.

    Interpolation follows the fields the points give: positions -> linear, + velocities ->
    cubic Hermite, + accelerations -> quintic. After the last point the reference holds the
    last positions with zero velocity and acceleration; when the last point has a non-zero
    velocity (or the segments are linear) the reference velocity jumps to zero there, as in
    joint_trajectory_controller.

    Args:
        joint_names: the controller's joints, in its order.
        position_lower, position_upper: shape (n,) [rad]; ±inf for unlimited joints.
        velocity_limit: shape (n,) [rad/s]; 0 or inf means no limit.
        acceleration_limit: shape (n,) [rad/s²]; inf (the default) means not checked.
        limits: caps on a trajectory's size and start time.
    """

    def __init__(
        self,
        joint_names: Sequence[str],
        position_lower: npt.ArrayLike,
        position_upper: npt.ArrayLike,
        velocity_limit: npt.ArrayLike,
        acceleration_limit: npt.ArrayLike | None = None,
        limits: TrajectoryLimits | None = None,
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
        amax = np.full(n, np.inf) if acceleration_limit is None else acceleration_limit
        self._amax = _vector(amax, n, "acceleration_limit")
        self.limits = limits or TrajectoryLimits()
        self._plan: _Plan | None = None
        self._final: np.ndarray | None = None  # held after the end; None = no reference yet
        self._work = np.zeros((3, n))
        # The Reference last given the rest values (_final, 0, 0) since the motion last
        # changed: sampling into it again at rest writes nothing (the steady hold).
        self._at_rest_in: Reference | None = None

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self._names

    @property
    def end_time(self) -> float | None:
        """Absolute time [s] of the last point of the latest trajectory; None while holding."""
        return None if self._plan is None else self._plan.end

    # ------------------------------------------------------------------ validation

    def validate(self, traj: JointTrajectory | PackedTrajectory, now: float) -> None:
        """Raise :class:`TrajectoryError` saying what is wrong and where; else return."""
        self.prepare(traj, now)

    def prepare(self, traj: JointTrajectory | PackedTrajectory, now: float) -> PreparedTrajectory:
        """Check ``traj`` once and compute its segments; touches no state of the sampler.

        The cost grows with the trajectory (a few numpy passes over its arrays, no loop
        per point), so a node runs this outside its control loop's lock. ``now`` [s] is
        the time the start-time checks use; :meth:`start` checks the end again.
        Raises :class:`TrajectoryError` (a :class:`JointNamesError` for the joint names,
        a :class:`StartTimeError` for a trajectory already over) naming what and where.
        """
        packed = traj if isinstance(traj, PackedTrajectory) else pack_points(traj, self.limits)
        if not math.isfinite(now):
            raise TrajectoryError(f"now must be finite (got {now})")
        if not math.isfinite(packed.start_time):
            raise TrajectoryError(f"start_time must be finite (got {packed.start_time})")
        cols = self._columns(packed.joint_names)
        check_caps(len(packed.joint_names), len(packed.times), self.limits)
        if not len(packed.times):
            raise TrajectoryError("trajectory has no points")
        names = packed.joint_names
        t, q, dq, ddq = packed.times, packed.positions, packed.velocities, packed.accelerations
        for field, values in (("positions", q), ("velocities", dq), ("accelerations", ddq)):
            if values is None:
                continue
            at = _first(~np.isfinite(values))
            if at is not None:
                i, c = at
                raise TrajectoryError(
                    f"point {i}: {field} of joint {_quote(names[c])} is not finite ({values[i, c]})"
                )
        bad_t = np.flatnonzero(~np.isfinite(t) | (t < 0.0))
        if bad_t.size:
            i = int(bad_t[0])
            raise TrajectoryError(
                f"point {i}: time_from_start must be finite and >= 0 (got {t[i]})"
            )
        if t[0] <= 0.0:
            raise TrajectoryError(
                "point 0: time_from_start must be > 0 so the motion can leave the current "
                f"reference without a jump (got {t[0]})"
            )
        dt = np.diff(t)
        bad_t = np.flatnonzero(dt <= 0.0)
        if bad_t.size:
            i = int(bad_t[0]) + 1
            raise TrajectoryError(
                f"times must strictly increase: point {i} time_from_start {t[i]} s "
                f"is not after point {i - 1} ({t[i - 1]} s)"
            )
        lower, upper = self._lower[cols], self._upper[cols]
        at = _first((q < lower) | (q > upper))
        if at is not None:
            i, c = at
            raise TrajectoryError(
                f"point {i}: position of joint {_quote(names[c])} = {q[i, c]} is outside its "
                f"limits [{lower[c]}, {upper[c]}]"
            )
        vmax, amax = self._vmax[cols], self._amax[cols]
        if dq is not None:
            at = _first(np.abs(dq) > vmax)
            if at is not None:
                i, c = at
                raise TrajectoryError(
                    f"point {i}: velocity of joint {_quote(names[c])} = {dq[i, c]} exceeds "
                    f"its limit ±{vmax[c]}"
                )
        seg_v = np.diff(q, axis=0) / dt[:, None]
        at = _first(np.abs(seg_v) > vmax)
        if at is not None:
            i, c = at
            raise TrajectoryError(
                self._too_fast(
                    names[c], f"segment {i + 1} (point {i} → point {i + 1})", seg_v[i, c], vmax[c]
                )
            )
        if np.isfinite(amax).any():
            self._check_accelerations(names, t, seg_v, dq, ddq, amax)
        self._check_start(packed, now)
        kind = (
            SegmentKind.QUINTIC
            if ddq is not None
            else SegmentKind.CUBIC
            if dq is not None
            else SegmentKind.LINEAR
        )
        n = len(self._names)
        k = len(t)
        full = np.zeros((3, k, n))
        full[0][:, cols] = q
        if dq is not None:
            full[1][:, cols] = dq
        if ddq is not None:
            full[2][:, cols] = ddq
        body = segment_coefficients(full[0], full[1], full[2], dt, kind)
        body.flags.writeable = False
        return PreparedTrajectory(packed, np.array(cols, dtype=np.intp), kind, body, seg_v)

    def _columns(self, names: tuple[str, ...]) -> list[int]:
        """The controller columns of ``names``: set lookups, no search per pair."""
        if not names:
            raise JointNamesError("trajectory has no joint_names")
        if len(names) > self.limits.max_joint_names:
            check_caps(len(names), 0, self.limits)
        unknown = [name for name in names if name not in self._index]
        if unknown:
            raise JointNamesError(
                f"unknown joint(s) {', '.join(map(_quote, unknown[:8]))}"
                f"{' …' if len(unknown) > 8 else ''}; known joints: {', '.join(self._names)}"
            )
        if len(set(names)) != len(names):
            repeated = sorted(name for name, count in Counter(names).items() if count > 1)
            raise JointNamesError(f"duplicate joint name(s): {', '.join(map(_quote, repeated))}")
        return [self._index[name] for name in names]

    @staticmethod
    def _too_fast(name: str, where: str, value: float, limit: float) -> str:
        return (
            f"{where}: joint {_quote(name)} implied velocity {value:.6g} rad/s (Δq/Δt) "
            f"exceeds its limit ±{limit:g} rad/s (URDF)"
        )

    def _check_accelerations(
        self,
        names: tuple[str, ...],
        t: np.ndarray,
        seg_v: np.ndarray,
        dq: np.ndarray | None,
        ddq: np.ndarray | None,
        amax: np.ndarray,
    ) -> None:
        """Accelerations the points imply against trajectory.acceleration_limits."""

        def refuse(where: str, c: int, value: float) -> TrajectoryError:
            return TrajectoryError(
                f"{where}: joint {_quote(names[c])} {value:.6g} rad/s² exceeds its "
                f"trajectory.acceleration_limits entry ±{amax[c]:g} rad/s²"
            )

        if ddq is not None:
            at = _first(np.abs(ddq) > amax)
            if at is not None:
                raise refuse(f"point {at[0]}: acceleration", at[1], ddq[at])
        dt = np.diff(t)[:, None]
        if dq is not None:
            # The mean acceleration of a segment between the given velocities.
            seg_a = np.diff(dq, axis=0) / dt
            at = _first(np.abs(seg_a) > amax)
            if at is not None:
                i = at[0]
                where = f"segment {i + 1} (point {i} → point {i + 1}): implied acceleration Δv/Δt"
                raise refuse(where, at[1], seg_a[at])
        elif len(seg_v) > 1:
            # Positions only: the change of segment velocity at a point over the mean
            # duration of the two segments around it.
            knot_a = np.diff(seg_v, axis=0) / (0.5 * (dt[1:] + dt[:-1]))
            at = _first(np.abs(knot_a) > amax)
            if at is not None:
                where = f"point {at[0] + 1}: implied acceleration (change of Δq/Δt)"
                raise refuse(where, at[1], knot_a[at])

    def _check_start(self, packed: PackedTrajectory, now: float) -> None:
        start = packed.start_time
        if start == 0.0:
            return
        delay = start - now
        if delay > self.limits.max_start_delay:
            raise TrajectoryError(
                f"start_time {start} s is {delay:.6g} s after now ({now} s), later than "
                f"trajectory.max_start_delay = {self.limits.max_start_delay:g} s"
            )
        end = start + float(packed.times[-1])
        # "<=" rather than "<": a trajectory ending exactly now has no segment left to run.
        if end <= now:
            raise StartTimeError(
                f"trajectory lies entirely in the past: start_time {start} s + "
                f"last time_from_start {packed.times[-1]} s = {end} s "
                f"is not after now ({now} s)"
            )

    # ------------------------------------------------------------------ commands

    def set_trajectory(
        self,
        traj: JointTrajectory | PackedTrajectory | PreparedTrajectory,
        now: float,
        measured_q: npt.ArrayLike,
    ) -> None:
        """Prepare ``traj`` (unless prepared) and :meth:`start` it."""
        prepared = traj if isinstance(traj, PreparedTrajectory) else self.prepare(traj, now)
        self.start(prepared, now, measured_q)

    def start(
        self,
        prepared: PreparedTrajectory,
        now: float,
        measured_q: npt.ArrayLike,
        from_measured: bool = False,
    ) -> None:
        """Replace the current motion with ``prepared``: O(1) in its number of points.

        The new motion starts from the reference sampled at ``now`` [s] (or from
        ``measured_q``, shape (n,) [rad], at rest, when there is no reference yet or
        ``from_measured``). Its first segment, from there to the first point still
        ahead, is computed and checked against the velocity (and acceleration) limits
        here. When refused, raises :class:`TrajectoryError` and changes nothing.
        """
        n = len(self._names)
        if self._final is None or from_measured:
            q_meas = np.array(measured_q, dtype=float)
            if q_meas.shape != (n,) or not np.all(np.isfinite(q_meas)):
                raise TrajectoryError(f"measured_q must be {n} finite values, got {q_meas}")
            current = Reference.hold(q_meas)
        else:
            current = self.sample(now, Reference.zeros(n))
        packed, cols = prepared.trajectory, prepared.columns
        times = packed.times
        start = now if packed.start_time == 0.0 else packed.start_time
        end = start + float(times[-1])
        if end <= now:
            raise StartTimeError(
                f"trajectory lies entirely in the past: it ends at {end} s, not after now ({now} s)"
            )
        target = Reference.hold(current.q)
        first = 0
        if start > now:
            # Wait at rest where the reference is; the first segment begins at ``start``.
            head_times = [now, start]
            knots = [Reference.hold(current.q), Reference.hold(current.q)]
        else:
            # Named joints leave with the reference's velocity and acceleration; the others
            # are held at their reference position, at rest, for the whole trajectory.
            # Points already passed are dropped: the first segment heads for the next one.
            first = int(np.searchsorted(times, now - start, side="right"))
            start_knot = Reference.hold(current.q)
            start_knot.dq[cols] = current.dq[cols]
            start_knot.ddq[cols] = current.ddq[cols]
            head_times, knots = [now], [start_knot]
        target.q[cols] = packed.positions[first]
        if packed.velocities is not None:
            target.dq[cols] = packed.velocities[first]
        if packed.accelerations is not None:
            target.ddq[cols] = packed.accelerations[first]
        head_times.append(start + float(times[first]))
        knots.append(target)
        self._check_head(prepared, knots[-2], target, head_times[-1] - head_times[-2], first)
        head = segment_coefficients(
            np.array([k.q for k in knots]),
            np.array([k.dq for k in knots]),
            np.array([k.ddq for k in knots]),
            np.diff(head_times),
            prepared.kind,
        )
        offset = current.q.copy()
        offset[cols] = 0.0
        final = current.q.copy()
        final[cols] = packed.positions[-1]
        self._plan = _Plan(tuple(head_times), head, start, times, prepared.body, first, offset, end)
        self._final = final
        self._at_rest_in = None

    def _check_head(
        self,
        prepared: PreparedTrajectory,
        origin: Reference,
        target: Reference,
        duration: float,
        first: int,
    ) -> None:
        """The first segment (from the reference to point ``first``) against the limits."""
        cols, names = prepared.columns, prepared.joint_names
        velocity = (target.q[cols] - origin.q[cols]) / duration
        vmax = self._vmax[cols]
        over = np.flatnonzero(np.abs(velocity) > vmax)
        if over.size:
            c = int(over[0])
            where = f"segment 0 (the current reference → point {first})"
            raise TrajectoryError(self._too_fast(names[c], where, velocity[c], vmax[c]))
        amax = self._amax[cols]
        if not np.isfinite(amax).any():
            return
        if prepared.trajectory.velocities is not None:
            accel = (target.dq[cols] - origin.dq[cols]) / duration
            what = "implied acceleration Δv/Δt"
        elif first < prepared.points - 1:
            t = prepared.trajectory.times
            accel = (prepared.segment_velocity[first] - velocity) / (
                0.5 * (duration + float(t[first + 1] - t[first]))
            )
            what = "implied acceleration (change of Δq/Δt)"
        else:
            return
        over = np.flatnonzero(np.abs(accel) > amax)
        if over.size:
            c = int(over[0])
            raise TrajectoryError(
                f"segment 0 (the current reference → point {first}): joint "
                f"{_quote(names[c])} {what} {accel[c]:.6g} rad/s² exceeds its "
                f"trajectory.acceleration_limits entry ±{amax[c]:g} rad/s²"
            )

    def hold(self, q: npt.ArrayLike) -> None:
        """Stop any trajectory and hold ``q``, shape (n,) [rad], at rest."""
        q_arr = _vector(q, len(self._names), "q")
        if not np.all(np.isfinite(q_arr)):
            raise TrajectoryError(f"hold position must be finite, got {q_arr}")
        self._plan = None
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
        plan = self._plan
        if plan is None or now > plan.end:
            if out is not self._at_rest_in:
                if self._final is None:
                    raise TrajectoryError("no reference yet: call hold() or set_trajectory() first")
                out.q[:] = self._final
                out.dq.fill(0.0)
                out.ddq.fill(0.0)
                self._at_rest_in = out
            return out
        head_times = plan.head_times
        if now <= head_times[-1]:
            k = 0 if len(head_times) == 2 or now < head_times[1] else 1
            work = evaluate(plan.head[k], max(now - head_times[k], 0.0), self._work)
        else:
            local = now - plan.t0
            k = int(np.searchsorted(plan.times, local, side="right")) - 1
            k = min(max(k, plan.first), len(plan.body) - 1)
            work = evaluate(plan.body[k], local - plan.times[k], self._work)
            work[0] += plan.offset
        out.q[:] = work[0]
        out.dq[:] = work[1]
        out.ddq[:] = work[2]
        return out
