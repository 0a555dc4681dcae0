"""Soft limits: a fast move of one joint to the edge of its limit margin, term off and on."""

from __future__ import annotations

import numpy as np

from jointctl_ros.core.laws import PDGravity
from jointctl_ros.experiments import motions, plots
from jointctl_ros.experiments.context import ExperimentContext
from jointctl_ros.experiments.recording import Recording
from jointctl_ros.experiments.results import ScenarioResult, Table
from jointctl_ros.experiments.scenarios import common, gain_sets

NAME = "limits"
JOINT = 3  # the elbow: a heavy joint with gravity on it, its lower limit in reach of home
ZETA = 0.3  # light damping: PD + g lags a fast move and overshoots where it stops
MARGIN = 0.2  # [rad]
#: the moved joint's repulsion [Nm] and damping [Nm·s/rad]; the other joints get a light
#: one (the light wrist cannot take the elbow's at 1 kHz, the stability check says)
PEAK, DAMPING = 100.0, 20.0
SOFT: dict[str, object] = {
    "soft_limits.margin": MARGIN,
    "soft_limits.max_torque": [PEAK if j == JOINT else 1.0 for j in range(7)],
    "soft_limits.damping": [DAMPING if j == JOINT else 0.02 for j in range(7)],
}


def run(ctx: ExperimentContext) -> ScenarioResult:
    """What it shows: a joint driven fast towards its lower limit overshoots the point
    where it should stop; with soft limits on, the repulsion inside the margin cuts the
    overshoot into the margin, while a reference that itself ends inside the margin is
    reached as without the term (the term acts only beyond the reference).
    """
    q0 = common.home(ctx.robot)
    lower = float(ctx.model.position_lower[JOINT])
    margin = MARGIN
    edge = lower + margin
    duration = 0.35
    hold = 0.6 if ctx.fast else 1.2
    gains = ctx.gains(
        PDGravity.name, gain_sets.comparable(ctx.model, q0, gain_sets.OMEGA, ZETA)[PDGravity.name]
    )
    cases: list[tuple[str, bool, float]] = [
        ("to the margin's edge, soft limits off", False, edge),
        ("to the margin's edge, soft limits on", True, edge),
    ]
    if not ctx.fast:
        inside = edge - 0.5 * margin
        cases += [
            ("into the margin, soft limits off", False, inside),
            ("into the margin, soft limits on", True, inside),
        ]
    table = Table(
        NAME,
        f"Soft limits: {ctx.joint_names[JOINT]} moved fast towards its lower limit",
        [
            "case",
            "target − lower limit [rad]",
            "overshoot past the target [rad]",
            "deepest point in the margin [rad]",
            "final |e| [rad]",
            "peak |τ| [Nm]",
        ],
        note=f"PD + gravity, inertia-scaled gains ω = {gain_sets.OMEGA:g} rad/s, ζ = {ZETA:g}; "
        f"a {duration:g} s quintic move from home, then a {hold:g} s hold. Soft limits on "
        f"the moved joint: margin {MARGIN:g} rad, max_torque {PEAK:g} Nm, damping "
        f"{DAMPING:g} Nm·s/rad. Depth in the margin: lower + margin − min q (0: never "
        "entered). Final error: mean over the last 0.2 s.",
    )
    result = ScenarioResult(NAME)
    runs: dict[str, tuple[Recording, float]] = {}
    params = ctx.base_params.with_bridge(initial_positions=q0.tolist())
    with ctx.session(params, NAME) as session:
        common.set_law(session, PDGravity.name, gains)
        session.set_parameters(dict(SOFT))
        for count, (label, enabled, target) in enumerate(cases, 1):
            ctx.progress(NAME, PDGravity.name, f"run {count}/{len(cases)}: {label}")
            session.set_parameters({"soft_limits.enabled": enabled})
            common.move_to(session, q0, 0.6, 1.5)
            goal = q0.copy()
            goal[JOINT] = target
            t0 = common.start_time(session)
            session.rec.start_recording()
            common.send_and_check(
                session, motions.move(ctx.joint_names, goal, t0, duration), t0 + duration + hold
            )
            rec = session.rec.stop_recording().window(t0)
            runs[label] = (rec, t0)
            q = rec.q_fb[:, JOINT]
            overshoot = max(0.0, target - float(q.min()))
            depth = max(0.0, edge - float(q.min()))
            final = float(np.abs(rec.window(t0 + duration + hold - 0.2).e[:, JOINT]).mean())
            peak = float(np.abs(rec.tau_cmd[:, JOINT]).max())
            table.add(label, target - lower, overshoot, depth, final, peak)
            result.values[f"depth/{label}"] = depth
            result.values[f"final/{label}"] = final
    result.tables.append(table)
    off, on = (result.values[f"depth/{c[0]}"] for c in cases[:2])
    result.check("the move without soft limits overshoots into the margin [rad]", off, 0.01, ">=")
    result.check("soft limits cut the depth in the margin (on / off)", on / off, 0.75)
    result.summary.append(
        f"overshoot into the margin: {off:.4f} rad without soft limits, {on:.4f} rad with them"
    )
    if len(cases) > 2:
        final_off, final_on = (result.values[f"final/{c[0]}"] for c in cases[2:])
        result.check(
            "a reference inside the margin is reached with the term on: final |e| [rad]",
            final_on,
            max(2.0 * final_off, 1e-3),
        )
    result.figures.append(
        plots.limit_approach(
            ctx.output / "limits.png",
            f"{ctx.joint_names[JOINT]} driven towards its lower limit",
            runs,
            JOINT,
            lower,
            edge,
        )
    )
    return result
