"""Joint friction compensation τ_f = f_c·tanh(v/ε) + f_v·v (``friction.*``): parameters, term."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy import add, multiply, tanh

from jointctl_ros.core.exceptions import ConfigError
from jointctl_ros.core.gains import joint_vector
from jointctl_ros.core.param_types import ParamSpec

if TYPE_CHECKING:
    from jointctl_ros.core.config import ControllerConfig
    from jointctl_ros.core.model import RobotModel

#: where v comes from: the reference q̇_d, the measured (filtered) q̇, or a blend of both
VELOCITY_SOURCES = ("reference", "measured", "blend")

PARAMETERS: dict[str, ParamSpec] = {
    "friction.enabled": ParamSpec(
        False,
        "bool",
        "Add the friction compensation τ_f = f_c·tanh(v/ε) + f_v·v to the law's torque "
        "(before the torque limits and the rate limit; not while a fault holds).",
        True,
    ),
    "friction.coulomb": ParamSpec(
        0.0,
        "float_or_list",
        "Coulomb friction f_c [Nm] per joint, scalar or one per joint, finite, ≥ 0.",
        True,
    ),
    "friction.viscous": ParamSpec(
        0.0,
        "float_or_list",
        "Viscous friction f_v [Nm·s/rad] per joint, scalar or one per joint, finite, ≥ 0.",
        True,
    ),
    "friction.epsilon": ParamSpec(
        0.01,
        "float_or_list",
        "Smoothing velocity ε [rad/s] of the Coulomb term's tanh(v/ε), scalar or one per "
        "joint, finite, > 0.",
        True,
    ),
    "friction.velocity_source": ParamSpec(
        "reference",
        "str",
        "v of τ_f: reference (q̇_d), measured (the filtered q̇) or blend "
        "((1 − w)·q̇_d + w·q̇ with w = friction.blend_weight).",
        True,
    ),
    "friction.blend_weight": ParamSpec(
        0.5,
        "float",
        "Weight w of the measured q̇ in the blend source, in [0, 1].",
        True,
    ),
}


@dataclass(frozen=True)
class FrictionSettings:
    """The validated ``friction.*`` parameters; arrays of shape (n,), read-only."""

    enabled: bool
    coulomb: np.ndarray  # f_c [Nm]
    viscous: np.ndarray  # f_v [Nm·s/rad]
    epsilon: np.ndarray  # ε [rad/s]
    velocity_source: str
    blend_weight: float  # w, of the measured q̇


def settings(values: Mapping[str, Any], n: int) -> FrictionSettings:
    """Validate the ``friction.*`` values for ``n`` joints; ConfigError naming the
    parameter, the value and the rule."""
    source = values["friction.velocity_source"]
    if source not in VELOCITY_SOURCES:
        raise ConfigError(
            "friction.velocity_source", source, f"must be one of {', '.join(VELOCITY_SOURCES)}"
        )
    weight = values["friction.blend_weight"]
    if not (math.isfinite(weight) and 0.0 <= weight <= 1.0):
        raise ConfigError("friction.blend_weight", weight, "must be in [0, 1]")
    return FrictionSettings(
        enabled=bool(values["friction.enabled"]),
        coulomb=joint_vector("friction.coulomb", values["friction.coulomb"], n, allow_zero=True),
        viscous=joint_vector("friction.viscous", values["friction.viscous"], n, allow_zero=True),
        epsilon=joint_vector("friction.epsilon", values["friction.epsilon"], n),
        velocity_source=source,
        blend_weight=float(weight),
    )


class FrictionCompensation:
    """Adds τ_f = f_c·tanh(v/ε) + f_v·v [Nm] to a torque, in place, allocation-free."""

    def __init__(self, s: FrictionSettings) -> None:
        self.settings = s
        n = s.coulomb.shape[0]
        self._fc, self._fv = np.array(s.coulomb), np.array(s.viscous)
        self._inv_eps = 1.0 / s.epsilon
        self._viscous = bool(np.any(s.viscous))  # f_v = 0: two calls fewer per cycle
        self._source = s.velocity_source
        self._w = s.blend_weight
        self._v = np.zeros(n)
        self._t = np.zeros(n)
        self.torque = np.zeros(n)  # τ_f of the last cycle [Nm]

    def velocity(self, dq: np.ndarray, dq_ref: np.ndarray) -> np.ndarray:
        """v [rad/s] from the measured (filtered) ``dq`` and the reference ``dq_ref``."""
        if self._source == "reference":
            return dq_ref
        if self._source == "measured":
            return dq
        v = self._v
        multiply(dq_ref, 1.0 - self._w, out=v)
        multiply(dq, self._w, out=self._t)
        add(v, self._t, out=v)
        return v

    def add_into(self, tau: np.ndarray, dq: np.ndarray, dq_ref: np.ndarray) -> np.ndarray:
        """τ += τ_f(v); returns ``tau``."""
        v = self.velocity(dq, dq_ref)
        f, t = self.torque, self._t
        multiply(v, self._inv_eps, out=f)
        tanh(f, out=f)
        multiply(f, self._fc, out=f)
        if self._viscous:
            multiply(v, self._fv, out=t)
            add(f, t, out=f)
        add(tau, f, out=tau)
        return tau


def build(config: ControllerConfig, model: RobotModel) -> FrictionCompensation | None:
    """The term ``config`` asks for, or None when it is off (then not called at all)."""
    del model  # friction needs no model; the signature is every term's
    s = config.friction
    return FrictionCompensation(s) if s.enabled else None
