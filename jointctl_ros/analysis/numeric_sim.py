"""Integrate the rigid-body model in closed loop with a law (no physics engine)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from jointctl_ros.core.laws.base import ControlLaw
from jointctl_ros.core.model import RobotModel
from jointctl_ros.core.reference import Reference

ReferenceFn = Callable[[float], Reference]


@dataclass(frozen=True)
class Trace:
    """Sampled closed-loop motion; arrays of shape (steps + 1, n) except ``t``."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    q_d: np.ndarray


def simulate(
    model: RobotModel,
    law: ControlLaw,
    reference: ReferenceFn,
    q0: np.ndarray,
    dq0: np.ndarray | None = None,
    t_end: float = 1.0,
    dt: float = 1e-3,
    tau_ext: Callable[[float, np.ndarray], np.ndarray] | None = None,
) -> Trace:
    """Integrate B q̈ + C q̇ + g = τ_law + τ_ext from (q0, dq0) for ``t_end`` seconds.

    Fourth-order Runge-Kutta with the law evaluated at every stage, so the continuous-time
    closed loop the seed's proofs speak of is reproduced up to the integration error. Used
    by the tests and the core demo; the PyBullet bridge is the discrete-time, engine-based
    counterpart.
    """
    n = model.n
    steps = round(t_end / dt)
    q = np.array(q0, dtype=float)
    dq = np.zeros(n) if dq0 is None else np.array(dq0, dtype=float)

    def accel(t: float, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        tau = law.compute(q, dq, reference(t))
        total = tau if tau_ext is None else tau + tau_ext(t, q)
        return model.forward_dynamics(q, dq, total), tau

    ts = np.arange(steps + 1) * dt
    qs = np.empty((steps + 1, n))
    dqs = np.empty((steps + 1, n))
    taus = np.empty((steps + 1, n))
    qds = np.empty((steps + 1, n))
    for k in range(steps + 1):
        t = ts[k]
        a1, tau = accel(t, q, dq)
        qs[k], dqs[k], taus[k], qds[k] = q, dq, tau, reference(t).q
        if k == steps:
            break
        v1 = dq
        a2, _ = accel(t + dt / 2, q + dt / 2 * v1, dq + dt / 2 * a1)
        v2 = dq + dt / 2 * a1
        a3, _ = accel(t + dt / 2, q + dt / 2 * v2, dq + dt / 2 * a2)
        v3 = dq + dt / 2 * a2
        a4, _ = accel(t + dt, q + dt * v3, dq + dt * a3)
        v4 = dq + dt * a3
        q = q + dt / 6 * (v1 + 2 * v2 + 2 * v3 + v4)
        dq = dq + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
    return Trace(ts, qs, dqs, taus, qds)
