"""Runtime changes may tighten the safety limits, never loosen them; every law's gains keep
its error stable at the control period (jointctl_ros.core.config, jointctl_ros.core.gains)."""

from __future__ import annotations

import re
from typing import Any

import numpy as np
import pytest
import yaml

from jointctl_ros.core.config import TIGHTEN_ONLY, load
from jointctl_ros.core.controller import Controller
from jointctl_ros.core.exceptions import ConfigError
from jointctl_ros.core.gains import discrete_stability_problem, inertia_floor, search_ranges
from jointctl_ros.core.laws import LAWS, make_law
from jointctl_ros.core.reference import Reference
from jointctl_ros.paths import SOURCE_ROOT
from test.support.models import ROBOTS
from test.support.names import PD_GAINS

# References: the closed-form stability regions of the sampled second-order error dynamics
# are checked against a direct simulation, and the inertia floor against a much denser
# random search than the one the config runs.

DT = 1e-3
Q0 = np.array([0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0])


# ---------------------------------------------------------------------- tighten only
#: parameter -> (the value at start, a tighter one, a looser one, the unit in the reason)
LIMITS: dict[str, tuple[Any, Any, Any, str]] = {
    "torque_limits": (200.0, 150.0, 250.0, "Nm"),
    "max_torque_rate": (1000.0, 500.0, float("inf"), "Nm/s"),
    "max_tracking_error": (0.3, 0.2, float("inf"), "rad"),
    "fault_damping": (0.5, 0.8, 0.0, "Nm·s/rad"),
    "state_timeout": (0.5, 0.3, 5.0, "s"),
    "max_state_future": (0.1, 0.05, 1000.0, "s"),
}


def test_every_tighten_only_parameter_is_tested() -> None:
    assert set(LIMITS) == set(TIGHTEN_ONLY)


@pytest.mark.parametrize("name", sorted(LIMITS))
def test_a_safety_limit_may_be_tightened_at_runtime_but_not_loosened(name: str) -> None:
    start, tighter, looser, unit = LIMITS[name]
    config, model = load({name: start})
    tightened = config.with_changes({name: tighter}, model)
    assert np.all(np.asarray(getattr(tightened, name)) == tighter)
    for current in (config, tightened):
        before = np.ravel(getattr(current, name))[0]
        with pytest.raises(ConfigError) as info:
            current.with_changes({name: looser}, model)
        text = str(info.value)
        assert text.startswith(f"{name}: may only be "), text
        assert f"{before:g} {unit} in force, {looser:g} {unit} requested" in text, text
        if name != "state_timeout" and name != "max_state_future":
            assert "joint 'lbr_iiwa_joint_1'" in text, text
    # Back to where it started: loosening too, refused.
    with pytest.raises(ConfigError, match=f"^{name}: may only be"):
        tightened.with_changes({name: start}, model)
    # A config file at start sets the loose value freely.
    assert np.all(np.asarray(getattr(load({name: looser})[0], name)) == looser)


def test_loosening_one_joint_refuses_the_whole_change_naming_that_joint() -> None:
    config, model = load({"max_tracking_error": 0.3})
    values = [0.2] * 7
    values[4] = 0.31
    with pytest.raises(ConfigError) as info:
        config.with_changes({"max_tracking_error": values, "law": "impedance"}, model)
    assert "joint 'lbr_iiwa_joint_5': 0.3 rad in force, 0.31 rad requested" in str(info.value)


def test_empty_torque_limits_at_runtime_cannot_restore_the_urdf_limits() -> None:
    config, model = load({"torque_limits": 100.0})
    with pytest.raises(ConfigError, match=r"100 Nm in force, 300 Nm requested"):
        config.with_changes({"torque_limits": []}, model)


def test_the_tightened_limits_reach_the_pipeline() -> None:
    config, model = load({"law": "pd_gravity", **PD_GAINS, "max_tracking_error": 0.3})
    c = Controller(config, model)
    c.update(0.0, Q0, np.zeros(7))
    c.apply_config(config.with_changes({"max_tracking_error": 0.05}, model))
    c.update(DT, Q0 + 0.1, np.zeros(7))
    assert c.state == "fault" and "max_tracking_error 0.05 rad" in c.fault_reason


