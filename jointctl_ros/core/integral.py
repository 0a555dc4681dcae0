"""The bounded integral term on the position error, with anti-windup, for every law."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy import add, copyto, maximum, minimum, multiply

from jointctl_ros.core.exceptions import ConfigError
from jointctl_ros.core.gains import joint_vector
from jointctl_ros.core.laws.base import ControlLaw
from jointctl_ros.core.model import RobotModel
from jointctl_ros.core.param_types import ParamSpec
from jointctl_ros.core.safety import TorqueFilter

if TYPE_CHECKING:
    from jointctl_ros.core.config import ControllerConfig

# One gain and bound for whichever law is active: the term adds a torque after the law and
# needs nothing of it, so a new law in LAWS gets it without a parameter of its own.
PARAMETERS: dict[str, ParamSpec] = {
    "integral.enabled": ParamSpec(
        False,
        "bool",
        "Integral term on: τ_I = k_i ∫(q_d − q) dt added to the active law's torque, "
        "bounded by integral.limit, frozen while the safety layer saturates, reset on a new "
        "goal, a law switch, a hold, a fault clear and a stream restart.",
        True,
    ),
    "integral.gain": ParamSpec(
        1.0,
        "float_or_list",
        "Integral gain k_i [Nm/(rad·s)], finite, ≥ 0; when on, k_i < k·d·B_ii with the "
        "active law's error rates k, d (checked at the smallest B_ii, docs/controller.md).",
        True,
    ),
    "integral.limit": ParamSpec(
        5.0,
        "float_or_list",
        "Bound [Nm] on |τ_I| of each joint, finite, > 0.",
        True,
    ),
}

#: the longest Δt [s] one step integrates (as TorqueFilter credits): a gap in the stream
#: must not add a large step of integral torque
MAX_STEP = 0.01


@dataclass(frozen=True)
class IntegralSettings:
    """Validated integral-term parameters, per joint, shape (n,), read-only."""

    gain: np.ndarray  # [Nm/(rad·s)]
    limit: np.ndarray  # [Nm]


def settings(
    values: Mapping[str, Any], model: RobotModel, law: ControlLaw, floor: np.ndarray
) -> IntegralSettings | None:
    """The integral term of the parameter ``values`` (None when off); ConfigError naming
    the parameter, the joint and the rule when a value is bad (on or off) or, when on,
    k_i breaks the Routh-Hurwitz bound of the active ``law`` on the smallest B_ii
    ``floor``."""
    n = model.n
    gain = joint_vector("integral.gain", values["integral.gain"], n, allow_zero=True)
    limit = joint_vector("integral.limit", values["integral.limit"], n)
    if not values["integral.enabled"]:
        return None  # checked all the same: a bad value is refused before it is switched on
    # Per joint the error obeys s³ + d s² + k s + k_i/B_ii = 0 (the law's error rates k, d
    # on inertia B_ii), stable exactly when d·k > k_i/B_ii (Routh-Hurwitz).
    stiffness, damping = law.error_rates(floor)
    bound = stiffness * damping * floor
    bad = np.flatnonzero(~(gain < bound))
    if bad.size:
        i = int(bad[0])
        raise ConfigError(
            "integral.gain",
            values["integral.gain"],
            f"makes the error of joint {model.joint_names[i]!r} unstable under {law.name}: "
            f"k_i must be < k·d·B_ii = {bound[i]:.4g} Nm/(rad·s) (the law's error rates on "
            f"B_ii ≥ {floor[i]:.4g}), is {gain[i]:.4g}",
        )
    return IntegralSettings(gain, limit)


class Integral:
    """τ_I = clip(τ_I + k_i·e·Δt, ±limit) per joint, each step; the step is skipped on a
    joint whose previous command the torque filter changed (conditional integration).

    :meth:`add` returns its own buffer holding tau + τ_I: the controller hands that buffer
    to the filter, which keeps it until the next :meth:`add` reads the filter's
    :attr:`~jointctl_ros.core.safety.TorqueFilter.saturated` view of it.
    """

    def __init__(self, settings: IntegralSettings, n: int) -> None:
        self._gain = settings.gain
        self._limit = settings.limit
        self._low = -settings.limit
        self.torque = np.zeros(n)  # τ_I [Nm]
        self._step = np.zeros(n)
        self._out = np.zeros(n)
        self._fresh = True  # the filter's last input was not this term's buffer

    def reset(self) -> None:
        """τ_I = 0, for a new goal, a law switch, a hold, a fault clear, a stream restart."""
        self.torque.fill(0.0)
        self._fresh = True

    def carry(self, previous: Integral | None) -> Integral:
        """Continue from ``previous``'s τ_I (clipped into this bound); returns self."""
        if previous is not None:
            minimum(
                maximum(previous.torque, self._low, out=self.torque), self._limit, out=self.torque
            )
        return self

    def add(self, tau: np.ndarray, e: np.ndarray, dt: float, filt: TorqueFilter) -> np.ndarray:
        """tau + τ_I after one step on the position error e = q_d − q [rad] over dt [s]."""
        step = self._step
        multiply(self._gain, e, step)
        multiply(step, min(dt, MAX_STEP) if dt > 0 else 0.0, step)
        if not self._fresh:
            copyto(step, 0.0, where=filt.saturated)
        self._fresh = False
        torque = self.torque
        add(torque, step, torque)
        minimum(maximum(torque, self._low, out=torque), self._limit, out=torque)
        return add(tau, torque, self._out)


def build(
    config: ControllerConfig, model: RobotModel, previous: Integral | None = None
) -> Integral | None:
    """The term of ``config`` for ``model`` (None when off), continuing ``previous``'s τ_I
    when given (a change of parameters under the same law)."""
    chosen = config.integral
    return None if chosen is None else Integral(chosen, model.n).carry(previous)
