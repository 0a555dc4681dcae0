"""Friction compensation and the velocity filter through the controller node's topics."""

from __future__ import annotations

import math

import numpy as np

from test.nodes.test_controller_node import KD, Q0, running_controller, set_parameter
from test.support.models import iiwa

FC = np.array([1.0, 1.0, 0.5, 0.5, 0.2, 0.2, 0.1])  # [Nm]
FV = 0.3  # [Nm·s/rad]
EPS = 0.5  # [rad/s]: wide, so the tanh is far from its ±1 and a wrong v would show
CUTOFF = 20.0  # [Hz]
DQ = np.linspace(-0.4, 0.4, 7)  # the measured q̇ [rad/s], constant


def test_filtered_velocity_reaches_the_d_term_and_friction(ros_domain: int) -> None:
    params = {"velocity_filter.cutoff": CUTOFF, "friction.velocity_source": "measured"}
    with running_controller(ros_domain, **params) as (proc, drv):
        g = iiwa().g(Q0)
        np.testing.assert_allclose(drv.step(Q0), g, atol=1e-9)  # holds Q0, y = 0
        for name, value in (
            ("friction.coulomb", FC.tolist()),
            ("friction.viscous", FV),
            ("friction.epsilon", EPS),
            ("friction.enabled", True),
        ):
            result = set_parameter(drv, name, value)
            assert result.successful, (name, result.reason)
        a = math.exp(-2.0 * math.pi * CUTOFF * drv.dt)
        for k in range(1, 11):
            y = DQ * (1.0 - a**k)  # the low-pass of a step from 0, at 1 ms
            tau_f = FC * np.tanh(y / EPS) + FV * y
            np.testing.assert_allclose(drv.step(Q0, DQ), g - KD * y + tau_f, atol=1e-9)
        result = set_parameter(drv, "friction.velocity_source", "encoder")
        assert not result.successful and "friction.velocity_source" in result.reason
        assert set_parameter(drv, "friction.enabled", False).successful
        y = DQ * (1.0 - a**11)
        np.testing.assert_allclose(drv.step(Q0, DQ), g - KD * y, atol=1e-9)
        assert proc.alive()