# ---------------------------------------------------------------------- discrete stability
def simulate(stiffness: float, damping: float, dt: float, hold: str, steps: int = 4000) -> float:
    """|e| after ``steps`` of ë = −k e − d ė from e = 1, the acceleration computed from the
    sampled state and held for one step: semi-implicit Euler (PyBullet's step) or the exact
    zero-order hold of a continuous joint."""
    e, de = 1.0, 0.0
    for _ in range(steps):
        u = -stiffness * e - damping * de
        if hold == "semi-implicit":
            de += dt * u
            e += dt * de
        else:
            e += dt * de + 0.5 * dt * dt * u
            de += dt * u
        if abs(e) > 1e6:
            break
    return abs(e)


@pytest.mark.parametrize("hold", ["semi-implicit", "zero-order hold"])
@pytest.mark.parametrize(
    ("stiffness", "damping"),
    [
        (1e4, 1900.0),
        (1e4, 2100.0),
        (1e5, 1900.0),
        (1e5, 1700.0),
        (1e6, 600.0),
        (4e5, 220.0),
        (4e5, 180.0),
    ],
)
def test_the_stability_rule_matches_the_sampled_closed_loop(
    stiffness: float, damping: float, hold: str
) -> None:
    """Inside the rule the error decays in both discretisations; outside it, it grows in
    at least the one the rule guards against (near the boundary: just inside, just out)."""
    problem = discrete_stability_problem(np.array([stiffness]), np.array([damping]), DT)
    final = simulate(stiffness, damping, DT, hold)
    if problem is None:
        assert final < 1e-2, f"k={stiffness}, d={damping}: stable by the rule, |e| = {final}"
    else:
        worst = max(simulate(stiffness, damping, DT, h) for h in ("semi-implicit", "zoh"))
        assert worst > 1e3, f"k={stiffness}, d={damping}: unstable by the rule, |e| = {worst}"


@pytest.mark.parametrize("robot", ["iiwa", "panda"])
def test_the_inertia_floor_is_at_most_what_a_dense_search_finds(robot: str) -> None:
    model = ROBOTS[robot]()
    floor = inertia_floor(model.B, model.position_lower, model.position_upper)
    lo, hi = search_ranges(model.position_lower, model.position_upper)
    rng = np.random.default_rng(1)
    dense = np.full(model.n, np.inf)
    for q in rng.uniform(lo, hi, (4000, model.n)):
        dense = np.minimum(dense, np.diag(model.B(q)))
    assert np.all(floor > 0)
    assert np.all(floor <= dense), (floor, dense)
    assert np.all(floor >= 0.9 * dense), (floor, dense)  # a floor, not a guess far below


def test_uniform_pd_gains_are_refused_naming_the_joint_the_gain_and_the_bound() -> None:
    with pytest.raises(ConfigError) as info:
        load({"law": "pd_gravity", "pd_gravity.kp": 100.0, "pd_gravity.kd": 10.0})
    text = str(info.value)
    assert text.startswith("pd_gravity.kd: makes the error of joint 'lbr_iiwa_joint_7' unstable")
    # B_77 = 0.001 kg·m² whatever the pose (the last link); the floor keeps a 5 % margin.
    assert "control_period 0.001 s" in text and "B_ii ≥ 0.00095 kg·m²" in text
    assert "kd of lbr_iiwa_joint_7 must be < 1.85 (is 10)" in text
    # The bound is close to the gain's real limit (kd_7 < 1.95 with kp_7 = 100): inside
    # it the wrist settles, beyond the real limit it does not.
    model = ROBOTS["iiwa"]()
    shipped = yaml.safe_load((SOURCE_ROOT / "config" / "iiwa.yaml").read_text())
    params = shipped["joint_space_controller"]["ros__parameters"]
    kp, kd = list(params["pd_gravity.kp"]), list(params["pd_gravity.kd"])
    for kd_7, stable in ((1.8, True), (2.1, False)):
        gains = {"pd_gravity.kp": [*kp[:6], 100.0], "pd_gravity.kd": [*kd[:6], kd_7]}
        if stable:
            load({"law": "pd_gravity", **gains})
        else:
            with pytest.raises(ConfigError, match="lbr_iiwa_joint_7"):
                load({"law": "pd_gravity", **gains})
        settles = _wrist_settles(
            model, {"kp": gains["pd_gravity.kp"], "kd": gains["pd_gravity.kd"]}
        )
        assert settles == stable, kd_7


