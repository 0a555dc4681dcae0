"""Soft joint limits (jointctl_ros.core.soft_limits): the ramp, the reference rule, the config."""

from __future__ import annotations

import numpy as np
import pytest

from jointctl_ros.core.config import load
from jointctl_ros.core.controller import Controller
from jointctl_ros.core.exceptions import ConfigError
from jointctl_ros.core.soft_limits import SoftLimits, SoftLimitSettings
from test.support.models import iiwa
from test.support.names import PD_GAINS

MARGIN, PEAK, DAMPING = 0.2, 10.0, 0.5
DT = 1e-3


def term(damping: float = 0.0) -> SoftLimits:
    model = iiwa()
    n = model.n
    return SoftLimits(
        SoftLimitSettings(np.full(n, MARGIN), np.full(n, PEAK), np.full(n, damping)), model
    )


def torque(
    soft: SoftLimits, q: np.ndarray, q_d: np.ndarray, de: np.ndarray | None = None
) -> np.ndarray:
    return soft.add(q, q_d, np.zeros(soft.n) if de is None else de, np.zeros(soft.n)).copy()


@pytest.mark.parametrize("depth", [0.0, 0.1, 0.5, 0.9, 1.0, 1.7])
def test_torque_is_the_quadratic_ramp_of_the_depth_on_both_sides(depth: float) -> None:
    model = iiwa()
    upper, lower = model.position_upper, model.position_lower
    soft = term()
    q_d = np.zeros(model.n)  # the reference far outside the margins
    pushed = -PEAK * min(depth, 1.0) ** 2
    np.testing.assert_allclose(
        torque(soft, upper - MARGIN + depth * MARGIN, q_d), pushed, rtol=1e-12, atol=1e-12
    )
    np.testing.assert_allclose(
        torque(soft, lower + MARGIN - depth * MARGIN, q_d), -pushed, rtol=1e-12, atol=1e-12
    )


def test_zero_torque_and_zero_slope_at_the_edge_and_outside() -> None:
    model = iiwa()
    soft = term()
    edge = model.position_upper - MARGIN
    q_d = np.zeros(model.n)
    assert not torque(soft, edge - 0.05, q_d).any()
    h = 1e-7
    slope = (torque(soft, edge + h, q_d) - torque(soft, edge, q_d)) / h
    assert np.max(np.abs(slope)) < 1e-5 * PEAK / MARGIN


def test_a_reference_inside_the_margin_is_not_fought_only_the_motion_beyond_it() -> None:
    model = iiwa()
    soft = term()
    upper, lower = model.position_upper, model.position_lower
    q_d = upper - 0.8 * MARGIN
    assert not torque(soft, q_d, q_d).any()  # the arm where the reference asks: no torque
    assert not torque(soft, q_d - 0.1 * MARGIN, q_d).any()  # behind it, still inside
    # The ramp spans what is left from the reference to the limit: full torque at the limit.
    np.testing.assert_allclose(torque(soft, q_d + 0.4 * MARGIN, q_d), -PEAK * 0.25, rtol=1e-12)
    np.testing.assert_allclose(torque(soft, upper, q_d), -PEAK, rtol=1e-12)
    # ... but never over less than half the margin (the stiffness the check allows for).
    deep = upper - 0.1 * MARGIN
    np.testing.assert_allclose(torque(soft, deep + 0.25 * MARGIN, deep), -PEAK * 0.25)
    low_d = lower + 0.5 * MARGIN
    np.testing.assert_allclose(torque(soft, low_d - 0.25 * MARGIN, low_d), PEAK * 0.25)


def test_damping_acts_on_the_velocity_error_weighted_like_the_torque() -> None:
    model = iiwa()
    soft = term(DAMPING)
    q = model.position_upper - 0.5 * MARGIN
    de = np.full(model.n, -0.8)  # moving towards the limit faster than the reference
    np.testing.assert_allclose(
        torque(soft, q, np.zeros(model.n), de), 0.25 * (-PEAK + DAMPING * -0.8), rtol=1e-12
    )


