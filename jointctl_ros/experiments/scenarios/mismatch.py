"""Mismatch: an unmodelled payload and joint friction in the bridge, and their compensation."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from jointctl_ros.core.config import PARAMETERS
from jointctl_ros.core.gains import inertia_floor
from jointctl_ros.core.laws import LAWS, make_law
from jointctl_ros.core.trajectory import JointTrajectory
from jointctl_ros.experiments import metrics, motions, plots
from jointctl_ros.experiments.context import ExperimentContext
from jointctl_ros.experiments.results import ScenarioResult, Table
from jointctl_ros.experiments.scenarios import common, gain_sets
from jointctl_ros.experiments.scenarios.tracking import via_offsets
from jointctl_ros.experiments.session import Session

NAME = "mismatch"
ZETA_BASE = 0.7
ZETA_HIGH = 2.0
#: small on purpose: the wrist joints are light, and gains scaled by their inertia make them
#: soft (B_66 ω² ≈ 0.9 Nm/rad at ω = 10 rad/s), so even 0.5 kg bends the wrist visibly
PAYLOAD: dict[str, Any] = {"payload_mass": 0.5, "payload_offset": [0.0, 0.0, 0.05]}  # [kg], [m]
#: Coulomb friction per joint [Nm], roughly in proportion to the joints' size
COULOMB = [1.0, 1.0, 0.5, 0.5, 0.2, 0.2, 0.1]
FRICTION = {"joint_friction": COULOMB}
#: ε [rad/s] of the compensation's tanh: the reference velocity is clean, so it can be
#: small (the bridge's friction is a true sign with stiction; at 0.01 the RMS error of
#: inverse dynamics is about 4x that of 0.002, the deficit while |q̇_d| < ε)
EPSILON = 0.002
#: the velocity filter's cutoff [Hz] of the filter rows
CUTOFF = 50.0


def compensation(scale: float = 1.0) -> dict[str, Any]:
    """Controller parameters compensating :data:`COULOMB` times ``scale``."""
    return {
        "friction.enabled": True,
        "friction.coulomb": [scale * f for f in COULOMB],
        "friction.epsilon": EPSILON,
    }


FILTER = {"velocity_filter.cutoff": CUTOFF}
#: the bridge's arm with both the payload and the friction
BOTH = {**PAYLOAD, **FRICTION}
#: the integral term's bound [Nm] per joint: well above the static torque of the payload
INTEGRAL_LIMIT = 20.0
#: k_i as a share of the smallest Routh-Hurwitz bound k·d·B_ii over the laws run
#: (core/integral.py): at half of it an unmodelled payload kept the wrist oscillating
#: (docs/experiments.md §9), since the heavier true arm shrinks the effective gains
INTEGRAL_SHARE = 0.2


def payload_compensation(scale: float = 1.0) -> dict[str, Any]:
    """Controller parameters telling it :data:`PAYLOAD`, its mass times ``scale``; the
    frame (the bridge's, the last link of the chain) is filled in per robot by
    :func:`_switch`."""
    return {
        "payload.mass": scale * PAYLOAD["payload_mass"],
        "payload.com": list(PAYLOAD["payload_offset"]),
    }


@dataclass(frozen=True)
class Condition:
    """One row group of the table: what the bridge's arm has that the model lacks, and
    what the controller is told (its parameters, set at runtime before the row).

    ``controller``: node parameters by full name; ``law_params``: parameters of the law
    under test by the name after ``<law>.``; ``integral``: the integral term on, its gain
    computed per run from the laws' gains (:func:`integral_gain`). Conditions with the
    same ``bridge`` share one session, in the order they are listed.
    """

    label: str
    bridge: Mapping[str, Any] = field(default_factory=dict)
    controller: Mapping[str, Any] = field(default_factory=dict)
    law_params: Mapping[str, Any] = field(default_factory=dict)
    integral: bool = False
    #: damping ratios run: the compensated rows only at the baseline
    zetas: tuple[float, ...] = (ZETA_BASE, ZETA_HIGH)
    fast: bool = False  # part of the fast version (the system test)

    @property
    def compensated(self) -> bool:
        return bool(self.controller or self.law_params or self.integral)

    def for_joints(self, n: int) -> dict[str, Any]:
        """The bridge's parameters for an ``n``-joint arm: FRICTION's are per joint
        (common.per_joint)."""
        return {
            k: common.per_joint(v, n).tolist() if k in FRICTION else v
            for k, v in self.bridge.items()
        }


CONDITIONS = (
    Condition("exact model", fast=True),
    Condition("payload 0.5 kg", PAYLOAD, fast=True),
    Condition("friction", FRICTION, fast=True),
    Condition("friction, compensation on", FRICTION, compensation(), zetas=(ZETA_BASE,), fast=True),
    Condition(
        "friction, compensation on, coefficients 20 % low",
        FRICTION,
        compensation(0.8),
        zetas=(ZETA_BASE,),
    ),
    Condition(
        "friction, compensation on, coefficients 20 % high",
        FRICTION,
        compensation(1.2),
        zetas=(ZETA_BASE,),
    ),
    Condition(f"exact model, filter {CUTOFF:g} Hz", {}, FILTER, zetas=(ZETA_BASE,)),
    Condition(
        f"friction, compensation on, filter {CUTOFF:g} Hz",
        FRICTION,
        {**compensation(), **FILTER},
        zetas=(ZETA_BASE,),
    ),
    Condition(
        "payload 0.5 kg, compensation on", PAYLOAD, payload_compensation(), zetas=(ZETA_BASE,)
    ),
    Condition(
        "payload 0.5 kg, compensation 20 % low",
        PAYLOAD,
        payload_compensation(0.8),
        zetas=(ZETA_BASE,),
    ),
    Condition("payload 0.5 kg, integral on", PAYLOAD, integral=True, zetas=(ZETA_BASE,)),
    Condition(
        "friction, compensation on, integral on",
        FRICTION,
        compensation(),
        integral=True,
        zetas=(ZETA_BASE,),
    ),
    Condition(
        "friction and payload, both compensated",
        BOTH,
        {**compensation(), **payload_compensation()},
        zetas=(ZETA_BASE,),
    ),
    Condition(
        "friction and payload, both compensated, integral on",
        BOTH,
        {**compensation(), **payload_compensation()},
        integral=True,
        zetas=(ZETA_BASE,),
    ),
)


def sessions(conditions: Sequence[Condition]) -> list[list[Condition]]:
    """The conditions grouped by their bridge parameters, in order of first appearance."""
    groups: dict[str, list[Condition]] = {}
    for cond in conditions:
        groups.setdefault(repr(sorted(cond.bridge.items())), []).append(cond)
    return list(groups.values())


def _base(ctx: ExperimentContext, name: str) -> Any:
    """A controller parameter's value when no condition sets it (the config's, else the
    declared default), to undo the previous condition's change."""
    if name in ctx.base_params.controller:
        return ctx.base_params.controller[name]
    return PARAMETERS[name].default


