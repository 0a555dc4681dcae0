"""Joint impedance control with the reference's feedforward (docs/theory.md items 2, 3)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from jointctl_ros.core.gains import finite_products, joint_vector
from jointctl_ros.core.laws.base import AccelerationLaw
from jointctl_ros.core.model import RobotModel


class Impedance(AccelerationLaw):
    name: ClassVar[str] = "impedance"
    order: ClassVar[int] = 30
    label: ClassVar[str] = "impedance"
    color: ClassVar[str] = "#2ca02c"
    parameters: ClassVar[Mapping[str, tuple[float, str]]] = {
        "stiffness": (50.0, "desired joint stiffness K_d per joint [Nm/rad], > 0"),
        "damping": (5.0, "desired joint damping D_d per joint [Nm·s/rad], > 0"),
        "inertia": (0.5, "desired joint inertia M_d per joint [kg m²], > 0"),
    }
    stiffness_gain: ClassVar[str] = "stiffness"
    damping_gain: ClassVar[str] = "damping"
    preset_rule: ClassVar[str] = "K_d = M_dω², D_d = 2ζωM_d with M_d = {inertia:g} kg m²"

    @classmethod
    def preset(
        cls, B_q0: np.ndarray, omega: float, zeta: float, inertia: float = 1.0
    ) -> dict[str, Any]:
        """K_d = M_d ω², D_d = 2ζω M_d with M_d = ``inertia``; ``B_q0`` is not used."""
        return {
            "stiffness": inertia * omega * omega,
            "damping": 2.0 * zeta * omega * inertia,
            "inertia": inertia,
        }

    def _set_gains(self, gains: Mapping[str, Any]) -> None:
        self.stiffness = joint_vector(self._param("stiffness"), gains["stiffness"], self.n)
        self.damping = joint_vector(self._param("damping"), gains["damping"], self.n)
        self.inertia = joint_vector(self._param("inertia"), gains["inertia"], self.n)
        # Diagonal M_d: M_d⁻¹ K_d and M_d⁻¹ D_d are elementwise, precomputed once.
        with np.errstate(over="ignore"):
            self._k_over_m = self.stiffness / self.inertia
            self._d_over_m = self.damping / self.inertia
        finite_products(self._param("inertia"), gains["inertia"], self._k_over_m, self._d_over_m)
        self._gain_rows = np.concatenate([self._k_over_m, self._d_over_m])

    def gains(self) -> dict[str, np.ndarray]:
        return {"stiffness": self.stiffness, "damping": self.damping, "inertia": self.inertia}


def static_deflection(
    model: RobotModel,
    q: npt.ArrayLike,
    tau_ext: npt.ArrayLike,
    stiffness: npt.ArrayLike,
    inertia: npt.ArrayLike,
) -> np.ndarray:
    """Predicted steady-state q − q_d [rad] under an external joint torque τ_ext [Nm].

    K_d⁻¹ M_d B(q)⁻¹ τ_ext, diagonal K_d and M_d, shape (n,).
    """
    b_inv_tau = np.linalg.solve(model.B(q), np.asarray(tau_ext, dtype=float))
    return np.asarray(inertia, dtype=float) * b_inv_tau / np.asarray(stiffness, dtype=float)
