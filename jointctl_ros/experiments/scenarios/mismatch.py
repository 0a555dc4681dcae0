"""Mismatch: an unmodelled payload and unmodelled joint friction in the bridge."""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np

from jointctl_ros.core.laws import LAWS
from jointctl_ros.core.trajectory import JointTrajectory
from jointctl_ros.experiments import metrics, motions, plots
from jointctl_ros.experiments.context import ExperimentContext
from jointctl_ros.experiments.results import ScenarioResult, Table
from jointctl_ros.experiments.scenarios import common, gain_sets
from jointctl_ros.experiments.scenarios.tracking import via_offsets

NAME = "mismatch"
ZETA_BASE = 0.7
ZETA_HIGH = 2.0
#: small on purpose: the wrist joints are light, and gains scaled by their inertia make them
#: soft (B_66 ω² ≈ 0.9 Nm/rad at ω = 10 rad/s), so even 0.5 kg bends the wrist visibly
PAYLOAD = {"payload_mass": 0.5, "payload_offset": [0.0, 0.0, 0.05]}  # [kg], [m]
#: Coulomb friction per joint [Nm], roughly in proportion to the joints' size
FRICTION = {"joint_friction": [1.0, 1.0, 0.5, 0.5, 0.2, 0.2, 0.1]}


@dataclass(frozen=True)
class Condition:
    label: str
    bridge: dict[str, Any]

    def for_joints(self, n: int) -> dict[str, Any]:
        """The bridge's parameters for an ``n``-joint arm: FRICTION's are per joint
        (common.per_joint)."""
        return {
            k: common.per_joint(v, n).tolist() if k in FRICTION else v
            for k, v in self.bridge.items()
        }


CONDITIONS = (
    Condition("exact model", {}),
    Condition("payload 0.5 kg", PAYLOAD),
    Condition("friction", FRICTION),
)


def run(ctx: ExperimentContext) -> ScenarioResult:
    """What it shows: every law relies on the model; when the simulated arm carries a
    payload the controller does not know about, or its joints have friction, the tracking
    error grows. The seed's design note suggests robust terms such as higher damping when
    the model is uncertain: each law is run with its baseline damping ratio and with a
    higher one.
    """
    q0 = common.home(ctx.robot)
    offsets, n = via_offsets(ctx.model, q0), ctx.model.n

    def via(start: float, via_times: list[float]) -> JointTrajectory:
        return motions.via_points(ctx.joint_names, q0, q0 + offsets, via_times, start)

    result = ScenarioResult(NAME)
    laws = [law for law in LAWS if ctx.wants(law)]
    conditions = CONDITIONS[:2] if ctx.fast else CONDITIONS
    zetas = (ZETA_BASE,) if ctx.fast else (ZETA_BASE, ZETA_HIGH)
    via_times = [0.6, 1.2, 1.8] if ctx.fast else [1.0, 2.0, 3.0]
    hold = 0.5 if ctx.fast else 1.0
    table = Table(
        NAME,
        "Mismatch: tracking the quintic via-point trajectory with an unmodelled payload / friction",
        [
            "condition",
            "law",
            "ζ",
            "RMS ‖e‖ moving [rad]",
            "max |e_i| moving [rad]",
            "final max |e_i| [rad]",
            "worst joint",
        ],
        note=f"{gain_sets.note(gain_sets.OMEGA, None)} Payload: "
        f"{PAYLOAD['payload_mass']} kg at {PAYLOAD['payload_offset']} m in the last link; "
        f"friction: {common.per_joint(FRICTION['joint_friction'], n).tolist()} Nm. "
        f"Final error: mean over the last 0.3 s of a {hold:g} s hold after the trajectory.",
    )
    rms: dict[tuple[str, str, float], float] = {}
    final: dict[tuple[str, str, float], float] = {}
    total = len(conditions) * len(laws) * len(zetas)
    count = 0
    for cond in conditions:
        params = ctx.base_params.with_bridge(initial_positions=q0.tolist(), **cond.for_joints(n))
        with ctx.session(params, NAME) as session:
            for law in laws:
                for zeta in zetas:
                    count += 1
                    ctx.progress(NAME, law, f"run {count}/{total}: {cond.label}, ζ = {zeta:g}")
                    gains = gain_sets.comparable(ctx.model, q0, gain_sets.OMEGA, zeta)[law]
                    common.set_law(session, law, ctx.gains(law, gains))
                    common.wait_at_rest(session, limit=1.0)
                    rec, t0, t_end = common.record_trajectory(
                        session, partial(via, via_times=via_times), hold, ctx.model
                    )
                    moving = rec.window(t0, t_end)
                    rest = rec.window(t_end + hold - 0.3)
                    key = (cond.label, law, zeta)
                    rms[key] = metrics.rms_norm(moving.e)
                    offset = np.abs(rest.e.mean(axis=0))
                    final[key] = float(np.max(offset))
                    worst = ctx.joint_names[int(np.argmax(offset))]
                    table.add(
                        cond.label,
                        law,
                        zeta,
                        rms[key],
                        float(np.max(metrics.max_abs(moving.e))),
                        final[key],
                        worst,
                    )
    result.tables.append(table)
    nominal = conditions[0].label
    for cond in conditions[1:]:
        for law in laws:
            growth = rms[(cond.label, law, ZETA_BASE)] / rms[(nominal, law, ZETA_BASE)]
            result.values[f"growth/{cond.label}/{law}"] = growth
            result.check(
                f"{cond.label}: {law} RMS error grows (ratio to the exact model)", growth, 1.0, ">="
            )
    if len(zetas) > 1:
        for cond in conditions[1:]:
            for law in laws:
                gain = rms[(cond.label, law, ZETA_HIGH)] / rms[(cond.label, law, ZETA_BASE)]
                result.values[f"damping/{cond.label}/{law}"] = gain
    result.values["rms"] = rms
    result.values["final"] = final
    groups = [f"{c.label}\nζ = {z:g}" for c in conditions for z in zetas]
    series = {law: [rms[(c.label, law, z)] for c in conditions for z in zetas] for law in laws}
    result.figures.append(
        plots.grouped_bars(
            ctx.output / "mismatch_rms.png",
            "Tracking error with an unmodelled payload / friction",
            "RMS ‖e‖ while moving [rad]",
            groups,
            series,
        )
    )
    series_f = {law: [final[(c.label, law, z)] for c in conditions for z in zetas] for law in laws}
    result.figures.append(
        plots.grouped_bars(
            ctx.output / "mismatch_final.png",
            "Steady-state error after the motion",
            "final max |e| [rad]",
            groups,
            series_f,
        )
    )
    for law in laws:
        worst = max(result.values[f"growth/{c.label}/{law}"] for c in conditions[1:])
        result.summary.append(f"{law}: mismatch multiplies the RMS error by up to {worst:.1f}")
    return result
