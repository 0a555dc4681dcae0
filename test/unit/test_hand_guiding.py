"""The hand-guiding law (core/laws/hand_guiding.py) and how the controller runs a law with
no stiffness, against the closed form τ = g(q) − D q̇ and the damped free joint."""

from __future__ import annotations

import numpy as np
import pytest

from jointctl_ros.analysis.numeric_sim import simulate
from jointctl_ros.apps import bringup
from jointctl_ros.core.config import load
from jointctl_ros.core.controller import Controller
from jointctl_ros.core.exceptions import ConfigError, TrajectoryError
from jointctl_ros.core.laws import LAWS, HandGuiding, make_law, tracking_laws
from jointctl_ros.core.reference import Reference
from jointctl_ros.core.trajectory import JointTrajectory, TrajectoryPoint
from jointctl_ros.dashboard.gain_panel import gain_panel
from jointctl_ros.experiments import cli
from jointctl_ros.experiments.scenarios import gain_sets
from test.support.models import iiwa

Q0 = np.array([0.3, 0.5, -0.2, -1.2, 0.4, 0.8, 0.6])
DT = 1e-3
DAMPING = np.array([2.0, 2.0, 1.0, 1.0, 0.5, 0.3, 0.2])


def test_the_torque_is_gravity_minus_damping_whatever_the_reference() -> None:
    model = iiwa()
    law = make_law("hand_guiding", model, {"damping": DAMPING.tolist()})
    rng = np.random.default_rng(5)
    for _ in range(5):
        q, dq = model.random_configuration(rng), rng.normal(size=7)
        far = Reference(q + 1.0, rng.normal(size=7), rng.normal(size=7))
        np.testing.assert_allclose(law.compute(q, dq, far), model.g(q) - DAMPING * dq, atol=1e-12)
    by_driver = make_law("hand_guiding", model, {"damping": 0.5}, True)
    np.testing.assert_allclose(by_driver.compute(Q0, np.ones(7), Reference.hold(Q0)), -0.5)
    assert "hand_guiding" in LAWS and "hand_guiding" not in tracking_laws()
    assert HandGuiding.stiffness_gain is None and not HandGuiding.tracks_reference


def test_the_damping_is_held_to_the_stability_bound_and_zero_passes() -> None:
    config, model = load({"law": "hand_guiding"})
    assert config.gains["hand_guiding"]["damping"].tolist() == [0.5] * 7
    assert load({"law": "hand_guiding", "hand_guiding.damping": 0.0})[0].law == "hand_guiding"
    with pytest.raises(ConfigError, match=r"^hand_guiding\.damping: entry 0 must be ≥ 0"):
        config.with_changes({"hand_guiding.damping": -0.1}, model)
    # d·Δt/B_77 < 2 with the iiwa's B_77 ≥ 0.00095 kg m²: 5 Nm·s/rad is far too much.
    with pytest.raises(
        ConfigError,
        match=r"^hand_guiding\.damping: makes the error of joint 'lbr_iiwa_joint_7' unstable"
        r".*damping of lbr_iiwa_joint_7 must be < 1\.9",
    ):
        config.with_changes({"hand_guiding.damping": 5.0}, model)


def test_a_push_moves_the_arm_at_torque_over_damping_and_it_stays_where_let_go() -> None:
    """Closed loop on the rigid-body model: a constant joint torque for 3 s, then none."""
    model = iiwa()
    damping = 5.0  # a larger D than the default: the 3 s push reaches its steady speed
    law = make_law("hand_guiding", model, {"damping": [damping] * 6 + [0.5]})
    push = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    push[5] = 0.2  # [Nm] on joint 6 (B_66 ≈ 0.01 kg m²: time constant B/D ≈ 2 ms)

    def tau_ext(t: float, _q: np.ndarray) -> np.ndarray:
        return push if t < 3.0 else np.zeros(7)

    hold = Reference.hold(Q0)
    trace = simulate(model, law, lambda _t: hold, Q0, t_end=5.0, dt=DT, tau_ext=tau_ext)
    pushing = (trace.t > 2.0) & (trace.t < 3.0)
    # Steady speed τ/D on the pushed joint (the others feel only coupling).
    np.testing.assert_allclose(trace.dq[pushing, 5], 0.2 / damping, rtol=0.02)
    after = trace.t > 3.5
    drift = np.abs(trace.q[after] - trace.q[after][0]).max()
    assert drift < 1e-4, drift  # let go: it stays (the model is exact here)
    assert abs(trace.q[-1, 5] - Q0[5]) > 0.1  # and it did move


def test_the_controller_watches_no_tracking_error_and_takes_no_goal_under_it() -> None:
    config, model = load(
        {"law": "inverse_dynamics", "max_tracking_error": 0.1, "max_torque_rate": float("inf")}
    )
    c = Controller(config, model)
    zeros = np.zeros(7)
    c.update(0.0, Q0, zeros)
    c.set_trajectory(
        JointTrajectory(c.joint_names, (TrajectoryPoint(1.0, tuple(Q0 + 0.05), (0.0,) * 7),))
    )
    guided = config.with_changes({"law": "hand_guiding"}, model)
    c.apply_config(guided)
    assert c.outcome(c.goal_id) is not None  # the switch ended the goal
    assert c.outcome(c.goal_id).state == "canceled"  # type: ignore[union-attr]
    moved = Q0 + 0.4  # pushed far beyond max_tracking_error from the held reference
    command = c.update(0.01, moved, zeros)
    assert c.state == "running"
    np.testing.assert_allclose(command, model.g(moved), atol=1e-9)  # type: ignore[arg-type]
    with pytest.raises(TrajectoryError, match="law hand_guiding follows no trajectory"):
        c.set_trajectory(JointTrajectory(c.joint_names, (TrajectoryPoint(1.0, tuple(Q0)),)))
    # Back to a law with stiffness: it holds where the arm was guided to, not the old hold.
    c.apply_config(config)
    command = c.update(0.02, moved, zeros)
    np.testing.assert_allclose(c.ref.q, moved)
    np.testing.assert_allclose(command, model.g(moved), atol=1e-9)  # type: ignore[arg-type]


def test_bringup_and_the_gain_panel_offer_it_and_the_experiments_leave_it_out() -> None:
    assert bringup.parse_args(["--law", "hand_guiding"]).law == "hand_guiding"
    with pytest.raises(SystemExit):  # its demo trajectories would all be refused
        bringup.parse_args(["--law", "hand_guiding", "--demo"])
    folders = {folder.law: folder for folder in gain_panel(["1", "2", "3"])}
    assert [row.parameter for row in folders["hand_guiding"].rows] == ["hand_guiding.damping"]
    assert "hand_guiding" not in gain_sets.comparable(iiwa(), Q0)
    assert "hand guiding" not in gain_sets.note(gain_sets.OMEGA, None)
    with pytest.raises(SystemExit):
        cli.parser().parse_args(["tracking", "--law", "hand_guiding"])
