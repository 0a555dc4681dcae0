"""Soft joint limits: a repulsive torque inside a margin before each URDF position limit."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy import add, divide, maximum, minimum, multiply, negative, subtract

from jointctl_ros.core.exceptions import ConfigError
from jointctl_ros.core.gains import discrete_stability_problem, joint_vector
from jointctl_ros.core.laws.base import ControlLaw
from jointctl_ros.core.model import RobotModel
from jointctl_ros.core.param_types import ParamSpec

if TYPE_CHECKING:
    from jointctl_ros.core.config import ControllerConfig

PARAMETERS: dict[str, ParamSpec] = {
    "soft_limits.enabled": ParamSpec(
        False,
        "bool",
        "Soft joint limits on: inside soft_limits.margin before each URDF position limit a "
        "torque pushes the joint back, growing to soft_limits.max_torque (docs/controller.md).",
        True,
    ),
    "soft_limits.margin": ParamSpec(
        0.1,
        "float_or_list",
        "Width [rad or m] of the band before each position limit where the soft limit acts, "
        "finite, > 0; when on, 2·margin < the joint's range.",
        True,
    ),
    "soft_limits.max_torque": ParamSpec(
        10.0,
        "float_or_list",
        "Repulsive torque [Nm] reached at the position limit, finite, > 0; with the damping it "
        "must keep every joint stable at control_period (docs/controller.md).",
        True,
    ),
    "soft_limits.damping": ParamSpec(
        0.5,
        "float_or_list",
        "Damping [Nm·s/rad] on q̇_d − q̇ inside the margin, weighted like the torque, finite, ≥ 0.",
        True,
    ),
}


_largest = np.maximum.reduce

#: where a side without a finite position limit is put [rad or m]
FAR = 1e300


@dataclass(frozen=True)
class SoftLimitSettings:
    """Validated soft-limit parameters, per joint, shape (n,), read-only."""

    margin: np.ndarray  # [rad or m]
    max_torque: np.ndarray  # [Nm]
    damping: np.ndarray  # [Nm·s/rad]


def settings(
    values: Mapping[str, Any],
    model: RobotModel,
    law: ControlLaw,
    floor: np.ndarray,
    dt: float,
) -> SoftLimitSettings | None:
    """The soft limits of the parameter ``values`` (None when off); ConfigError naming the
    parameter, the joint and the rule when a value is bad (on or off) or, when on, the
    stiffness the term adds to the active ``law`` breaks the discrete stability rule at
    ``dt`` (smallest B_ii ``floor``)."""
    n = model.n
    margin = joint_vector("soft_limits.margin", values["soft_limits.margin"], n)
    peak = joint_vector("soft_limits.max_torque", values["soft_limits.max_torque"], n)
    damping = joint_vector("soft_limits.damping", values["soft_limits.damping"], n, allow_zero=True)
    if not values["soft_limits.enabled"]:
        # Each value's own rule is checked all the same (a bad value is refused before it is
        # switched on); the margin's fit to a joint's range only matters once it acts, and
        # the default margin is wider than a gripper finger's whole stroke.
        return None
    span = np.asarray(model.position_upper) - np.asarray(model.position_lower)
    for i, joint in enumerate(model.joint_names):
        if np.isfinite(span[i]) and not 2.0 * margin[i] < span[i]:
            raise ConfigError(
                "soft_limits.margin",
                values["soft_limits.margin"],
                f"entry {i} ({joint}) is {margin[i]:g}: 2·margin must be below the joint's "
                f"range {span[i]:.4g}",
            )
    # The term is a spring of at most stiffness 4·max_torque/margin (the quadratic ramp's
    # slope at full depth over its narrowest width, margin/2) and a damper, on top of the
    # law: the sum must pass the rule the law's gains pass. On a torque law every rate
    # scales with 1/B_ii, on an acceleration law only the term's: both are worst at the
    # smallest B_ii.
    stiffness, rate = law.error_rates(floor)
    problem = discrete_stability_problem(
        stiffness + 4.0 * peak / margin / floor, rate + damping / floor, dt
    )
    if problem is not None:
        joint = model.joint_names[problem.joint]
        raise ConfigError(
            "soft_limits.max_torque",
            values["soft_limits.max_torque"],
            f"with soft_limits.margin and soft_limits.damping makes joint {joint!r} "
            f"unstable under {law.name} at control_period {dt:g} s ({problem.text}, the "
            f"term's stiffness 4·max_torque/margin and damping on B_ii ≥ "
            f"{floor[problem.joint]:.4g}): lower max_torque, widen the margin or change "
            "the damping",
        )
    return SoftLimitSettings(margin, peak, damping)


class SoftLimits:
    """τ_s = τ_max·(s_lo − s_hi) + d·(s_lo + s_hi)·(q̇_d − q̇), added to a torque.

    s = min(p, 1)² with the penetration depth p = (q − a) / w beyond a = max(edge, q_d),
    the upper edge (upper − margin) or the reference where the reference itself is inside
    the margin, over w = max(upper − a, margin/2); mirrored at the lower limit. Zero with
    zero slope at a, τ_max at the limit (or margin/2 beyond a, if that is further): the
    term never pushes against a position the reference asks for, only against the motion
    beyond it, and still reaches full strength at the limit.
    """

    def __init__(self, settings: SoftLimitSettings, model: RobotModel) -> None:
        n = self.n = model.n
        margin = settings.margin
        upper = np.asarray(model.position_upper, dtype=float)
        lower = np.asarray(model.position_lower, dtype=float)
        # Both sides as one flat array [upper side; lower side mirrored], so one ufunc
        # serves both: the lower side works on −q against −(lower + margin). A side
        # without a finite limit sits far away (its depth stays 0, never NaN).
        limit = np.concatenate([upper, -lower])
        limit[~np.isfinite(limit)] = FAR
        self._limit = limit
        self._edge = limit - np.concatenate([margin, margin])
        self._narrowest = 0.5 * np.concatenate([margin, margin])
        self._width = np.zeros(2 * n)
        self._peak = settings.max_torque
        self._damping = settings.damping
        self._depth = np.zeros(2 * n)
        self._from = np.zeros(2 * n)
        self._push = np.zeros(n)
        self._weight = np.zeros(n)

    def add(self, q: np.ndarray, q_d: np.ndarray, de: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """tau += τ_s for measured q, reference q_d and ė = q̇_d − q̇ (all shape (n,))."""
        n = self.n
        depth, start = self._depth, self._from
        depth[:n] = q
        negative(q, depth[n:])
        start[:n] = q_d
        negative(q_d, start[n:])
        maximum(start, self._edge, out=start)
        subtract(depth, start, depth)
        if _largest(depth) <= 0.0:
            return tau  # no joint in its margin beyond the reference: the common case
        width = self._width
        maximum(subtract(self._limit, start, width), self._narrowest, out=width)
        divide(depth, width, depth)
        minimum(maximum(depth, 0.0, out=depth), 1.0, out=depth)
        multiply(depth, depth, depth)
        upper, lower = depth[:n], depth[n:]
        push, weight = self._push, self._weight
        subtract(lower, upper, push)
        multiply(push, self._peak, push)
        add(lower, upper, weight)
        multiply(weight, self._damping, weight)
        multiply(weight, de, weight)
        add(tau, push, tau)
        add(tau, weight, tau)
        return tau


def build(config: ControllerConfig, model: RobotModel) -> SoftLimits | None:
    """The term of ``config`` for ``model``; None when off."""
    chosen = config.soft_limits
    return None if chosen is None else SoftLimits(chosen, model)
