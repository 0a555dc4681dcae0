"""Tracking: a quintic multi-point trajectory and a sinusoid, every law."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from jointctl_ros.core.laws import LAWS, InverseDynamics, PDGravity
from jointctl_ros.core.model import RobotModel
from jointctl_ros.core.trajectory import JointTrajectory
from jointctl_ros.experiments import metrics, motions, plots
from jointctl_ros.experiments.context import ExperimentContext
from jointctl_ros.experiments.recording import Recording
from jointctl_ros.experiments.results import ScenarioResult
from jointctl_ros.experiments.scenarios import common, gain_sets

NAME = "tracking"
Builder = Callable[[float], JointTrajectory]
#: time between the sinusoid's points [s]: quintic segments through exact samples of the
#: sine reproduce it to ~1e-7 rad, and the message stays small enough to arrive promptly
SPACING = 0.02
#: per-joint amplitude [rad] of the sinusoid q0 + A(1 − cos 2πft) on a 7-joint arm (any
#: other: see amplitude)
AMPLITUDE = np.array([0.3, 0.25, 0.3, 0.25, 0.3, 0.25, 0.3])
#: offsets from the home pose [rad] of the via points of the quintic trajectory on a
#: 7-joint arm (any other: see via_offsets)
VIA_OFFSETS = np.array(
    [
        [0.3, 0.2, -0.2, 0.3, 0.3, -0.3, 0.4],
        [-0.2, 0.35, 0.2, -0.1, -0.3, 0.2, -0.3],
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    ]
)


def amplitude(model: RobotModel, q0: np.ndarray) -> np.ndarray:
    """The sinusoid's amplitude [rad] per joint of ``model`` around ``q0``: the sine
    reaches q0 + 2A, so 2A is bounded as a displacement (common.displacements)."""
    return common.displacements(model, q0, 2.0 * AMPLITUDE) / 2.0


def via_offsets(model: RobotModel, q0: np.ndarray) -> np.ndarray:
    """The via points' offsets from ``q0`` [rad], shape (3, n), bounded by the limits."""
    return common.displacements(model, q0, VIA_OFFSETS)


def trajectories(ctx: ExperimentContext, q0: np.ndarray) -> dict[str, Builder]:
    """Builders start_time -> JointTrajectory, by trajectory name."""
    names = ctx.joint_names
    offsets, amp = via_offsets(ctx.model, q0), amplitude(ctx.model, q0)
    via_times = [1.0, 2.0, 3.0]
    frequency, periods = (1.0, 1) if ctx.fast else (0.5, 2)

    def via(start: float) -> JointTrajectory:
        return motions.via_points(names, q0, q0 + offsets, via_times, start)

    def sine(start: float) -> JointTrajectory:
        return motions.sinusoid(names, q0, amp, frequency, periods, start, SPACING)

    if ctx.fast:  # the tests: one short trajectory
        return {f"sinusoid {frequency:g} Hz": sine}
    return {"quintic via points": via, f"sinusoid {frequency:g} Hz": sine}


def run(ctx: ExperimentContext) -> ScenarioResult:
    """What it shows: the seed's case against PD + gravity for a moving goal. With gains of
    comparable stiffness (PD gains inertia-scaled with the same ω, ζ as inverse dynamics) PD
    has no feedforward of B(q)q̈_d + C q̇_d, so it lags; inverse dynamics (and impedance
    with the feedforward of docs/theory.md item 2) carry q̈_d and track it closely.
    """
    result = ScenarioResult(NAME)
    q0 = common.home(ctx.robot)
    # Overridden gains set (ω, ζ) for the others: the laws stay comparable.
    gains, omega, zeta = gain_sets.following(ctx, q0)
    laws = [law for law in LAWS if ctx.wants(law)]
    table = common.law_table(
        NAME,
        "Tracking: RMS and max error per law",
        "trajectory",
        ["RMS ‖e‖ (all joints) [rad]", "max |e_i| [rad]", "worst joint RMS [rad]"],
        note=gain_sets.note(omega, zeta) + " q0: the home pose.",
    )
    builders = trajectories(ctx, q0)
    rms: dict[tuple[str, str], float] = {}
    figures_data: dict[str, dict[str, tuple[Recording, float]]] = {k: {} for k in builders}
    total, count = len(builders) * len(laws), 0
    params = ctx.base_params.with_bridge(initial_positions=q0.tolist())
    with ctx.session(params, NAME) as session:
        for law in laws:
            common.set_law(session, law, gains[law])
            for traj_name, build in builders.items():
                count += 1
                ctx.progress(NAME, law, f"run {count}/{total}: {traj_name}")
                common.wait_at_rest(session, limit=2.0)
                rec, t0, t_end = common.record_trajectory(session, build, 0.0, ctx.model, lead=0.4)
                motion = rec.window(t0, t_end)
                norm_rms = metrics.rms_norm(motion.e)
                rms[(traj_name, law)] = norm_rms
                table.add(
                    traj_name,
                    law,
                    norm_rms,
                    float(np.max(metrics.max_abs(motion.e))),
                    float(np.max(metrics.rms(motion.e))),
                    float(np.max(metrics.max_abs(motion.tau_cmd))),
                )
                figures_data[traj_name][law] = (motion, t0)
    pd, inverse = PDGravity.name, InverseDynamics.name
    if pd in laws and inverse in laws:
        for traj_name in builders:
            ratio = rms[(traj_name, inverse)] / rms[(traj_name, pd)]
            result.values[f"ratio/{traj_name}"] = ratio
            result.check(
                f"{traj_name}: RMS error inverse dynamics / PD+g (comparable stiffness)", ratio, 0.1
            )
            result.summary.append(f"{traj_name}: inverse dynamics RMS error = {ratio:.3f} × PD+g's")
    result.values["rms"] = rms
    result.tables.append(table)
    for i, (traj_name, runs) in enumerate(figures_data.items()):
        result.figures.append(
            plots.tracking(
                ctx.output / f"tracking_{i + 1}.png", f"Tracking a {traj_name} trajectory", runs
            )
        )
    return result