def integral_gain(
    ctx: ExperimentContext, q0: np.ndarray, laws: Sequence[str], zetas: Sequence[float]
) -> list[float]:
    """k_i [Nm/(rad·s)] per joint: :data:`INTEGRAL_SHARE` of the smallest Routh-Hurwitz
    bound k·d·B_ii over ``laws`` at each of ``zetas`` with the gains the runs give them,
    on the smallest B_ii as the config checks it, so no law switch with the term on is
    refused."""
    model = ctx.model
    floor = inertia_floor(model.B, model.position_lower, model.position_upper)
    bounds = []
    for zeta in zetas:
        presets = gain_sets.comparable(model, q0, gain_sets.OMEGA, zeta)
        for law in laws:
            k, d = make_law(law, model, ctx.gains(law, presets[law])).error_rates(floor)
            bounds.append(k * d * floor)
    return (INTEGRAL_SHARE * np.min(bounds, axis=0)).tolist()


def controller_params(cond: Condition, gain: Sequence[float], frame: str, n: int) -> dict[str, Any]:
    """``cond``'s controller parameters for an ``n``-joint arm: the Coulomb coefficients per
    joint, the payload on the bridge's ``frame``, the integral term with ``gain``."""
    values = dict(cond.controller)
    if isinstance(values.get("friction.coulomb"), list):
        values["friction.coulomb"] = common.per_joint(values["friction.coulomb"], n).tolist()
    if "payload.mass" in values:
        values["payload.frame"] = frame
    if cond.integral:
        values.update(
            {
                "integral.gain": list(gain),
                "integral.limit": INTEGRAL_LIMIT,
                "integral.enabled": True,
            }
        )
    return values


def _switch(
    ctx: ExperimentContext,
    session: Session,
    before: Mapping[str, Any] | None,
    now: Mapping[str, Any],
) -> None:
    """Set the controller parameters ``now``, and those ``before`` set back."""
    names = dict.fromkeys([*(before or ()), *now])
    values = {name: now.get(name, _base(ctx, name)) for name in names}
    # The parameters are set one by one, in order, and the integral gain is checked
    # against the active law only while the term is on: switched on after its gain and
    # bound are set, off before they go back.
    if "integral.enabled" in values:
        switch = {"integral.enabled": values.pop("integral.enabled")}
        values = {**values, **switch} if switch["integral.enabled"] else {**switch, **values}
    if values:
        session.set_parameters(values)


