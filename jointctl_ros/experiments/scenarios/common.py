"""Steps shared by the scenarios: switch law, move, step, push — all over the topics."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from jointctl_ros.core import robots
from jointctl_ros.core.model import RobotModel
from jointctl_ros.core.reference import Reference
from jointctl_ros.core.trajectory import JointTrajectory, TrajectorySampler
from jointctl_ros.experiments import motions
from jointctl_ros.experiments.context import DT
from jointctl_ros.experiments.recording import Recording
from jointctl_ros.experiments.results import Table
from jointctl_ros.experiments.session import ExperimentError, Session

#: share of the room between the home pose and a joint's limit that a scenario's
#: displacement may use: the motions stay inside the URDF limits with a margin
ROOM = 0.5
#: simulated lead time [s] between sending a trajectory and its start: the message must
#: arrive before its start_time, whatever the load of the machine.
LEAD = 0.15


def law_table(name: str, title: str, case: str, measures: list[str], note: str) -> Table:
    """A table with one row per (case, law): the case column, the law, ``measures``, and
    the peak torque every scenario reports last."""
    return Table(name, title, [case, "law", *measures, "peak |τ| [Nm]"], note=note)


def home(robot: str) -> np.ndarray:
    """The robot record's home pose [rad]: the goal of the regulation and damping runs."""
    return np.array(robots.robot(robot).home)


def per_joint(shipped: npt.ArrayLike, n: int) -> np.ndarray:
    """``shipped`` (values along the last axis chosen for the 7-joint arms) for ``n``
    joints: repeated from the first joint on when the robot has another count."""
    values = np.asarray(shipped, dtype=float)
    return np.take(values, np.arange(n) % values.shape[-1], axis=-1)


def displacements(model: RobotModel, q0: npt.ArrayLike, shipped: npt.ArrayLike) -> np.ndarray:
    """Displacements [rad] from ``q0`` for ``model``'s joints, shape of ``shipped`` with
    its last axis per joint: :func:`per_joint`, each one bounded to ``ROOM`` of the room
    between q0 and the joint's URDF limit on its side. No bound binds on the iiwa or the
    Panda, so their displacements are the shipped ones (docs/experiments.md's runs)."""
    d = per_joint(shipped, model.n)
    q = np.asarray(q0, dtype=float)
    up = ROOM * (np.asarray(model.position_upper) - q)
    down = ROOM * (q - np.asarray(model.position_lower))
    if np.any(up < 0) or np.any(down < 0):
        raise ExperimentError(f"q0 = {q.tolist()} is outside the joint limits of the model")
    return np.clip(d, -down, up)


def set_law(session: Session, law: str, gains: Mapping[str, Any]) -> None:
    """Gains first (they are validated even for an inactive law), then the switch."""
    values: dict[str, Any] = {}
    for gain, value in gains.items():
        values[f"{law}.{gain}"] = value.tolist() if isinstance(value, np.ndarray) else value
    values["law"] = law
    session.set_parameters(values)


def at_rest(session: Session, tol: float) -> bool:
    """max |e| < tol [rad] and max |ė| < 10·tol [rad/s]: an oscillation passing through
    zero (every joint at once, in a decoupled closed loop) does not count."""
    control = session.rec.control
    if control is None:
        return False
    return float(np.max(np.abs(control.e))) < tol and float(np.max(np.abs(control.de))) < 10 * tol


def wait_at_rest(session: Session, tol: float = 1e-4, limit: float = 10.0) -> None:
    """Wait until the previous motion died out (see :func:`at_rest`), at most ``limit`` s
    of simulated time; a law that leaves a steady offset (an unmodelled load) simply uses
    the whole limit."""
    t_max = session.now + limit
    session.wait_for(
        lambda: session.now >= t_max or at_rest(session, tol),
        60.0 + 20.0 * limit,
        f"the arm to come to rest (|e| < {tol:g} rad)",
    )


def start_time(session: Session, lead: float = LEAD) -> float:
    """The first control sample at least ``lead`` after now [s] (the newer of the two
    recorded streams: either may lag the loop)."""
    return motions.on_grid(max(session.now, session.rec.sim_time) + lead, DT)


