"""The bridge's Coulomb and viscous friction per joint, measured in PyBullet against the
model the controller's friction compensation assumes (f_c·sign(q̇) + f_v·q̇)."""

# What the simulated joints need is measured directly: the torque to start moving
# (breakaway) and the torque to keep moving at a steady speed; the compensation's
# tanh(v/ε) is sign(v) for |v| ≫ ε.

from __future__ import annotations

import numpy as np

from jointctl_ros.core.model import RobotModel
from jointctl_ros.core.robots import urdf_path
from sim_bridge.simulator import Simulator

#: two coaxial joints of the iiwa with every other joint locked at 0 (the arm straight
#: up): g = 0 and B constant, so the torques to move them are friction alone
JOINTS = ["lbr_iiwa_joint_1", "lbr_iiwa_joint_7"]


def steady_speed(sim: Simulator, tau: np.ndarray, seconds: float) -> np.ndarray:
    for _ in range(round(seconds / sim.time_step)):
        sim.step(tau)
    return sim.state()[1]


def test_straight_arm_needs_no_torque_but_friction() -> None:
    model = RobotModel.from_urdf(urdf_path("iiwa"), JOINTS)
    q = np.array([0.3, -0.4])
    np.testing.assert_allclose(model.g(q), 0.0, atol=1e-12)
    np.testing.assert_allclose(model.B(q), model.B(np.zeros(2)), atol=1e-12)


def test_breakaway_torque_is_the_coulomb_friction_of_each_joint() -> None:
    """Below f_i a joint does not move, above it it accelerates by (τ − f_i)/B."""
    friction = [0.8, 0.2]
    with Simulator(urdf_path("iiwa"), JOINTS, joint_friction=friction) as sim:
        b = np.diag(RobotModel.from_urdf(urdf_path("iiwa"), JOINTS).B(np.zeros(2)))
        for i in range(2):
            push = np.zeros(2)
            push[i] = 0.97 * friction[i]
            sim.reset()
            q_before = sim.state()[0]
            steady_speed(sim, push, 0.3)
            # Only the pushed joint: the constraint solver leaves the coupled, unpushed one
            # creeping at ~1e-4 rad/s (it solves the stiction of both iteratively).
            assert abs(sim.state()[0][i] - q_before[i]) < 1e-9, f"joint {i} slipped"
        # Above f: q̇(T) = (τ − f)·T / B_eff. Joint 1 turns joint 7 (held by stiction)
        # with it, so B_eff = B_11; joint 7 alone turns the last link, B_eff = B_77.
        for i, scale in ((0, 1.5), (1, 1.2)):
            sim.reset()
            tau = np.zeros(2)
            tau[i] = scale * friction[i]
            speed = steady_speed(sim, tau, 0.1)
            np.testing.assert_allclose(speed[i], (tau[i] - friction[i]) * 0.1 / b[i], rtol=0.02)


def test_steady_speed_torque_is_coulomb_plus_viscous_per_joint() -> None:
    """At a steady speed τ = f_c,i + f_v,i·q̇_i: the compensation's model at |v| ≫ ε; the
    two joints' values differ, so a mix-up of the per-joint vectors would show."""
    coulomb, viscous = np.array([0.6, 0.1]), np.array([0.4, 0.05])
    fc, fv = coulomb.tolist(), viscous.tolist()
    with Simulator(urdf_path("iiwa"), JOINTS, joint_friction=fc, joint_damping=fv) as sim:
        # The bridge's viscous torque is f_v/(1 + f_v·Δt/B_ii)·q̇ (kept stable on a light
        # link, docs/bridge.md): 5 % below f_v on the iiwa's last link at these values.
        b = np.diag(sim.mass_matrix(np.zeros(2)))
        effective = viscous / (1.0 + viscous * sim.time_step / b)
        assert effective[1] < 0.96 * viscous[1]
        # ~1 rad/s each; 2 s is > 9 time constants B_ii/f_v,i and stays inside the limits
        for i, tau_i in ((0, 1.0), (1, 0.15)):
            sim.reset()
            tau = np.zeros(2)
            tau[i] = tau_i
            speed = steady_speed(sim, tau, 2.0)
            expected = (tau_i - coulomb[i]) / effective[i]
            print(f"{JOINTS[i]}: τ {tau_i} Nm -> {speed[i]:.5f} rad/s, model {expected:.5f}")
            np.testing.assert_allclose(speed[i], expected, rtol=2e-3)
            assert abs(speed[1 - i]) < 1e-3 * abs(expected)
