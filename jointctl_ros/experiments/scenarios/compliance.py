"""Compliance: impedance control holding a pose while the bridge pushes the end effector."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from jointctl_ros.core.laws.impedance import Impedance, static_deflection
from jointctl_ros.experiments import metrics, plots
from jointctl_ros.experiments.context import DT, ExperimentContext
from jointctl_ros.experiments.recording import Recording
from jointctl_ros.experiments.results import ScenarioResult, Table
from jointctl_ros.experiments.scenarios import common
from jointctl_ros.experiments.session import ExperimentError, Session

NAME = "compliance"
LAW = Impedance.name
FORCE = np.array([0.0, 0.0, -2.0])  # [N], world frame, at the end-effector link origin
INERTIA = 0.5  # [kg m²] M_d of the sweeps
STIFFNESS = (100.0, 200.0, 400.0, 800.0)  # [Nm/rad]
ZETAS = (0.25, 1.0, 2.0)  # damping sweep at K_d = 100
ONSET = 1e-6  # [rad] deflection that marks the start of the push in the record


@dataclass(frozen=True)
class Push:
    label: str
    stiffness: np.ndarray
    damping: np.ndarray
    inertia: np.ndarray


def damping_for(stiffness: np.ndarray, inertia: np.ndarray, zeta: float) -> np.ndarray:
    """D_d = 2ζ√(K_d M_d): damping ratio ζ of M_d ë + D_d ė + K_d e = 0."""
    return 2.0 * zeta * np.sqrt(stiffness * inertia)


def uniform(label: str, k: float, zeta: float, n: int) -> Push:
    K, M = np.full(n, k), np.full(n, INERTIA)
    return Push(label, K, damping_for(K, M, zeta), M)


def push(session: Session, link: str, hold: float, release: float) -> tuple[Recording, float]:
    """Push with FORCE for ``hold`` s, release, wait ``release`` s; returns (rec, onset).

    The wrench takes effect when the bridge receives it, so the onset is read from the
    record: the last sample before the error leaves its resting value.
    """
    return common.without_gaps(lambda: push_once(session, link, hold, release))


def push_once(session: Session, link: str, hold: float, release: float) -> tuple[Recording, float]:
    common.wait_at_rest(session, 1e-5)
    session.rec.start_recording()
    session.wait_until(session.now + 0.05)
    t_sent = session.now
    session.apply_wrench(link, FORCE.tolist())  # acknowledged: in force at the bridge
    session.wait_until(session.now + hold)
    # The recorder may lag the bridge, so "now" may be well before the push took effect:
    # find the onset in the record, then hold the push a full ``hold`` past it.
    onset = push_onset(session.rec.snapshot(), t_sent)
    if onset is not None:
        session.wait_until(onset + hold)
    rec = session.rec.stop_recording()
    session.apply_wrench(link, (0.0, 0.0, 0.0))
    session.wait_until(session.now + release)
    if rec.gaps(DT):
        return rec, math.nan  # repeated by without_gaps: the onset may be among the lost
    if onset is None:
        raise ExperimentError(f"the push on {link} did not move the arm (wrench not applied?)")
    return rec.window(onset, onset + hold), onset


def push_onset(rec: Recording, t_sent: float) -> float | None:
    """The last sample before the error leaves its resting value after ``t_sent`` [s]."""
    before = rec.t_c <= t_sent
    rest = rec.e[before].mean(axis=0) if np.any(before) else np.zeros(rec.n)
    moved = np.flatnonzero((rec.t_c > t_sent) & (np.linalg.norm(rec.e - rest, axis=1) > ONSET))
    return float(rec.t_c[max(moved[0] - 1, 0)]) if moved.size else None


def run(ctx: ExperimentContext) -> ScenarioResult:
    """What it shows: the arm yields like a spring — softer K_d, larger deflection; D_d
    shapes how it gets there. The static deflection is compared with docs/theory.md item 3,
    q − q_d = K_d⁻¹ M_d B(q)⁻¹ Jᵀ F (evaluated at the deflected q, where the equilibrium
    holds exactly), and with the naive reading "the joint stiffness is K_d", K_d⁻¹ Jᵀ F,
    which is right only for M_d = B(q) — never for a diagonal M_d on a real arm.
    """
    result = ScenarioResult(NAME)
    if not ctx.wants(LAW):
        result.summary.append(f"skipped: needs the {LAW} law")
        return result
    model, n, link = ctx.model, ctx.model.n, ctx.end_effector
    q_c = common.home(ctx.robot)
    hold, release = (1.0, 0.5) if ctx.fast else (1.5, 1.0)
    stiffness = (STIFFNESS[0], STIFFNESS[2]) if ctx.fast else STIFFNESS
    runs = [uniform(f"K_d = {k:g}", k, 1.0, n) for k in stiffness]
    if not ctx.fast:
        runs += [uniform(f"K_d = 100, ζ = {z:g}", 100.0, z, n) for z in ZETAS if z != 1.0]
        # Diagonal M_d = diag B(q_c) with the same K_d/M_d as the K_d = 100 run.
        M = np.diag(model.B(q_c)).copy()
        K = M * (100.0 / INERTIA)
        runs.append(Push("M_d = diag B(q_c)", K, damping_for(K, M, 1.0), M))
    table = Table(
        NAME,
        f"Compliance: static deflection under a push F = {FORCE.tolist()} N at {link}",
        [
            "run",
            "K_d [Nm/rad]",
            "D_d [Nm s/rad]",
            "M_d [kg m²]",
            "‖q − q_d‖ [rad]",
            "EE displacement [mm]",
            "error vs K_d⁻¹M_dB⁻¹JᵀF [%]",
            "error vs K_d⁻¹JᵀF [%]",
            "overshoot [%]",
            "settling 2% [s]",
        ],
        note="Predictions at the deflected q. K_d⁻¹JᵀF is the naive 'apparent stiffness = "
        "K_d' reading; it holds only for M_d = B(q). Vectors of gains shown by their mean.",
    )
    sweep_points: list[tuple[float, float, np.ndarray]] = []
    transients: list[tuple[str, np.ndarray, np.ndarray]] = []
    errors: list[float] = []
    ee0 = model.frame_position(q_c, link)
    params = ctx.base_params.with_bridge(initial_positions=q_c.tolist())
    with ctx.session(params, NAME) as session:
        for i, spec in enumerate(runs):
            ctx.progress(NAME, LAW, f"run {i + 1}/{len(runs)}: {spec.label}")
            common.set_law(
                session,
                LAW,
                {
                    "stiffness": spec.stiffness.tolist(),
                    "damping": spec.damping.tolist(),
                    "inertia": spec.inertia.tolist(),
                },
            )
            rec, onset = push(session, link, hold, release)
            t = rec.t_c - onset
            deflection = -rec.e  # q − q_d
            static = metrics.final_value(rec.t_c, deflection, 0.2)
            q_def = q_c + static
            tau_ext = model.frame_jacobian(q_def, link)[:3].T @ FORCE
            predicted = static_deflection(model, q_def, tau_ext, spec.stiffness, spec.inertia)
            naive = tau_ext / spec.stiffness
            err = metrics.relative_error(static, predicted)
            err_naive = metrics.relative_error(static, naive)
            errors.append(err)
            ee = (
                np.array(
                    [np.linalg.norm(model.frame_position(q_c + d, link) - ee0) for d in deflection]
                )
                * 1e3
            )
            ee_static = float(np.linalg.norm(model.frame_position(q_def, link) - ee0) * 1e3)
            # Progress along the static deflection: 0 -> 1, overshoot above 1.
            s = deflection @ static / float(static @ static)
            over = float(metrics.overshoot(s - 1.0, -1.0)[0])
            settle = float(metrics.settling_time(rec.t_c, s - 1.0, 0.02, -1.0)[0])
            table.add(
                spec.label,
                float(np.mean(spec.stiffness)),
                float(np.mean(spec.damping)),
                float(np.mean(spec.inertia)),
                float(np.linalg.norm(static)),
                ee_static,
                100 * err,
                100 * err_naive,
                100 * over,
                settle,
            )
            result.values[f"error/{spec.label}"] = err
            result.values[f"naive_error/{spec.label}"] = err_naive
            result.values[f"deflection/{spec.label}"] = float(np.linalg.norm(static))
            if spec.label.startswith("K_d = ") and "ζ" not in spec.label:
                sweep_points.append((float(spec.stiffness[0]), ee_static, static))
            if "ζ" in spec.label or spec.label == "K_d = 100":
                zeta = spec.label.split("ζ = ")[-1] if "ζ" in spec.label else "1"
                transients.append((f"ζ = {zeta}", t, ee))
    result.tables.append(table)
    result.check(
        "static deflection vs K_d⁻¹ M_d B(q)⁻¹ Jᵀ F: worst relative error", max(errors), 0.05
    )
    k_sorted = sorted(sweep_points)
    softer_bends_more = all(a[1] > b[1] for a, b in itertools.pairwise(k_sorted))
    result.check(
        "a stiffer K_d gives a smaller deflection (1 = yes)", float(softer_bends_more), 1.0, ">="
    )
    if "naive_error/M_d = diag B(q_c)" in result.values:
        result.values["caveat"] = (
            result.values["naive_error/K_d = 100"],
            result.values["naive_error/M_d = diag B(q_c)"],
        )
    # Predicted line: the linearised deflection J K_d⁻¹ M_d B⁻¹ Jᵀ F at q_c over K_d.
    J = model.frame_jacobian(q_c, link)[:3]
    tau_c = J.T @ FORCE
    k_line = np.geomspace(min(stiffness) / 1.5, max(stiffness) * 1.5, 40)
    line = (
        np.array(
            [
                np.linalg.norm(
                    J @ static_deflection(model, q_c, tau_c, np.full(n, k), np.full(n, INERTIA))
                )
                for k in k_line
            ]
        )
        * 1e3
    )
    result.figures.append(
        plots.deflection_vs_stiffness(
            ctx.output / "compliance_stiffness.png",
            np.array([p[0] for p in k_sorted]),
            np.array([p[1] for p in k_sorted]),
            k_line,
            line,
            float(np.linalg.norm(FORCE)),
        )
    )
    if len(transients) > 1:
        k100 = next((p for p in sweep_points if p[0] == 100.0), None)
        static_mm = (
            float(np.linalg.norm(model.frame_position(q_c + k100[2], link) - ee0)) * 1e3
            if k100
            else math.nan
        )
        result.figures.append(
            plots.push_transients(
                ctx.output / "compliance_damping.png",
                "Impedance, K_d = 100 Nm/rad: the damping D_d shapes the yield",
                transients,
                static_mm,
            )
        )
    result.summary.append(
        f"static deflection within {100 * max(errors):.2f}% of K_d⁻¹M_dB⁻¹JᵀF in every run"
    )
    return result