def step(c: Controller, t: float, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    command = c.update(t, q, dq)
    assert command is not None, c.last_rejection
    return command.copy()


def make(**params: object) -> Controller:
    config, model = load({"law": "pd_gravity", **PD_GAINS, **params})
    return Controller(config, model)


def soft_params(enabled: bool = True) -> dict[str, object]:
    return {
        "soft_limits.enabled": enabled,
        "soft_limits.margin": MARGIN,
        "soft_limits.max_torque": PEAK,
        "soft_limits.damping": DAMPING,
    }


def test_off_by_default_and_then_not_built_at_all() -> None:
    c = make()
    assert c.config.soft_limits is None and c.soft_limits is None


def test_the_controller_adds_the_term_before_the_safety_layer() -> None:
    model = iiwa()
    q_hold = np.array([0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0])
    q_hold[6] = model.position_upper[6] - MARGIN - 0.05  # held just outside the margin
    on = make(max_torque_rate=float("inf"), **soft_params())
    off = make(max_torque_rate=float("inf"))
    for c in (on, off):
        c.update(0.0, q_hold, np.zeros(7))
    q = q_hold.copy()
    q[6] = model.position_upper[6] - 0.4 * MARGIN  # pushed 0.6·margin into it
    dq = np.zeros(7)
    dq[6] = 0.5
    difference = step(on, DT, q, dq) - step(off, DT, q, dq)
    expected = np.zeros(7)
    expected[6] = 0.36 * (-PEAK + DAMPING * -0.5)
    np.testing.assert_allclose(difference, expected, atol=1e-9)


def test_switching_at_runtime_moves_the_torque_within_the_rate_limit() -> None:
    model = iiwa()
    rate = 200.0
    c = make(max_torque_rate=rate)
    q = np.array([0.0, 0.5, 0.0, -1.2, 0.0, 0.8, model.position_upper[6] - MARGIN - 0.05])
    c.update(0.0, q, np.zeros(7))
    inside = q.copy()
    inside[6] = model.position_upper[6] - 0.2 * MARGIN
    for k in range(1, 300):  # the PD torque of the new position settles first
        c.update(k * DT, inside, np.zeros(7))
    commands = [c.command.copy()]
    c.apply_config(c.config.with_changes(soft_params(), c.model))
    for k in range(300, 400):
        commands.append(step(c, k * DT, inside, np.zeros(7)))
    c.apply_config(c.config.with_changes({"soft_limits.enabled": False}, c.model))
    for k in range(400, 500):
        commands.append(step(c, k * DT, inside, np.zeros(7)))
    steps = np.abs(np.diff(np.array(commands), axis=0))
    assert steps.max() <= rate * DT + 1e-9
    # The term really came in (0.64·PEAK on the last joint) and went out again.
    assert commands[100][6] - commands[0][6] == pytest.approx(-0.64 * PEAK, abs=1e-6)
    np.testing.assert_allclose(commands[-1], commands[0], atol=1e-9)


@pytest.mark.parametrize(
    ("params", "needle"),
    [
        ({"soft_limits.margin": 0.0}, "soft_limits.margin: entry 0 must be > 0"),
        ({"soft_limits.margin": 2.5}, "2·margin must be below the joint's range"),
        ({"soft_limits.max_torque": -1.0}, "soft_limits.max_torque: entry 0 must be > 0"),
        ({"soft_limits.damping": [1.0, 2.0]}, "soft_limits.damping: must be a scalar or a list"),
        ({"soft_limits.max_torque": 1e4}, "unstable under pd_gravity at control_period"),
        ({"soft_limits.damping": 50.0}, "unstable under pd_gravity at control_period"),
    ],
)
def test_bad_values_are_refused_naming_the_rule(params: dict[str, object], needle: str) -> None:
    with pytest.raises(ConfigError) as info:
        make(**{**soft_params(), **params})
    assert needle in str(info.value)


def test_the_defaults_pass_and_need_their_damping() -> None:
    config, _model = load({"soft_limits.enabled": True})  # inverse dynamics, ω = 20 rad/s
    assert config.soft_limits is not None
    with pytest.raises(ConfigError, match=r"lbr_iiwa_joint_7.*too little damping"):
        load({"soft_limits.enabled": True, "soft_limits.damping": 0.0})


def test_the_check_follows_a_runtime_law_switch() -> None:
    c = make(**soft_params())
    with pytest.raises(ConfigError, match="unstable under inverse_dynamics"):
        c.config.with_changes({"law": "inverse_dynamics", "soft_limits.max_torque": 1e4}, c.model)
