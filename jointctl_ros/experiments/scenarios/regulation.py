"""Regulation: a step to a stationary goal q_d from several starting poses, all laws."""

from __future__ import annotations

import numpy as np

from jointctl_ros.core.laws import LAWS, Impedance, PDGravity
from jointctl_ros.core.laws.pd_gravity import lyapunov
from jointctl_ros.core.model import RobotModel
from jointctl_ros.experiments import metrics, plots, render
from jointctl_ros.experiments.context import ExperimentContext
from jointctl_ros.experiments.recording import Recording
from jointctl_ros.experiments.results import ScenarioResult
from jointctl_ros.experiments.scenarios import common, gain_sets

NAME = "regulation"
#: offsets q0 − q_d [rad] of the starting poses on a 7-joint arm (alternating signs:
#: every joint moves; any other arm: see start_poses)
OFFSETS = (
    np.array([0.2, -0.2, 0.2, -0.2, 0.2, -0.2, 0.2]),
    np.array([-0.3, 0.25, -0.2, 0.3, -0.3, 0.25, -0.3]),
    np.array([0.1, 0.3, -0.1, 0.15, 0.3, -0.2, 0.1]),
)


def start_poses(ctx: ExperimentContext, q_d: np.ndarray) -> list[np.ndarray]:
    """The starting poses q0 [rad] (the first only in a fast run), OFFSETS from ``q_d``
    bounded by the joint limits (common.displacements)."""
    offsets = OFFSETS[:1] if ctx.fast else OFFSETS
    return [q_d + common.displacements(ctx.model, q_d, offset) for offset in offsets]


def lyapunov_series(model: RobotModel, rec: Recording, kp: np.ndarray) -> np.ndarray:
    """V recomputed from the recorded feedback and error with the model, shape (k,)."""
    q_d = rec.q_fb + rec.e
    return np.array(
        [lyapunov(model, rec.q_fb[i], rec.dq_fb[i], q_d[i], kp) for i in range(rec.t_c.size)]
    )


def topic_lyapunov(rec: Recording, t0: float, v_model: np.ndarray) -> tuple[np.ndarray, float]:
    """The ~/lyapunov values of the controller_state samples from t0 on (NaN where one is
    missing). Returns (V from the topic, shape of ``v_model``; max difference / V(0),
    infinite if a value is missing)."""
    t_c = rec.t_c[rec.t_c >= t0][: v_model.size]
    by_stamp = dict(zip(rec.t_v.tolist(), rec.V.tolist(), strict=True))
    v_topic = np.full_like(v_model, np.nan)
    v_topic[: t_c.size] = [by_stamp.get(t, np.nan) for t in t_c.tolist()]
    if np.isnan(v_topic).any():
        return v_topic, np.inf
    return v_topic, float(np.max(np.abs(v_topic - v_model))) / float(v_model[0])