def send_and_check(session: Session, traj: JointTrajectory, until: float) -> None:
    """Send ``traj`` and wait until simulated time ``until``; fail if it was refused."""
    rejected = session.rejected_trajectories()
    session.send_trajectory(traj)
    session.wait_until(until)
    if session.rejected_trajectories() != rejected:
        raise ExperimentError(
            "the controller refused a trajectory (see its log for the reason); "
            f"status: {session.rec.status}"
        )


def move_to(session: Session, q_target: npt.ArrayLike, duration: float, settle: float) -> float:
    """Rest-to-rest move to ``q_target``, then hold it ``settle`` s; returns the end time."""
    t0 = start_time(session)
    traj = motions.move(session.joint_names, q_target, t0, duration)
    end = t0 + duration + settle
    send_and_check(session, traj, end)
    return end


def step_response(
    session: Session, q_target: npt.ArrayLike, duration: float, move: tuple[float, float]
) -> tuple[Recording, float]:
    """A step of the reference from the bridge's initial pose q0 to ``q_target``.

    A reference step sent as a trajectory would not start the error dynamics from a clean
    e(0) = e0, ė(0) = 0 (the first segment leaves from the current reference), so the
    step is made the other way round: the reference is moved to
    ``q_target`` and the arm follows and comes to rest there; then the bridge's ``~/reset``
    puts the arm back at q0, at zero velocity, while the controller keeps holding
    ``q_target``. The first state after the reset therefore starts the error dynamics
    from e(0) = q_target − q0, ė(0) = 0. ``move`` = (duration, settle) [s] of the move.

    Returns the recording (from a little before the reset) and t0, the stamp of the reset
    state.
    """
    target = np.asarray(q_target, dtype=float)
    control = session.rec.control
    if control is None or float(np.max(np.abs(control.q_d - target))) > 1e-9:
        # Only the reference must be at rest on the target: the reset puts the arm at
        # q0 with zero velocity wherever it was.
        move_to(session, target, *move)

    def once() -> tuple[Recording, float]:
        session.rec.start_recording()
        session.wait_until(session.now + 0.01)
        # Timed from the bridge's reply: the recorder may lag the bridge under load.
        t_reset = session.reset_bridge()
        session.wait_until(t_reset + duration + 0.01)
        rec = session.rec.stop_recording()
        try:
            t0 = step_onset(rec, t_reset - DT / 2, session.params.bridge["initial_positions"])
        except ExperimentError:
            if not rec.gaps(DT):
                raise
            return rec, math.nan  # the reset state itself was lost: repeat
        return rec.window(t0 - 0.01, t0 + duration), t0

    # A repeat needs no new move: the reference still holds the target.
    return without_gaps(once)


def without_gaps(
    record: Callable[[], tuple[Recording, float]], attempts: int = 3
) -> tuple[Recording, float]:
    """``record()`` until its recording has every controller_state sample from t0 on.

    The controller keeps a bounded history for a subscriber that reads late; on an
    overloaded machine the recorder can fall further behind than that and lose samples,
    which would hide a peak or shift a settling time. Such a run is repeated rather than
    measured. What comes before t0 is context for the plots, not measured, and may miss a
    cycle by design: the controller answers the newest state it has, so when the bridge's
    reset state arrives before the controller took the last state of the old pose, that
    state is never answered (beside two CPU hogs on two cores: about one step response
    in three). A NaN t0 (the onset itself was lost) counts the whole recording.
    """
    lost = 0
    for _ in range(attempts):
        rec, t0 = record()
        measured = rec if math.isnan(t0) else rec.window(t0)
        lost = measured.gaps(DT) + rec.lyapunov_lost()
        if lost == 0:
            return rec, t0
    raise ExperimentError(
        f"the recorder lost controller_state samples in {attempts} runs in a row "
        f"({lost} in the last): the machine is too busy to record at full rate"
    )


