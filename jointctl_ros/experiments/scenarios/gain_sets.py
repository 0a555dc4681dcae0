"""The gains the scenarios use, chosen so the laws that track a reference compare."""

from __future__ import annotations

from typing import Any

import numpy as np

from jointctl_ros.core.laws import LAWS, make_law, tracking_laws
from jointctl_ros.core.model import RobotModel
from jointctl_ros.experiments.context import ExperimentContext

# All three laws get the same error dynamics where the theory allows it: natural frequency ω
# and damping ratio ζ per joint. Inverse dynamics takes (ω, ζ) directly; PD + gravity gets
# inertia-scaled gains kp_i = B_ii(q0) ω², kd_i = 2ζω B_ii(q0) ("comparable stiffness", and
# the only PD gains stable at 1 kHz on the light wrist, docs/theory.md item 7); impedance
# gets K_d = M_d ω², D_d = 2ζω M_d.

OMEGA = 10.0  # [rad/s]
ZETA = 1.0  # [-]
INERTIA = 1.0  # [kg m²] the desired inertia of a law that takes one (impedance's M_d)
#: the seed's example impedance: M_d = 0.5, D_d = 5, K_d = 50 -> ω = 10 rad/s, ζ = 0.5
SEED_IMPEDANCE = {"stiffness": 50.0, "damping": 5.0, "inertia": 0.5}


def comparable(
    model: RobotModel,
    q0: np.ndarray,
    omega: float = OMEGA,
    zeta: float = ZETA,
    inertia: float = INERTIA,
) -> dict[str, dict[str, Any]]:
    """Gains of every registered law that tracks a reference, with the same (ω, ζ)
    around ``q0``: each law's preset. A law without stiffness has no (ω, ζ) to match."""
    B_q0 = model.B(q0)
    return {name: LAWS[name].preset(B_q0, omega, zeta, inertia) for name in tracking_laws()}


def omega_zeta(
    model: RobotModel, q0: np.ndarray, law: str, gains: dict[str, Any]
) -> tuple[float, float]:
    """(ω, ζ) that ``gains`` give the error of ``law`` around ``q0``, from the law's own
    error rates k = ω², d = 2ζω (means over the joints)."""
    k, d = make_law(law, model, gains).error_rates(np.diag(model.B(q0)))
    omega = np.sqrt(k)
    return float(np.mean(omega)), float(np.mean(d / (2.0 * omega)))


def following(
    ctx: ExperimentContext, q0: np.ndarray
) -> tuple[dict[str, dict[str, Any]], float, float]:
    """Comparable gains with the user's ``--set`` overrides; the laws whose gains were
    not set follow the (ω, ζ) of the first law, in ``LAWS`` order, whose gains were.
    Returns (gains by law, ω, ζ)."""
    gains = {law: ctx.gains(law, g) for law, g in comparable(ctx.model, q0).items()}
    chosen = [law for law in tracking_laws() if any(k.startswith(f"{law}.") for k in ctx.overrides)]
    if not chosen:
        return gains, OMEGA, ZETA
    omega, zeta = omega_zeta(ctx.model, q0, chosen[0], gains[chosen[0]])
    for law, g in comparable(ctx.model, q0, omega, zeta).items():
        if law not in chosen:
            gains[law] = g
    return gains, omega, zeta


def note(omega: float, zeta: float | None, inertia: float = INERTIA) -> str:
    """How :func:`comparable` chose every law's gains, for a table's note (``zeta``
    None: "as listed")."""
    z = "as listed" if zeta is None else f"= {zeta:g}"
    rules = "; ".join(
        f"{LAWS[law].label}: {LAWS[law].preset_rule.format(inertia=inertia)}"
        for law in tracking_laws()
    )
    return f"Gains of comparable stiffness, ω = {omega:g} rad/s, ζ {z}: {rules}."
