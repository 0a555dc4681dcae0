"""The gains the scenarios use, chosen so the three laws are comparable."""

from __future__ import annotations

from typing import Any

import numpy as np

from jointctl_ros.core.gains import inertia_scaled_pd_gains
from jointctl_ros.core.model import RobotModel

# All three laws get the same error dynamics where the theory allows it: natural frequency ω
# and damping ratio ζ per joint. Inverse dynamics takes (ω, ζ) directly; PD + gravity gets
# inertia-scaled gains kp_i = B_ii(q0) ω², kd_i = 2ζω B_ii(q0) ("comparable stiffness", and
# the only PD gains stable at 1 kHz on the light wrist, docs/theory.md item 7); impedance
# gets K_d = M_d ω², D_d = 2ζω M_d.

OMEGA = 10.0  # [rad/s]
ZETA = 1.0  # [-]
#: the seed's example impedance: M_d = 0.5, D_d = 5, K_d = 50 -> ω = 10 rad/s, ζ = 0.5
SEED_IMPEDANCE = {"stiffness": 50.0, "damping": 5.0, "inertia": 0.5}


def comparable(
    model: RobotModel,
    q0: np.ndarray,
    omega: float = OMEGA,
    zeta: float = ZETA,
    inertia: float = 1.0,
) -> dict[str, dict[str, Any]]:
    """Gains of all three laws with the same (ω, ζ) around ``q0``."""
    kp, kd = inertia_scaled_pd_gains(model.B(q0), omega, zeta)
    return {
        "pd_gravity": {"kp": kp.tolist(), "kd": kd.tolist()},
        "inverse_dynamics": {"omega": omega, "zeta": zeta},
        "impedance": {
            "stiffness": inertia * omega * omega,
            "damping": 2.0 * zeta * omega * inertia,
            "inertia": inertia,
        },
    }


def omega_zeta(gains: dict[str, dict[str, Any]]) -> tuple[float, float]:
    """(ω, ζ) of the inverse dynamics entry (scalars expected)."""
    g = gains["inverse_dynamics"]
    return float(np.mean(g["omega"])), float(np.mean(g["zeta"]))
