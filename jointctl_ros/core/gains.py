"""Gain vectors: validation, (ω, ζ) helpers and inertia-scaled PD gains.

Gains are diagonal: one value per joint. A scalar is broadcast to every joint. Validated
vectors are read-only so a running law cannot be changed behind its back.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from jointctl_ros.core.exceptions import ConfigError


def joint_vector(
    parameter: str,
    value: float | Sequence[float] | npt.ArrayLike,
    n: int,
    *,
    allow_zero: bool = False,
    allow_inf: bool = False,
) -> np.ndarray:
    """Validate a per-joint gain and return it as a read-only array of shape (n,).

    Args:
        parameter: dotted name used in the error message, e.g. ``pd_gravity.kp``.
        value: a scalar (broadcast) or one value per joint.
        n: number of controlled joints.
        allow_zero: accept 0 (e.g. a damping that may be switched off).
        allow_inf: accept +inf (e.g. "no limit").

    Raises:
        ConfigError: wrong length, non-numeric, non-finite or not positive.
    """
    try:
        if value is None or isinstance(value, (str, bytes)):
            raise TypeError
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(parameter, value, "must be a number or a list of numbers") from None
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    elif arr.ndim != 1 or arr.shape[0] != n:
        raise ConfigError(
            parameter, value, f"must be a scalar or a list of {n} values (one per joint)"
        )
    for i, v in enumerate(arr):
        if math.isnan(v) or (math.isinf(v) and not (allow_inf and v > 0)):
            raise ConfigError(parameter, value, f"entry {i} is not finite")
        if v < 0 or (v == 0 and not allow_zero):
            rule = "≥ 0" if allow_zero else "> 0"
            raise ConfigError(parameter, value, f"entry {i} must be {rule}")
    arr.flags.writeable = False
    return arr


def finite_products(parameter: str, value: Any, *arrays: np.ndarray) -> None:
    """Raise ConfigError if a gain derived from ``value`` overflowed (e.g. ω² of ω = 1e200)."""
    for arr in arrays:
        if not np.all(np.isfinite(arr)):
            raise ConfigError(parameter, value, "is out of range: a gain derived from it overflows")


def kp_kd_from_frequency(
    omega: npt.ArrayLike, zeta: npt.ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """Error-dynamics gains for ë + 2ζω ė + ω² e = 0: K_P = ω², K_D = 2ζω.

    Args:
        omega: natural frequency per joint [rad/s], shape (n,).
        zeta: damping ratio per joint [-], shape (n,).
    """
    w = np.asarray(omega, dtype=float)
    z = np.asarray(zeta, dtype=float)
    with np.errstate(over="ignore"):  # overflow is reported by the caller's check
        return w * w, 2.0 * z * w


def inertia_scaled_pd_gains(
    B_q0: np.ndarray, omega: npt.ArrayLike, zeta: npt.ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """PD gains scaled by the joint inertia: kp_i = B_ii(q0) ω², kd_i = 2ζω B_ii(q0).

    A uniform k_D that suits the heavy base joints makes k_D Δt / B_ii large on the light
    wrist joints, which a 1 kHz loop cannot stabilise; scaling by B_ii gives every joint
    roughly the same (ω, ζ) around q0.

    Args:
        B_q0: mass matrix at the configuration the gains are tuned for, shape (n, n).
        omega: natural frequency per joint [rad/s].
        zeta: damping ratio per joint [-].
    """
    b = np.diag(np.asarray(B_q0, dtype=float)).copy()
    kp, kd = kp_kd_from_frequency(omega, zeta)
    return b * kp, b * kd