def run(ctx: ExperimentContext) -> ScenarioResult:
    """What it shows: every law converges to a stationary goal (the seed's first claim,
    proven for PD + gravity with the Lyapunov function V = ½q̇ᵀBq̇ + ½eᵀK_P e, which must
    never rise). One bridge per start pose q0 (its initial position); each run makes a step
    from q0 to q_d by moving to q_d and resetting the bridge (see common.step_response).
    """
    result = ScenarioResult(NAME)
    q_d = common.home(ctx.robot)
    starts = start_poses(ctx, q_d)
    duration = 1.5 if ctx.fast else 3.0  # fast: PD+g settles (2%) at ~0.94 s
    gains = gain_sets.comparable(ctx.model, q_d)
    gains[Impedance.name] = dict(gain_sets.SEED_IMPEDANCE)
    laws = [law for law in LAWS if ctx.wants(law)]
    table = common.law_table(
        NAME,
        "Regulation: step to a stationary q_d",
        "q0",
        ["max |e0| [rad]", "settling 2% [s]", "overshoot [%]", "final max |e| [rad]"],
        note="Settling time and overshoot: the slowest / largest joint. Final error: mean of "
        "the last 0.1 s.",
    )
    runs: dict[tuple[int, str], tuple[Recording, float]] = {}
    lyap_checks: list[tuple[float, float]] = []
    count, total = 0, len(starts) * len(laws)
    for i, q0 in enumerate(starts):
        params = ctx.base_params.with_bridge(initial_positions=q0.tolist())
        with ctx.session(params, NAME) as session:
            for law in laws:
                count += 1
                ctx.progress(NAME, law, f"run {count}/{total}: from q0 #{i + 1}")
                law_gains = ctx.gains(law, gains[law])
                common.set_law(session, law, law_gains)
                rec, t0 = common.step_response(session, q_d, duration, (0.8, 0.1))
                common.check_reference(rec, t0, q_d)
                resp = rec.window(t0)
                e0 = resp.e[0]
                result.values[f"e0/{law}/{i}"] = float(np.max(np.abs(e0)))
                runs[(i, law)] = (rec, t0)
                settle = metrics.settling_time(resp.t_c, resp.e, 0.02, e0)
                over = metrics.overshoot(resp.e, e0)
                final = metrics.final_value(resp.t_c, np.abs(resp.e), 0.1)
                peak = metrics.max_abs(resp.tau_cmd)
                table.add(
                    f"#{i + 1}",
                    law,
                    float(np.max(np.abs(e0))),
                    float(np.nanmax(settle)),
                    100 * float(np.nanmax(over)),
                    float(np.max(final)),
                    float(np.max(peak)),
                )
                result.values[f"final_error/{law}/{i}"] = float(np.max(final))
                result.values[f"settling/{law}/{i}"] = float(np.nanmax(settle))
                if law == PDGravity.name:
                    kp = np.asarray(law_gains["kp"], dtype=float)
                    v_model = lyapunov_series(ctx.model, resp, kp)
                    v_topic, agree = topic_lyapunov(rec, t0, v_model)
                    rise = metrics.largest_increase(v_model) / v_model[0]
                    lyap_checks.append((rise, agree))
                    result.values[f"lyapunov/{i}"] = (resp.t_c - t0, v_model, v_topic)
    for law in laws:
        # Converged = inside the 2% band of the step at the end of the window.
        worst = max(
            result.values[f"final_error/{law}/{i}"] / result.values[f"e0/{law}/{i}"]
            for i in range(len(starts))
        )
        result.check(
            f"{law} converges to the stationary goal: final max |e| / max |e0|", worst, 0.02
        )
    if lyap_checks:
        result.check(
            "PD+g: V never rises (largest rise / V(0))", max(r for r, _ in lyap_checks), 1e-3
        )
        result.check(
            "PD+g: V from ~/lyapunov agrees with V recomputed from q, q̇ (max diff / V(0))",
            max(a for _, a in lyap_checks),
            1e-3,
        )
    result.tables.append(table)
    for law in laws:
        rec, t0 = runs[(0, law)]
        result.figures.append(
            plots.step_response(
                ctx.output / f"regulation_{law}.png",
                rec,
                t0,
                f"Regulation, {LAWS[law].label}: step from q0 #1 to q_d",
            )
        )
    if not ctx.fast and PDGravity.name in laws:
        rec, t0 = runs[(0, PDGravity.name)]
        try:
            result.figures.append(
                render.strip(
                    ctx.output / "regulation_strip.png",
                    ctx.robot,
                    rec,
                    t0,
                    (0.0, 0.1, 0.25, 0.5, 2.0),
                    "PD + gravity compensation: the arm at key instants after the step",
                )
            )
        except Exception as exc:  # optional picture: never lose the measurements for it
            result.summary.append(f"image strip skipped: {exc}")
    if "lyapunov/0" in result.values:
        series = [result.values[f"lyapunov/{i}"] for i in range(len(starts))]
        result.figures.append(plots.lyapunov(ctx.output / "regulation_lyapunov.png", series))
    slowest = {
        law: max(result.values[f"settling/{law}/{i}"] for i in range(len(starts))) for law in laws
    }
    result.summary.append(
        "every law reaches the stationary goal; 2% settling: "
        + ", ".join(f"{law} {t:.2f} s" for law, t in slowest.items())
    )
    return result
