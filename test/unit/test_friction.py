"""Friction compensation (jointctl_ros.core.friction) alone and in the controller's cycle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from jointctl_ros.core import friction
from jointctl_ros.core.config import load
from jointctl_ros.core.controller import Controller
from jointctl_ros.core.exceptions import ConfigError
from jointctl_ros.core.trajectory import JointTrajectory, TrajectoryPoint
from test.support.names import PD_GAINS

Q0 = np.array([0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0])
DT = 1e-3
FC = [1.0, 1.0, 0.5, 0.5, 0.2, 0.2, 0.1]
FV = [0.3, 0.3, 0.2, 0.2, 0.1, 0.1, 0.05]
EPS = 0.02


def make(**params: object) -> Controller:
    config, model = load({"law": "pd_gravity", **PD_GAINS, **params})
    return Controller(config, model)


def closed_form(v: np.ndarray) -> np.ndarray:
    return np.array(FC) * np.tanh(v / EPS) + np.array(FV) * v


def settings(**values: object) -> friction.FrictionSettings:
    defaults = {name: spec.default for name, spec in friction.PARAMETERS.items()}
    base = {"friction.coulomb": FC, "friction.viscous": FV, "friction.epsilon": EPS}
    return friction.settings({**defaults, **base, **values}, 7)


@pytest.mark.parametrize(
    ("source", "weight", "expected_v"),
    [
        ("reference", 0.5, lambda dq, ref: ref),
        ("measured", 0.5, lambda dq, ref: dq),
        ("blend", 0.25, lambda dq, ref: 0.75 * ref + 0.25 * dq),
    ],
)
def test_term_is_the_closed_form(source: str, weight: float, expected_v: object) -> None:
    term = friction.FrictionCompensation(
        settings(**{"friction.velocity_source": source, "friction.blend_weight": weight})
    )
    dq = np.array([0.3, -0.01, 0.0, 0.005, -2.0, 1.0, 0.02])
    ref = np.array([0.2, 0.01, -0.004, 0.0, -1.5, -1.0, 0.0])
    tau = np.arange(7.0)
    out = term.add_into(tau.copy(), dq, ref)
    v = expected_v(dq, ref)  # type: ignore[operator]
    np.testing.assert_allclose(out, np.arange(7.0) + closed_form(v), rtol=1e-12, atol=1e-15)


def _goal(c: Controller, offset: float = 0.2, duration: float = 0.5) -> JointTrajectory:
    target = tuple(float(x) + offset * (-1) ** i for i, x in enumerate(c.q))
    return JointTrajectory(c.joint_names, (TrajectoryPoint(duration, target, (0.0,) * 7),))


FRICTION_ON = {
    "friction.enabled": True,
    "friction.coulomb": FC,
    "friction.viscous": FV,
    "friction.epsilon": EPS,
}


def test_controller_adds_the_term_from_the_reference_velocity() -> None:
    """Same states into two controllers: the commands differ by τ_f(q̇_d) exactly."""
    plain = make(max_torque_rate=math.inf)
    comp = make(max_torque_rate=math.inf, **FRICTION_ON)
    assert plain.friction is None and comp.friction is not None
    dq = np.full(7, 0.05)  # measured ≠ reference: the default source must ignore it
    for c in (plain, comp):
        c.update(0.0, Q0, dq)
        c.set_trajectory(_goal(c))
    moving = 0
    for k in range(1, 300):
        a, b = plain.update(k * DT, Q0, dq), comp.update(k * DT, Q0, dq)
        assert a is not None and b is not None
        np.testing.assert_allclose(b - a, closed_form(comp.ref.dq), atol=1e-9)
        moving += bool(np.any(np.abs(comp.ref.dq) > EPS))
    assert moving > 100  # the reference really moved through the tanh's knee and beyond


def test_no_friction_torque_while_a_fault_holds() -> None:
    plain = make(max_torque_rate=math.inf, max_tracking_error=0.1)
    comp = make(max_torque_rate=math.inf, max_tracking_error=0.1, **FRICTION_ON)
    for c in (plain, comp):
        c.update(0.0, Q0, np.zeros(7))
        c.set_trajectory(_goal(c))
    for k in range(1, 400):
        a, b = plain.update(k * DT, Q0, np.full(7, 0.3)), comp.update(k * DT, Q0, np.full(7, 0.3))
        assert a is not None and b is not None
        if comp.state == "fault":
            np.testing.assert_array_equal(a, b)
    assert comp.state == "fault"


def test_runtime_switch_is_atomic_and_within_the_rate_limit() -> None:
    rate = 50.0  # [Nm/s]: τ_f of the shoulder (≈ 1.3 Nm) takes ~26 cycles to come in
    c = make(max_torque_rate=rate)
    ref = make(max_torque_rate=math.inf, **FRICTION_ON)
    for x in (c, ref):
        x.update(0.0, Q0, np.zeros(7))
        x.set_trajectory(_goal(x, 0.1, 3.0))  # slow: the law's own torque rate stays < 50
    previous = None
    for k in range(1, 400):
        if k == 150:
            c.apply_config(c.config.with_changes(FRICTION_ON, c.model))
        if k == 300:
            c.apply_config(c.config.with_changes({"friction.enabled": False}, c.model))
        command = c.update(k * DT, Q0, np.zeros(7))
        expected = ref.update(k * DT, Q0, np.zeros(7))
        assert command is not None and expected is not None
        if previous is not None:
            assert np.max(np.abs(command - previous)) <= rate * DT * (1 + 1e-9)
        if k == 149:  # before: τ_f really is missing
            assert np.max(np.abs(command - expected)) > 0.3
        if 240 <= k < 300:  # switched in: the same torque as a controller that had it always
            np.testing.assert_allclose(command, expected, atol=1e-9)
        previous = command.copy()
    assert c.friction is None


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"friction.coulomb": -1.0}, "friction.coulomb: entry 0 must be ≥ 0"),
        ({"friction.viscous": [1.0, 2.0]}, "friction.viscous: .*one per joint"),
        ({"friction.epsilon": 0.0}, "friction.epsilon: entry 0 must be > 0"),
        ({"friction.coulomb": math.nan}, "friction.coulomb: entry 0 is not finite"),
        ({"friction.velocity_source": "encoder"}, "friction.velocity_source: .* one of"),
        ({"friction.blend_weight": 1.5}, r"friction.blend_weight: .* \[0, 1\]"),
    ],
)
def test_bad_values_are_refused_and_change_nothing(change: dict, message: str) -> None:
    c = make(**FRICTION_ON)
    before = c.friction
    with pytest.raises(ConfigError, match=message):
        c.apply_config(c.config.with_changes({**change, "friction.enabled": True}, c.model))
    assert c.friction is before
    with pytest.raises(ConfigError, match=message):
        load({**FRICTION_ON, **change})
