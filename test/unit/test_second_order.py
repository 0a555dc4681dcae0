"""The closed-form mass-spring-damper response against a direct ODE integration."""

from __future__ import annotations

import numpy as np
import pytest

from jointctl_ros.analysis.second_order import msd_response, step_overshoot


@pytest.mark.parametrize("zeta", [0.0, 0.3, 0.999, 1.0, 1.001, 2.0])
@pytest.mark.parametrize(("e0", "de0"), [(1.0, 0.0), (0.0, 2.0), (-0.5, 1.0)])
def test_closed_form_matches_rk4(zeta: float, e0: float, de0: float) -> None:
    omega, dt = 7.0, 1e-4
    t = np.arange(0, 2.0, dt)
    x = np.array([e0, de0])
    f = lambda x: np.array([x[1], -2 * zeta * omega * x[1] - omega**2 * x[0]])  # noqa: E731
    e = np.empty_like(t)
    for k in range(t.size):
        e[k] = x[0]
        k1 = f(x)
        k2 = f(x + dt / 2 * k1)
        k3 = f(x + dt / 2 * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(msd_response(e0, de0, omega, zeta, t), e, atol=1e-9)


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
def test_overshoot_formula_matches_the_response(zeta: float) -> None:
    t = np.linspace(0, 5, 200001)
    e = msd_response(1.0, 0.0, 3.0, zeta, t)
    assert -e.min() == pytest.approx(step_overshoot(zeta), rel=1e-6)


def test_no_overshoot_from_critical_damping() -> None:
    assert step_overshoot(1.0) == 0.0
    assert msd_response(1.0, 0.0, 3.0, 1.0, np.linspace(0, 10, 1000)).min() >= 0


def test_bad_parameters() -> None:
    with pytest.raises(ValueError, match="need omega > 0 and zeta >= 0"):
        msd_response(1.0, 0.0, -1.0, 1.0, [0.0])