def _law_params(
    ctx: ExperimentContext, law: str, before: Condition | None, cond: Condition
) -> dict:
    """``cond``'s parameters of ``law`` (by the name after ``<law>.``), and those of
    ``before`` set back."""
    names = dict.fromkeys([*(before.law_params if before else ()), *cond.law_params])
    return {n: cond.law_params.get(n, _base(ctx, f"{law}.{n}")) for n in names}


def runs(
    group: Sequence[Condition], laws: Sequence[str], zetas_of: Mapping[str, Sequence[float]]
) -> Iterator[tuple[Condition | None, Condition, str, float, bool]]:
    """The runs of one session in order: (the condition before, the condition, law, ζ,
    whether it is the condition's first run)."""
    before: Condition | None = None
    for cond in group:
        first = True
        for law in laws:
            for zeta in zetas_of[cond.label]:
                yield before, cond, law, zeta, first
                first = False
        before = cond


def prepare(
    ctx: ExperimentContext,
    session: Session,
    q0: np.ndarray,
    wanted: Mapping[str, Mapping[str, Any]],
    change: tuple[Condition | None, Condition],
    law: str,
    zeta: float,
    first: bool,
) -> None:
    """Set ``law`` with the gains of ``zeta`` (and the condition's law parameters); on the
    condition's ``first`` run, then its controller parameters ``wanted`` (by label),
    those of the condition before set back. After the law: the integral term is checked
    against the active law, and a session starts on the config's, whose gains no run
    uses."""
    before, cond = change
    gains = gain_sets.comparable(ctx.model, q0, gain_sets.OMEGA, zeta)[law]
    extra = _law_params(ctx, law, before, cond)
    common.set_law(session, law, {**ctx.gains(law, gains), **extra})
    if first:
        _switch(ctx, session, wanted[before.label] if before else None, wanted[cond.label])


