"""Gain vectors: validation, (ω, ζ) helpers and inertia-scaled PD gains."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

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

    Gains are diagonal: one value per joint. A scalar is broadcast to every joint. Validated
    vectors are read-only so a running law cannot be changed behind its back.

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


def search_ranges(lower: npt.ArrayLike, upper: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """The joint ranges an inertia search covers: the limits, or [−π, π] where a limit is
    not finite or the range is wider than a turn (a revolute joint's B is 2π-periodic)."""
    lo, hi = np.array(lower, dtype=float), np.array(upper, dtype=float)
    wide = ~(np.isfinite(lo) & np.isfinite(hi)) | (hi - lo > 2.0 * math.pi)
    lo[wide], hi[wide] = -math.pi, math.pi
    return lo, hi


#: what :func:`inertia_floor` returns of the smallest B_ii it found: a search lands within a
#: fraction of a percent above the true minimum (test/unit/test_runtime_limits.py)
INERTIA_MARGIN = 0.95


def inertia_floor(
    B: Callable[[np.ndarray], np.ndarray],
    lower: npt.ArrayLike,
    upper: npt.ArrayLike,
    samples: int = 128,
    sweeps: int = 2,
    grid: int = 13,
    seed: int = 0,
) -> np.ndarray:
    """The smallest diagonal entry B_ii(q) found over the joint ranges, per joint, (n,).

    B_ii depends on the configuration of the joints beyond joint i and is smallest when
    that part of the arm is folded onto the joint's axis. The search: ``samples`` seeded
    random configurations inside :func:`search_ranges`, then, per joint i, ``sweeps``
    coordinate sweeps from the sample where B_ii was smallest, each joint in turn set to
    the best of ``grid`` values across its range. Deterministic; about 1 300 evaluations of
    B for 7 joints (≈ 30 ms). A search finds a value at or a little above the true minimum,
    so the result is :data:`INERTIA_MARGIN` times what it found;
    test/unit/test_runtime_limits.py checks it against a far denser random search.

    Args:
        B: q -> mass matrix B(q), shape (n, n) [kg m² (revolute), kg (prismatic)].
        lower, upper: joint limits [rad or m], shape (n,).
    """
    lo, hi = search_ranges(lower, upper)
    n = lo.shape[0]
    rng = np.random.default_rng(seed)
    configs = rng.uniform(lo, hi, (samples, n))
    diagonals = np.array([np.diag(B(q)) for q in configs])
    floor = diagonals.min(axis=0)
    for i in range(n):
        q = configs[int(np.argmin(diagonals[:, i]))].copy()
        for _ in range(sweeps):
            for k in range(n):
                best_x, best = q[k], floor[i]
                for x in np.linspace(lo[k], hi[k], grid):
                    q[k] = x
                    value = B(q)[i, i]
                    if value < best:
                        best_x, best = x, value
                q[k] = best_x
                floor[i] = best
    floor *= INERTIA_MARGIN
    floor.flags.writeable = False
    return floor


#: (stiffness rate · Δt², damping rate · Δt) of a decoupled, discretely controlled joint
#: is stable when  damping·Δt + stiffness·Δt²/2 < STABILITY_LIMIT  (docs/theory.md item 7)
STABILITY_LIMIT = 2.0


class StabilityProblem(NamedTuple):
    """Why one joint's sampled error dynamics is unstable (see
    :func:`discrete_stability_problem`)."""

    joint: int  # index of the joint
    text: str  # the violated inequality with its numbers
    #: the damping rate's bound over its value: the law's damping-like gain (linear in the
    #: damping rate) must be below (upper) or above (not upper) gain × factor; a factor
    #: <= 0 with upper: the stiffness alone breaks the bound, no damping helps
    factor: float
    upper: bool


def discrete_stability_problem(
    stiffness_rate: np.ndarray, damping_rate: np.ndarray, dt: float
) -> StabilityProblem | None:
    """The first joint whose error dynamics ë + d·ė + k·e = 0 is unstable when sampled every
    ``dt`` [s]; None when every joint is stable.

    ``stiffness_rate`` k [1/s²] and ``damping_rate`` d [1/s] per joint, shape (n,): the
    law's gains in joint-acceleration units (K_P/B_ii and K_D/B_ii for a torque law). With
    a = k·Δt² and b = d·Δt, one step of the arm integrated semi-implicitly (as PyBullet
    does) has the characteristic polynomial z² − (2 − a − b) z + (1 − b), stable exactly
    when 0 < b and a + 2b < 4; a real arm under a zero-order-hold torque has
    z² − (2 − a/2 − b) z + (1 − b + a/2), stable exactly when a/2 < b < 2. Both hold when
    a/2 < b < 2 − a/2. Without stiffness (a = 0) b = 0 passes too: the free joint, whose
    double root z = 1 keeps the velocity it has.
    """
    a = stiffness_rate * dt * dt
    b = damping_rate * dt
    for i in range(a.shape[0]):
        upper = STABILITY_LIMIT - 0.5 * a[i]
        if not b[i] < upper:
            text = f"d·Δt + k·Δt²/2 = {b[i] + 0.5 * a[i]:.4g} must be < {STABILITY_LIMIT:g}"
            return StabilityProblem(i, text, float(upper / b[i]), True)
        # Without stiffness (a = 0) nothing restores the error, and b = 0 is the free
        # joint: it keeps its velocity, which is what a law with no stiffness asks for.
        if a[i] > 0.0 and not b[i] > 0.5 * a[i]:
            text = f"d·Δt = {b[i]:.4g} must be > k·Δt²/2 = {0.5 * a[i]:.4g} (too little damping)"
            return StabilityProblem(i, text, float(0.5 * a[i] / b[i]), False)
    return None
