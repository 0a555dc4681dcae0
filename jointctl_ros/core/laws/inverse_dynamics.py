"""Inverse dynamics (computed-torque) control, the seed's eqs. (59)-(60); docs/theory.md item 1."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from jointctl_ros.core.gains import finite_products, joint_vector, kp_kd_from_frequency
from jointctl_ros.core.laws.base import AccelerationLaw


class InverseDynamics(AccelerationLaw):
    name: ClassVar[str] = "inverse_dynamics"
    order: ClassVar[int] = 20
    label: ClassVar[str] = "inverse dynamics"
    color: ClassVar[str] = "#1f77b4"
    parameters: ClassVar[Mapping[str, tuple[float, str]]] = {
        "omega": (20.0, "natural frequency ω of each joint's error dynamics [rad/s], > 0"),
        "zeta": (1.0, "damping ratio ζ of each joint's error dynamics [-], > 0"),
    }
    stiffness_gain: ClassVar[str] = "omega"
    damping_gain: ClassVar[str] = "zeta"
    preset_rule: ClassVar[str] = "omega = ω, zeta = ζ"

    @classmethod
    def preset(
        cls, B_q0: np.ndarray, omega: float, zeta: float, inertia: float = 1.0
    ) -> dict[str, Any]:
        """(ω, ζ) as given: B(q) cancels, so neither ``B_q0`` nor ``inertia`` is used."""
        return {"omega": omega, "zeta": zeta}

    def _set_gains(self, gains: Mapping[str, Any]) -> None:
        self.omega = joint_vector(self._param("omega"), gains["omega"], self.n)
        self.zeta = joint_vector(self._param("zeta"), gains["zeta"], self.n)
        self.kp, self.kd = kp_kd_from_frequency(self.omega, self.zeta)
        finite_products(self._param("omega"), gains["omega"], self.kp, self.kd)
        self._gain_rows = np.concatenate([self.kp, self.kd])

    def gains(self) -> dict[str, np.ndarray]:
        return {"omega": self.omega, "zeta": self.zeta}
