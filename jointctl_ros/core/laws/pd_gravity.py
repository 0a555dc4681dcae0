"""PD control with gravity compensation, eq. (54) of the seed (docs/theory.md item 4)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from numpy import add

from jointctl_ros.core.gains import inertia_scaled_pd_gains, joint_vector
from jointctl_ros.core.laws.base import ControlLaw
from jointctl_ros.core.model import RobotModel
from jointctl_ros.core.reference import Reference


class PDGravity(ControlLaw):
    name: ClassVar[str] = "pd_gravity"
    order: ClassVar[int] = 10
    label: ClassVar[str] = "PD + gravity"
    color: ClassVar[str] = "#d62728"
    parameters: ClassVar[Mapping[str, tuple[float, str]]] = {
        "kp": (100.0, "proportional gain K_P per joint [Nm/rad], > 0"),
        "kd": (10.0, "derivative gain K_D per joint [Nm·s/rad], > 0"),
    }
    stiffness_gain: ClassVar[str] = "kp"
    damping_gain: ClassVar[str] = "kd"
    preset_rule: ClassVar[str] = "kp_i = B_ii(q0)ω², kd_i = 2ζωB_ii(q0) (inertia-scaled)"

    @classmethod
    def preset(
        cls, B_q0: np.ndarray, omega: float, zeta: float, inertia: float = 1.0
    ) -> dict[str, Any]:
        """Inertia-scaled gains: the only PD gains stable at 1 kHz on a light wrist
        (docs/theory.md item 7); ``inertia`` is not used."""
        kp, kd = inertia_scaled_pd_gains(B_q0, omega, zeta)
        return {"kp": kp.tolist(), "kd": kd.tolist()}

    def _set_gains(self, gains: Mapping[str, Any]) -> None:
        self.kp = joint_vector(self._param("kp"), gains["kp"], self.n)
        self.kd = joint_vector(self._param("kd"), gains["kd"], self.n)
        self._gain_rows = np.concatenate([self.kp, self.kd])

    def gains(self) -> dict[str, np.ndarray]:
        return {"kp": self.kp, "kd": self.kd}

    def _torque(self, q: np.ndarray, dq: np.ndarray, ref: Reference, out: np.ndarray) -> np.ndarray:
        e, de = self._e, self._de  # K_P e, K_D ė
        if self._gravity_by_driver:
            add(e, de, out)
        else:
            self._gravity(q, out)
            add(out, e, out)
            add(out, de, out)
        return out

    def lyapunov(self, q: np.ndarray, dq: np.ndarray, q_d: np.ndarray) -> float:
        """V = ½ q̇ᵀ B(q) q̇ + ½ eᵀ K_P e [J], e = q_d − q (the seed's Lyapunov function)."""
        return lyapunov(self.model, q, dq, q_d, self.kp)


def lyapunov(
    model: RobotModel, q: np.ndarray, dq: np.ndarray, q_d: np.ndarray, kp: np.ndarray
) -> float:
    """V = ½ q̇ᵀ B(q) q̇ + ½ eᵀ K_P e [J] with diagonal K_P = diag(kp)."""
    e = np.asarray(q_d, dtype=float) - np.asarray(q, dtype=float)
    return model.kinetic_energy(q, dq) + 0.5 * float(e @ (kp * e))
