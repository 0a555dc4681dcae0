"""Closed-form response of ë + 2ζω ė + ω² e = 0, the error dynamics inverse dynamics
control imposes on every joint. Used to check measured responses against the theory."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt


def msd_response(e0: float, de0: float, omega: float, zeta: float, t: npt.ArrayLike) -> np.ndarray:
    """e(t) for initial error e0 and rate de0, natural frequency ω [rad/s], ratio ζ.

    Handles under-, critically and over-damped cases; shape of ``t``.
    """
    if not (omega > 0 and zeta >= 0):
        raise ValueError(f"need omega > 0 and zeta >= 0, got omega={omega}, zeta={zeta}")
    t = np.asarray(t, dtype=float)
    if math.isclose(zeta, 1.0, rel_tol=0.0, abs_tol=1e-9):
        return (e0 + (de0 + omega * e0) * t) * np.exp(-omega * t)
    if zeta < 1.0:
        wd = omega * math.sqrt(1.0 - zeta * zeta)
        a = zeta * omega
        return np.exp(-a * t) * (e0 * np.cos(wd * t) + (de0 + a * e0) / wd * np.sin(wd * t))
    s = omega * math.sqrt(zeta * zeta - 1.0)
    r1 = -zeta * omega + s
    r2 = -zeta * omega - s
    c1 = (de0 - r2 * e0) / (r1 - r2)
    c2 = e0 - c1
    return c1 * np.exp(r1 * t) + c2 * np.exp(r2 * t)


def step_overshoot(zeta: float) -> float:
    """Fractional overshoot of the step response (e0 ≠ 0, de0 = 0 overshoots through 0
    by the same fraction): exp(−πζ/√(1−ζ²)) for ζ < 1, else 0."""
    if zeta >= 1.0:
        return 0.0
    return math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta * zeta))