def step_onset(rec: Recording, after: float, q0: npt.ArrayLike) -> float:
    """Stamp of the first controller_state after ``after`` [s] that shows the arm exactly
    at the reset pose ``q0`` at rest: the state the bridge's reset produced."""
    q_reset = np.asarray(q0, dtype=float)
    at_q0 = np.max(np.abs(rec.q_fb - q_reset), axis=1) < 1e-9
    still = np.max(np.abs(rec.dq_fb), axis=1) == 0.0
    found = np.flatnonzero((rec.t_c > after) & at_q0 & still)
    if found.size == 0:
        raise ExperimentError("no state after the bridge reset shows the arm at its initial pose")
    return float(rec.t_c[found[0]])


def expected_reference(
    model: RobotModel,
    traj: JointTrajectory,
    q_hold: np.ndarray,
    t: np.ndarray,
    received: float | None = None,
) -> np.ndarray:
    """q_d(t) the controller must produce for ``traj``, shape (m, n), holding ``q_hold``
    until then; ``received`` [s]: when it took the goal (default: one sample before a
    stamped goal's start; for a stamp-0 goal, its ``goal_start``)."""
    sampler = TrajectorySampler(
        model.joint_names, model.position_lower, model.position_upper, model.velocity_limit
    )
    sampler.hold(q_hold)
    now = traj.start_time - DT if received is None else received
    sampler.set_trajectory(traj, now, q_hold)
    out = Reference.zeros(model.n)
    return np.array([sampler.sample(float(tk), out).q.copy() for tk in t])


def record_trajectory(
    session: Session,
    build: Callable[[float], JointTrajectory],
    tail: float,
    model: RobotModel,
    lead: float = LEAD,
    attempts: int = 3,
) -> tuple[Recording, float, float]:
    """Send ``build(start)`` and record it plus ``tail`` s; returns (rec, t0, t_end).

    The recorded reference is compared with the one the trajectory defines; if the
    message arrived after its start (the controller then joins it late, from wherever the
    reference was), the run is repeated with a longer lead.
    """
    for _ in range(attempts):
        traj = build(start_time(session, lead))
        t0 = traj.start_time
        t_end = t0 + traj.points[-1].time_from_start
        rejected = session.rejected_trajectories()
        session.rec.start_recording()
        session.send_trajectory(traj)
        session.wait_until(t_end + tail)
        rec = session.rec.stop_recording()
        if session.rejected_trajectories() != rejected:
            reason = str(session.rec.status.get("last_rejection", ""))
            if "entirely in the past" not in reason:
                raise ExperimentError(f"the controller refused the trajectory: {reason}")
            # The recorder's "now" lagged the loop by more than the whole motion: late.
            lead *= 3.0
            continue
        before = np.flatnonzero(rec.t_c < t0)
        run = rec.window(t0, t_end + tail)
        # Nothing before t0: the recorder's "now" lagged the loop by more than the lead,
        # so the start may have passed before the goal arrived; judged like a late goal.
        late = before.size == 0
        if not late:
            expected = expected_reference(model, traj, rec.q_d[before[-1]], run.t_c)
            late = float(np.max(np.abs(run.q_d - expected))) >= 1e-6
        if not late and run.gaps(DT) == 0:
            return run, t0, t_end
        # Late (or samples lost, see without_gaps): let the motion end, then try again.
        session.wait_until(session.now + 0.5)
        if late:
            lead *= 3.0
    raise ExperimentError(
        f"the trajectory reached the controller too late, or the recorder lost samples, "
        f"{attempts} times in a row"
    )


def check_reference(rec: Recording, t0: float, q_target: np.ndarray) -> None:
    """The recorded reference must hold ``q_target`` from t0 on (the step really happened)."""
    after = rec.t_c >= t0 - 1e-9
    if not np.any(after):
        raise ExperimentError(f"no controller_state recorded after t0 = {t0:.3f} s")
    err = np.max(np.abs(rec.q_d[after] - q_target))
    if err > 1e-9:
        raise ExperimentError(f"the reference does not hold the step target (off by {err:.3g} rad)")
