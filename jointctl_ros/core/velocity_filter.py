"""The first-order low-pass on the measured q̇ (``velocity_filter.*``): parameters and filter."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy import expm1, multiply, subtract

from jointctl_ros.core.exceptions import ConfigError
from jointctl_ros.core.gains import joint_vector
from jointctl_ros.core.param_types import ParamSpec

if TYPE_CHECKING:
    from jointctl_ros.core.config import ControllerConfig
    from jointctl_ros.core.model import RobotModel

#: highest cutoff [Hz] accepted; far above any control rate (a cutoff above the Nyquist
#: frequency of the loop already passes q̇ almost unchanged)
MAX_CUTOFF = 1.0e6

#: half a nanosecond [s]: two stamp differences closer than this are the same interval
STAMP_RESOLUTION = 0.5e-9

PARAMETERS: dict[str, ParamSpec] = {
    "velocity_filter.cutoff": ParamSpec(
        0.0,
        "float_or_list",
        "Cutoff f_c [Hz] of the first-order low-pass on the measured q̇, used by the "
        "errors' ė, the law (D term, C(q, q̇)q̇), friction and the fault damping; scalar or "
        "one per joint, finite, in [0, 1e6]; 0: that joint unfiltered (all 0: off, q̇ as "
        "measured). Pole exp(−2π f_c Δt) at each state's stamp difference Δt; reset when "
        "the state stream restarts.",
        True,
    ),
}


def cutoffs(values: Mapping[str, Any], n: int) -> np.ndarray:
    """The validated ``velocity_filter.cutoff`` [Hz], shape (n,), read-only; ConfigError
    naming the parameter, the value and the rule if it is bad."""
    name = "velocity_filter.cutoff"
    value = values[name]
    cutoff = joint_vector(name, value, n, allow_zero=True)
    if np.any(cutoff > MAX_CUTOFF):
        i = int(np.flatnonzero(cutoff > MAX_CUTOFF)[0])
        raise ConfigError(name, value, f"entry {i} must be <= {MAX_CUTOFF:g} Hz")
    return cutoff


class VelocityFilter:
    """y_k = y_{k−1} + α_k (q̇_k − y_{k−1}), α_k = 1 − exp(−2π f_c Δt_k), in place on q̇.

    The pole is the continuous filter's exp(−ω_c Δt) exactly, for each cycle's measured
    Δt (stamp difference): a late or lost state is filtered with the interval it really
    had, and a gap many time constants long forgets the old value by itself. A joint with
    f_c = 0 has α = 1 (unfiltered). The DC gain is 1; the newest sample enters without
    an extra sample of delay.
    """

    def __init__(self, cutoff: np.ndarray) -> None:
        self.n = n = cutoff.shape[0]
        # −ω_c; a joint with f_c = 0 gets −inf, so α = −expm1(−inf) = 1 for any Δt > 0.
        with np.errstate(divide="ignore"):
            self._minus_omega = np.where(cutoff > 0, -2.0 * math.pi * cutoff, -math.inf)
        self.cutoff = cutoff
        self.value = np.zeros(n)  # the filtered q̇ [rad/s] of the last cycle
        self._alpha = np.zeros(n)
        self._step = np.zeros(n)
        self._dt = -1.0  # the Δt [s] that _alpha is for (none yet)
        self._fresh = True

    def reset(self) -> None:
        """The next sample starts the filter (it is taken as it is)."""
        self._fresh = True

    def continue_from(self, other: VelocityFilter | None) -> None:
        """Start from ``other``'s filtered value (a runtime change of the cutoff): the
        output does not jump when only the cutoff changes."""
        if other is not None and not other._fresh:
            self.value[:] = other.value
            self._fresh = False

    def apply(self, dq: np.ndarray, dt: float) -> np.ndarray:
        """Filter ``dq`` in place and return it; ``dt`` [s] since the previous sample, 0
        (the controller's value for the first state after a restart) restarts the filter."""
        value = self.value
        if dt <= 0.0 or self._fresh:
            value[:] = dq
            self._fresh = False
            return dq
        alpha = self._alpha
        # Stamps are whole nanoseconds: a Δt within half of one of the last is the same
        # interval up to the rounding of float seconds, and keeps its α (two calls fewer).
        if abs(dt - self._dt) > STAMP_RESOLUTION:
            multiply(self._minus_omega, dt, out=alpha)
            expm1(alpha, out=alpha)  # −α
            self._dt = dt
        subtract(value, dq, out=self._step)  # −(q̇ − y)
        multiply(alpha, self._step, out=self._step)  # α (q̇ − y)
        value += self._step
        dq[:] = value
        return dq


def build(config: ControllerConfig, model: RobotModel) -> VelocityFilter | None:
    """The filter ``config`` asks for, or None when every cutoff is 0 (off: not called)."""
    del model  # the filter needs no model; the signature is every term's
    cutoff = config.velocity_filter_cutoff
    return VelocityFilter(cutoff) if np.any(cutoff > 0) else None


def phase_lag(cutoff: float, frequency: float, dt: float) -> float:
    """Phase lag [rad] of :class:`VelocityFilter` at ``frequency`` [Hz] sampled every ``dt``
    [s]: arg of (1 − a) / (1 − a e^{−jωΔt}) with a = exp(−2π f_c Δt), negated."""
    a = math.exp(-2.0 * math.pi * cutoff * dt)
    w = 2.0 * math.pi * frequency * dt
    return math.atan2(a * math.sin(w), 1.0 - a * math.cos(w))
