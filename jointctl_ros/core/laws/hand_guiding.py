"""Hand guiding: gravity compensation and a light joint damping, no stiffness."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from numpy import multiply, negative, subtract

from jointctl_ros.core.gains import joint_vector
from jointctl_ros.core.laws.base import ControlLaw
from jointctl_ros.core.reference import Reference

#: the default joint damping [Nm·s/rad]: a 1 Nm push turns a joint at 2 rad/s, a model
#: error of 0.01 Nm drifts it by 0.02 rad/s; D·Δt/B_ii < 1 at 1 kHz (no velocity sign
#: flips) down to B_ii = 0.5 g·m², below the lightest wrist of the shipped robots
DEFAULT_DAMPING = 0.5
#: the preset's damping D_i = DECAY · B_ii(q0) [1/s]: a joint let go slows with a 0.2 s time
#: constant whatever its inertia, and a push of τ turns it at τ / D_i
DECAY = 5.0


class HandGuiding(ControlLaw):
    """τ = g(q) − D q̇: the arm floats where it is let go and moves under a push.

    No stiffness on q_d − q: the law follows no reference (:attr:`tracks_reference` is
    False), so the controller takes no trajectory and watches no tracking error under it.
    """

    name: ClassVar[str] = "hand_guiding"
    order: ClassVar[int] = 40
    label: ClassVar[str] = "hand guiding"
    color: ClassVar[str] = "#ff7f0e"
    parameters: ClassVar[Mapping[str, tuple[float, str]]] = {
        "damping": (
            DEFAULT_DAMPING,
            "joint damping D per joint [Nm·s/rad] (0: the arm coasts after a push), ≥ 0",
        ),
    }
    tracks_reference: ClassVar[bool] = False
    stiffness_gain: ClassVar[str | None] = None
    damping_gain: ClassVar[str] = "damping"
    preset_rule: ClassVar[str] = (
        f"D_i = {DECAY:g} s⁻¹·B_ii(q0), no stiffness (ω and ζ do not apply)"
    )

    @classmethod
    def preset(
        cls, B_q0: np.ndarray, omega: float, zeta: float, inertia: float = 1.0
    ) -> dict[str, Any]:
        """Inertia-scaled damping: with no stiffness there is no (ω, ζ) to match, and one
        value cannot suit a heavy shoulder and a light wrist alike."""
        return {"damping": (DECAY * np.diag(B_q0)).tolist()}

    def _set_gains(self, gains: Mapping[str, Any]) -> None:
        self.damping = joint_vector(
            self._param("damping"), gains["damping"], self.n, allow_zero=True
        )
        self._gain_rows = np.concatenate([np.zeros(self.n), self.damping])

    def gains(self) -> dict[str, np.ndarray]:
        return {"damping": self.damping}

    def _torque(self, q: np.ndarray, dq: np.ndarray, ref: Reference, out: np.ndarray) -> np.ndarray:
        # −D q̇ of the measured velocity, not D (q̇_d − q̇): the reference plays no part.
        y = self._y
        multiply(self.damping, dq, y)
        if self._gravity_by_driver:
            negative(y, out)
        else:
            self._gravity(q, out)
            subtract(out, y, out)
        return out
