"""Damping: inverse dynamics with ζ = 0.5, 1, 2 at a fixed ω, against the closed form."""

from __future__ import annotations

import numpy as np

from jointctl_ros.analysis.second_order import msd_response, step_overshoot
from jointctl_ros.core.laws import InverseDynamics
from jointctl_ros.experiments import metrics, plots
from jointctl_ros.experiments.context import ExperimentContext
from jointctl_ros.experiments.results import ScenarioResult, Table
from jointctl_ros.experiments.scenarios import common, gain_sets

NAME = "damping"
LAW = InverseDynamics.name
ZETAS = (0.5, 1.0, 2.0)
#: q0 − q_d [rad] on a 7-joint arm: alternating signs, equal magnitude (one analytic
#: curve per panel); any other arm: see start_pose
OFFSET = np.array([0.2, -0.2, 0.2, -0.2, 0.2, -0.2, 0.2])


def start_pose(ctx: ExperimentContext, q_d: np.ndarray) -> np.ndarray:
    """The bridge's initial pose q0 [rad]: OFFSET from ``q_d``, bounded by the joint limits
    (common.displacements)."""
    return q_d + common.displacements(ctx.model, q_d, OFFSET)


def e0_note(e0: np.ndarray) -> str:
    """|e0| in the table's note: one value when the limits left every joint the same."""
    size = np.abs(e0)
    if float(np.ptp(size)) < 1e-9:
        return f"e0 = {size[0]:g} rad on every joint"
    return f"|e0| = {size.min():g} to {size.max():g} rad"


def run(ctx: ExperimentContext) -> ScenarioResult:
    """What it shows: inverse dynamics control turns every joint into the mass-spring-damper
    ë + 2ζω ė + ω² e = 0. The measured step responses are laid over
    second_order.msd_response; the overshoot is compared with exp(−πζ/√(1−ζ²)).

    The step: the controller holds q_d with the arm at rest on it, then the bridge's
    ``~/reset`` puts the arm back at its initial pose q0 at zero velocity (see
    common.step_response), so the error dynamics start from e(0) = q_d − q0 and ė(0) = 0
    exactly as the analytic solution assumes.
    """
    result = ScenarioResult(NAME)
    if not ctx.wants(LAW):
        result.summary.append(f"skipped: needs the {LAW} law")
        return result
    q_d = common.home(ctx.robot)
    q0 = start_pose(ctx, q_d)
    base = ctx.gains(LAW, {"omega": gain_sets.OMEGA, "zeta": 1.0})
    omega = float(np.mean(base["omega"]))
    duration = 1.0 if ctx.fast else 2.0
    table = Table(
        NAME,
        f"Damping: inverse dynamics step responses vs. the analytic solution (ω = {omega:g} rad/s)",
        [
            "ζ",
            "max |e − e_analytic| / |e0| [%]",
            "overshoot measured [%]",
            "overshoot analytic [%]",
            "settling 2% measured [s]",
            "settling 2% analytic [s]",
        ],
        note=f"Deviation: worst joint over the whole window. {e0_note(q0 - q_d)} "
        "(alternating signs); ė(0) = 0.",
    )
    panels = []
    params = ctx.base_params.with_bridge(initial_positions=q0.tolist())
    with ctx.session(params, NAME) as session:
        for i, zeta in enumerate(ZETAS):
            ctx.progress(NAME, LAW, f"run {i + 1}/{len(ZETAS)}: ζ = {zeta:g}")
            common.set_law(session, LAW, {**base, "zeta": zeta})
            rec, t0 = common.step_response(session, q_d, duration, (0.8, 0.1))
            common.check_reference(rec, t0, q_d)
            resp = rec.window(t0)
            t = resp.t_c - t0
            e0, de0 = resp.e[0], resp.de[0]
            analytic = np.column_stack(
                [msd_response(e0[j], de0[j], omega, zeta, t) for j in range(resp.n)]
            )
            deviation = float(np.max(metrics.max_deviation(resp.e, analytic, e0)))
            over = float(np.max(metrics.overshoot(resp.e, e0)))
            settle = float(np.max(metrics.settling_time(resp.t_c, resp.e, 0.02, e0)))
            settle_an = float(np.max(metrics.settling_time(resp.t_c, analytic, 0.02, e0)))
            table.add(
                zeta, 100 * deviation, 100 * over, 100 * step_overshoot(zeta), settle, settle_an
            )
            result.values[f"deviation/{zeta:g}"] = deviation
            result.values[f"overshoot/{zeta:g}"] = over
            result.check(
                f"ζ = {zeta:g}: max deviation from the analytic response / |e0|", deviation, 0.02
            )
            result.check(
                f"ζ = {zeta:g}: |overshoot measured − analytic|",
                abs(over - step_overshoot(zeta)),
                0.01,
            )
            panels.append((zeta, t, resp.e / e0, analytic[:, 0] / e0[0]))
    result.tables.append(table)
    result.figures.append(plots.damping(ctx.output / "damping.png", omega, panels))
    worst = max(result.values[f"deviation/{z:g}"] for z in ZETAS)
    result.summary.append(
        f"measured responses within {100 * worst:.2f}% of |e0| of the analytic solution"
    )
    return result