def _wrist_settles(model: Any, gains: dict[str, Any]) -> bool:
    """PD + g on the iiwa at 1 kHz (semi-implicit Euler on pinocchio's forward dynamics)
    from a 0.01 rad wrist offset: does the wrist come back within 1e-4 rad in 2 s?"""
    law = make_law("pd_gravity", model, gains)
    ref = Reference.zeros(model.n)
    ref.q[:] = Q0
    q, dq = Q0.copy(), np.zeros(model.n)
    q[6] += 0.01
    for _ in range(2000):
        tau = law.compute(q, dq, ref)
        dq = dq + DT * model.forward_dynamics(q, dq, tau)
        q = q + DT * dq
        if not np.all(np.isfinite(q)) or abs(q[6] - Q0[6]) > 1.0:
            return False
    return bool(abs(q[6] - Q0[6]) < 1e-4)


@pytest.mark.parametrize(
    ("changes", "parameter", "pattern"),
    [
        ({"law": "inverse_dynamics", "inverse_dynamics.zeta": 60.0}, "inverse_dynamics.zeta",
         r"zeta of lbr_iiwa_joint_1 must be < 50 \(is 60\)"),
        ({"law": "inverse_dynamics", "inverse_dynamics.omega": 2500.0},
         "inverse_dynamics.omega", r"omega is too large for any damping"),
        ({"law": "impedance", "impedance.damping": 600.0, "impedance.inertia": 0.25},
         "impedance.damping", r"damping of lbr_iiwa_joint_1 must be < 500 \(is 600\)"),
        ({"law": "inverse_dynamics", "inverse_dynamics.zeta": 0.001},
         "inverse_dynamics.zeta", r"too little damping.*must be > 0\.005 \(is 0\.001\)"),
        ({"fault_damping": [1.0] * 6 + [2.5]}, "fault_damping",
         r"joint 'lbr_iiwa_joint_7': d·Δt/B_ii = 2\.632 must be < 2 .*d < 1\.9 Nm·s/rad"),
    ],
)  # fmt: skip
def test_unstable_gains_are_refused_at_start_and_at_runtime(
    changes: dict[str, Any], parameter: str, pattern: str
) -> None:
    with pytest.raises(ConfigError) as at_start:
        load(changes)
    config, model = load({})
    with pytest.raises(ConfigError) as at_runtime:
        config.with_changes(changes, model)
    for info in (at_start, at_runtime):
        assert str(info.value).startswith(f"{parameter}: "), str(info.value)
        assert re.search(pattern, str(info.value)), str(info.value)


def test_an_inactive_laws_gains_are_checked_when_it_becomes_active() -> None:
    config, model = load({"law": "inverse_dynamics"})  # pd_gravity keeps kd = 10
    with pytest.raises(ConfigError, match=r"^pd_gravity\.kd: .*lbr_iiwa_joint_7"):
        config.with_changes({"law": "pd_gravity"}, model)
    # Gains and the switch in one change: checked together, accepted.
    switched = config.with_changes({"law": "pd_gravity", **PD_GAINS}, model)
    assert switched.law == "pd_gravity"


@pytest.mark.parametrize("robot", ["iiwa", "panda"])
def test_the_shipped_configs_pass_the_check_for_every_law(robot: str) -> None:
    text = yaml.safe_load((SOURCE_ROOT / "config" / f"{robot}.yaml").read_text())
    params = text["joint_space_controller"]["ros__parameters"]
    for law in LAWS:
        config, _ = load({**params, "law": law})
        assert config.law == law and config.control_period == DT


def test_control_period_scales_the_bound_and_is_read_only() -> None:
    gains = {"law": "pd_gravity", "pd_gravity.kp": 100.0, "pd_gravity.kd": 1.5}
    load({**gains, "control_period": 0.001})
    with pytest.raises(ConfigError, match=r"control_period 0\.002 s"):
        load({**gains, "control_period": 0.002})
    config, model = load({})
    with pytest.raises(ConfigError, match=r"^control_period: cannot change at runtime"):
        config.with_changes({"control_period": 0.0001}, model)
