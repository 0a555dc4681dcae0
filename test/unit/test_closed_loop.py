"""Closed loop, pure numeric: the model integrated with ABA (RK4), no physics engine."""

from __future__ import annotations

import numpy as np
import pytest

from jointctl_ros.analysis.numeric_sim import simulate
from jointctl_ros.analysis.second_order import msd_response
from jointctl_ros.core.gains import inertia_scaled_pd_gains
from jointctl_ros.core.laws import make_law
from jointctl_ros.core.laws.pd_gravity import PDGravity
from jointctl_ros.core.reference import Reference
from test.support.models import iiwa

# These check the seed's claims in continuous time: PD+g converges and V never grows,
# inverse dynamics imposes ë + 2ζω ė + ω² e = 0, impedance tracks a moving reference.

Q_GOAL = np.array([0.4, 0.6, -0.3, -1.2, 0.2, 0.8, -0.5])


@pytest.mark.parametrize("seed", range(3))
def test_pd_gravity_reaches_a_stationary_goal_and_V_never_increases(seed: int) -> None:
    model = iiwa()
    q0 = model.random_configuration(np.random.default_rng(seed), margin=0.3)
    # Uniform gains would make the light wrist (B_77 ≈ 1e-3 kg m²) numerically stiff;
    # inertia-scaled gains give every joint about the same ω and ζ (docs/theory.md, item 7).
    kp, kd = inertia_scaled_pd_gains(model.B(Q_GOAL), omega=6.0, zeta=1.0)
    law = make_law("pd_gravity", model, {"kp": kp, "kd": kd})
    assert isinstance(law, PDGravity)
    goal = Reference.hold(Q_GOAL)
    trace = simulate(model, law, lambda t: goal, q0, t_end=6.0, dt=2e-3)
    assert np.abs(trace.q[-1] - Q_GOAL).max() < 1e-3
    V = np.array([law.lyapunov(q, dq, Q_GOAL) for q, dq in zip(trace.q, trace.dq, strict=True)])
    increase = np.diff(V).max()
    assert increase < 1e-6 * V[0], f"V grew by {increase} J (V0 = {V[0]} J)"
    # V̇ = −q̇ᵀ K_D q̇: the decrease matches the dissipated power, integrated.
    power = np.einsum("ij,j,ij->i", trace.dq, kd, trace.dq)
    dissipated = np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(trace.t))
    assert V[0] - V[-1] == pytest.approx(dissipated, rel=1e-3)


@pytest.mark.parametrize("zeta", [0.5, 1.0, 2.0])
def test_inverse_dynamics_error_follows_the_mass_spring_damper(zeta: float) -> None:
    model = iiwa()
    omega = np.array([8.0, 10, 12, 14, 16, 18, 20])
    law = make_law("inverse_dynamics", model, {"omega": omega, "zeta": zeta})
    e0 = np.array([0.3, -0.2, 0.25, 0.2, -0.3, 0.15, 0.3])
    goal = Reference.hold(Q_GOAL)
    trace = simulate(model, law, lambda t: goal, Q_GOAL - e0, t_end=1.5, dt=1e-3)
    e = Q_GOAL - trace.q
    for i in range(model.n):
        analytic = msd_response(e0[i], 0.0, omega[i], zeta, trace.t)
        dev = np.abs(e[:, i] - analytic).max()
        assert dev < 0.01 * abs(e0[i]), f"joint {i}: deviation {dev} vs e0 {e0[i]}"


def _quintic(t: float, q0: np.ndarray, q1: np.ndarray, T: float) -> Reference:
    s = min(max(t / T, 0.0), 1.0)
    d = q1 - q0
    pos = 10 * s**3 - 15 * s**4 + 6 * s**5
    vel = (30 * s**2 - 60 * s**3 + 30 * s**4) / T
    acc = (60 * s - 180 * s**2 + 120 * s**3) / T**2
    return Reference(q0 + d * pos, d * vel, d * acc)


def test_impedance_tracks_a_moving_quintic_reference() -> None:
    model = iiwa()
    law = make_law("impedance", model, {"stiffness": 400.0, "damping": 40.0, "inertia": 1.0})
    q0 = np.zeros(model.n)
    trace = simulate(model, law, lambda t: _quintic(t, q0, Q_GOAL, 1.0), q0, t_end=1.5, dt=1e-3)
    # Exact model, matching initial state: the error stays at integration-error level.
    assert np.abs(trace.q - trace.q_d).max() < 1e-6
    # A non-zero initial error decays with the chosen impedance instead.
    trace = simulate(
        model, law, lambda t: _quintic(t, q0, Q_GOAL, 1.0), q0 + 0.05, t_end=1.5, dt=1e-3
    )
    e = trace.q - trace.q_d
    expected = msd_response(0.05, 0.0, 20.0, 1.0, trace.t)  # ω = √(K/M), ζ = D / (2√(KM))
    assert np.abs(e - expected[:, None]).max() < 5e-4


def test_pd_gravity_lags_a_moving_reference_where_inverse_dynamics_does_not() -> None:
    model = iiwa()
    q0 = np.zeros(model.n)
    ref = lambda t: _quintic(t, q0, Q_GOAL, 0.8)  # noqa: E731
    # Comparable stiffness: PD gains with the same ω, ζ as inverse dynamics, per joint.
    kp, kd = inertia_scaled_pd_gains(model.B(q0), omega=20.0, zeta=1.0)
    pd = make_law("pd_gravity", model, {"kp": kp, "kd": kd})
    idc = make_law("inverse_dynamics", model, {"omega": 20.0, "zeta": 1.0})
    err_pd = simulate(model, pd, ref, q0, t_end=1.0, dt=1e-3)
    err_id = simulate(model, idc, ref, q0, t_end=1.0, dt=1e-3)
    rms_pd = np.sqrt(np.mean((err_pd.q - err_pd.q_d) ** 2))
    rms_id = np.sqrt(np.mean((err_id.q - err_id.q_d) ** 2))
    assert rms_id < 0.1 * rms_pd