def run(ctx: ExperimentContext) -> ScenarioResult:
    """What it shows: every law relies on the model; when the simulated arm carries a
    payload the controller does not know about, or its joints have friction, the tracking
    error grows. The seed's design note suggests robust terms such as higher damping when
    the model is uncertain: each law is run with its baseline damping ratio and with a
    higher one. The compensated rows tell the controller the friction (exactly, or 20 %
    off) or filter its q̇, and measure how close that brings it to the exact model.
    """
    q0 = common.home(ctx.robot)
    offsets, n = via_offsets(ctx.model, q0), ctx.model.n

    def via(start: float, via_times: list[float]) -> JointTrajectory:
        return motions.via_points(ctx.joint_names, q0, q0 + offsets, via_times, start)

    result = ScenarioResult(NAME)
    laws = [law for law in LAWS if ctx.wants(law)]
    conditions = [c for c in CONDITIONS if c.fast] if ctx.fast else list(CONDITIONS)
    zetas_of = {c.label: (ZETA_BASE,) if ctx.fast else c.zetas for c in conditions}
    via_times = [0.6, 1.2, 1.8] if ctx.fast else [1.0, 2.0, 3.0]
    hold = 0.5 if ctx.fast else 1.0
    k_i = integral_gain(ctx, q0, laws, sorted({z for c in conditions for z in zetas_of[c.label]}))
    frame = ctx.model.chain_tip()
    table = Table(
        NAME,
        "Mismatch: tracking the quintic via-point trajectory with an unmodelled payload / "
        "friction, and with them compensated or the integral term on",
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
        f"friction: {common.per_joint(COULOMB, n).tolist()} Nm (Coulomb, the bridge's "
        "joint_friction). Compensation: "
        f"friction.coulomb the same (or 20 % lower / higher), ε = {EPSILON:g} rad/s, v = "
        f"the reference velocity; payload.mass / payload.com the bridge's (or the mass 20 % "
        f"lower) on {frame}; integral: k_i = {INTEGRAL_SHARE:g} × the smallest k·d·B_ii of "
        f"the laws = {[float(f'{g:.3g}') for g in k_i]} Nm/(rad·s), integral.limit = "
        f"{INTEGRAL_LIMIT:g} Nm; filter: velocity_filter.cutoff = {CUTOFF:g} Hz. "
        f"Final error: mean over the last 0.3 s of a {hold:g} s hold after the trajectory.",
    )
    rms: dict[tuple[str, str, float], float] = {}
    final: dict[tuple[str, str, float], float] = {}
    rows: dict[tuple[str, str, float], list[Any]] = {}
    total = sum(len(laws) * len(zetas_of[c.label]) for c in conditions)
    count = 0
    wanted = {c.label: controller_params(c, k_i, frame, n) for c in conditions}
    for group in sessions(conditions):
        params = ctx.base_params.with_bridge(
            initial_positions=q0.tolist(), **group[0].for_joints(n)
        )
        with ctx.session(params, NAME) as session:
            for before, cond, law, zeta, first in runs(group, laws, zetas_of):
                count += 1
                ctx.progress(NAME, law, f"run {count}/{total}: {cond.label}, ζ = {zeta:g}")
                prepare(ctx, session, q0, wanted, (before, cond), law, zeta, first)
                # Every run from the same start: the arm on the held reference q0 at
                # rest (under friction stiction would keep the last run's offset).
                session.reset_bridge()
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
                peak = float(np.max(metrics.max_abs(moving.e)))
                rows[key] = [cond.label, law, zeta, rms[key], peak, final[key], worst]
    for cond in conditions:
        for law in laws:
            for zeta in zetas_of[cond.label]:
                table.add(*rows[(cond.label, law, zeta)])
    result.tables.append(table)
    nominal = conditions[0].label
    for cond in conditions[1:]:
        for law in laws:
            key, exact = (cond.label, law, ZETA_BASE), (nominal, law, ZETA_BASE)
            growth = rms[key] / rms[exact]
            if not cond.compensated:
                result.values[f"growth/{cond.label}/{law}"] = growth
                result.check(
                    f"{cond.label}: {law} RMS error grows (ratio to the exact model)",
                    growth,
                    1.0,
                    ">=",
                )
                continue
            # the target: within 2x of the exact model's RMS and final error
            result.values[f"ratio/{cond.label}/{law}"] = growth
            result.values[f"final_ratio/{cond.label}/{law}"] = final[key] / final[exact]
            plain = (cond.label.split(",")[0], law, ZETA_BASE)
            if plain in rms and plain[0] != cond.label and plain[0] != nominal:
                result.check(
                    f"{cond.label}: {law} RMS error below the uncompensated one's",
                    rms[key] / rms[plain],
                    1.0,
                    "<=",
                )
    for cond in conditions[1:]:
        if len(zetas_of[cond.label]) > 1:
            for law in laws:
                gain = rms[(cond.label, law, ZETA_HIGH)] / rms[(cond.label, law, ZETA_BASE)]
                result.values[f"damping/{cond.label}/{law}"] = gain
    result.values["rms"] = rms
    result.values["final"] = final
    cells = [(c.label, z) for c in conditions for z in zetas_of[c.label]]
    result.figures.extend(figures(ctx.output, cells, laws, rms, final))
    uncompensated = [c for c in conditions[1:] if not c.compensated]
    for law in laws:
        worst = max(result.values[f"growth/{c.label}/{law}"] for c in uncompensated)
        result.summary.append(f"{law}: mismatch multiplies the RMS error by up to {worst:.1f}")
        for c in conditions[1:]:
            if c.compensated:
                ratio = result.values[f"ratio/{c.label}/{law}"]
                at_rest = result.values[f"final_ratio/{c.label}/{law}"]
                result.summary.append(
                    f"{law}, {c.label}: RMS error {ratio:.2f}x, final error {at_rest:.3g}x "
                    "the exact model's"
                )
    return result


#: words of the conditions' labels shortened under the bars
SHORT = {
    "compensation on": "comp.",
    "compensation 20 % low": "comp., 20 % low",
    "both compensated": "both comp.",
    "coefficients ": "",
    "exact model": "exact",
    "friction and payload": "fric. + payl.",
    "payload 0.5 kg": "payload",
    "integral on": "integral",
}


def figures(
    output: Path,
    cells: Sequence[tuple[str, float]],
    laws: Sequence[str],
    rms: Mapping[tuple[str, str, float], float],
    final: Mapping[tuple[str, str, float], float],
) -> list[Path]:
    """The RMS and the final error per (condition, ζ) cell and law, as bar charts."""

    def short(label: str, zeta: float) -> str:
        for long, brief in SHORT.items():
            label = label.replace(long, brief)
        return "\n".join([*label.split(", "), f"ζ = {zeta:g}"])

    groups = [short(label, z) for label, z in cells]
    out = []
    for values, name, title, ylabel in (
        (rms, "rms", "Tracking error with an unmodelled payload / friction, and compensated",
         "RMS ‖e‖ while moving [rad]"),
        (final, "final", "Steady-state error after the motion", "final max |e| [rad]"),
    ):  # fmt: skip
        series = {law: [values[(label, law, z)] for label, z in cells] for law in laws}
        out.append(
            plots.grouped_bars(output / f"mismatch_{name}.png", title, ylabel, groups, series)
        )
    return out
