"""The bounded integral term (jointctl_ros.core.integral) on a single-joint arm in closed loop."""

from __future__ import annotations

import numpy as np
import pytest

from jointctl_ros.core.config import load
from jointctl_ros.core.controller import Controller
from jointctl_ros.core.exceptions import ConfigError
from jointctl_ros.core.safety import TorqueFilter
from jointctl_ros.core.trajectory import JointTrajectory, TrajectoryPoint

# One revolute joint about the vertical axis, its centre of mass on the axis: no gravity
# torque, inertia B = 0.5 kg·m², so a constant load L leaves PD the offset L/k_P.
URDF = """<robot name="one">
  <link name="base"/>
  <link name="arm">
    <inertial><origin xyz="0 0 0"/><mass value="1"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.5"/></inertial>
  </link>
  <joint name="j" type="revolute">
    <parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="50" velocity="10"/>
  </joint>
</robot>"""
B, KP, KD, KI = 0.5, 50.0, 10.0, 100.0
DT = 1e-3


def make(**params: object) -> Controller:
    config, model = load(
        {
            "robot_description": URDF,
            "law": "pd_gravity",
            "pd_gravity.kp": KP,
            "pd_gravity.kd": KD,
            "max_torque_rate": float("inf"),
            "integral.enabled": True,
            "integral.gain": KI,
            "integral.limit": 10.0,
            **params,
        }
    )
    return Controller(config, model)


class Arm:
    """B q̈ = τ + L, the torque held over each step (exact integration of the step)."""

    def __init__(self, c: Controller, load: float) -> None:
        self.c, self.load = c, load
        self.q, self.dq, self.k = 0.0, 0.0, 0
        self.tau_i: list[float] = []
        self.saturated: list[bool] = []

    def run(self, steps: int) -> np.ndarray:
        errors = []
        for _ in range(steps):
            t = self.k * DT
            command = self.c.update(t, np.array([self.q]), np.array([self.dq]), wall_time=t)
            assert command is not None
            tau = float(command[0])
            self.saturated.append(bool(self.c.filter.saturated[0]))
            integral = self.c.integral
            self.tau_i.append(0.0 if integral is None else float(integral.torque[0]))
            errors.append(float(self.c.e[0]))
            a = (tau + self.load) / B
            self.q += self.dq * DT + 0.5 * a * DT * DT
            self.dq += a * DT
            self.k += 1
        return np.array(errors)


def closed_form(load: float, t: np.ndarray) -> np.ndarray:
    """e(t) of B ë = −(k_P e + k_D ė + k_i ∫e + L), from rest at e = 0: x = [∫e, e, ė]."""
    a = np.array([[0, 1, 0], [0, 0, 1], [-KI / B, -KP / B, -KD / B]])
    b = np.array([0, 0, -load / B])
    x_inf = np.linalg.solve(a, -b)  # the equilibrium: ∫e = −L/k_i, e = ė = 0
    values, vectors = np.linalg.eig(a)
    coeffs = np.linalg.solve(vectors, -x_inf)
    x = (vectors @ (coeffs[:, None] * np.exp(np.outer(values, t)))).real + x_inf[:, None]
    return x[1]


def test_a_constant_load_offset_decays_to_zero_as_the_closed_form_says() -> None:
    load = 4.0
    arm = Arm(make(), load)
    e = arm.run(6000)
    t = np.arange(e.size) * DT
    expected = closed_form(load, t)
    assert np.abs(expected).max() > 0.05  # the load really bent the joint
    assert np.abs(e - expected).max() < 0.01 * np.abs(expected).max()
    assert abs(e[-1]) < 1e-4
    assert arm.tau_i[-1] == pytest.approx(-load, rel=1e-3)


def test_without_the_term_the_offset_stays_at_load_over_kp() -> None:
    arm = Arm(make(**{"integral.enabled": False}), 4.0)
    e = arm.run(3000)
    assert e[-1] == pytest.approx(-4.0 / KP, rel=1e-3)


def test_the_bound_clamps_the_integral_torque_and_the_offset_that_remains() -> None:
    arm = Arm(make(**{"integral.limit": 1.0}), 4.0)
    e = arm.run(5000)
    assert max(abs(x) for x in arm.tau_i) == 1.0
    assert e[-1] == pytest.approx(-(4.0 - 1.0) / KP, rel=1e-3)


def test_while_the_filter_saturates_the_integral_is_frozen() -> None:
    c = make(torque_limits=5.0, max_tracking_error=float("inf"))
    arm = Arm(c, 3.0)
    arm.run(10)
    # A fast 1 rad move needs far more than 5 Nm: the command saturates for a while.
    c.set_trajectory(JointTrajectory(c.joint_names, (TrajectoryPoint(0.15, (1.0,), (0.0,)),)))
    arm.run(4000)
    saturated = np.array(arm.saturated)
    tau_i = np.array(arm.tau_i)
    assert saturated[20:200].sum() > 50
    frozen = np.flatnonzero(saturated[:-1]) + 1  # the cycles after a saturated one
    np.testing.assert_array_equal(tau_i[frozen], tau_i[frozen - 1])
    assert np.abs(tau_i).max() <= 10.0
    assert abs(tau_i[-1] + 3.0) < 1e-2  # it still finds the load once free


def test_reset_on_goal_hold_law_switch_fault_clear_and_restart() -> None:
    c = make()
    arm = Arm(c, 4.0)

    def loaded() -> None:
        arm.run(300)
        assert c.integral is not None and abs(c.integral.torque[0]) > 0.1

    def zero() -> None:
        assert c.integral is not None and c.integral.torque[0] == 0.0

    loaded()
    c.set_trajectory(JointTrajectory(c.joint_names, (TrajectoryPoint(0.5, (arm.q,), (0.0,)),)))
    zero()
    loaded()
    c.hold()
    zero()
    loaded()
    c.apply_config(c.config.with_changes({"law": "inverse_dynamics"}, c.model))
    zero()
    loaded()
    c.apply_config(c.config.with_changes({"integral.gain": 50.0}, c.model))  # same law: kept
    assert c.integral is not None and abs(c.integral.torque[0]) > 0.1
    c.monitor.fault = True
    c.hold()  # clears the fault
    zero()
    loaded()
    c.check_stale(now_wall=(arm.k + 10_000) * DT)
    arm.run(1)  # the next state restarts the stream
    assert c.integral is not None and abs(c.integral.torque[0]) < KI * 0.1 * DT


def test_switching_on_and_off_at_runtime_stays_within_the_rate_limit() -> None:
    rate = 100.0
    c = make(max_torque_rate=rate, **{"integral.enabled": False})
    arm = Arm(c, 4.0)
    commands = []
    arm.run(500)
    for changes in ({"integral.enabled": True}, {"integral.enabled": False}):
        c.apply_config(c.config.with_changes(changes, c.model))
        for _ in range(800):
            arm.run(1)
            commands.append(c.command[0])
    assert np.abs(np.diff(commands)).max() <= rate * DT + 1e-9


def test_off_by_default_and_a_gain_beyond_routh_is_refused() -> None:
    config, _model = load({"robot_description": URDF})
    assert config.integral is None
    with pytest.raises(ConfigError, match=r"integral.gain: .* k_i must be < k·d·B_ii"):
        make(**{"integral.gain": 2000.0})
    with pytest.raises(ConfigError, match=r"integral\.limit: entry 0 must be > 0"):
        make(**{"integral.limit": 0.0})


def test_the_saturated_view_names_the_joints_the_filter_changed() -> None:
    filt = TorqueFilter([10.0, 10.0, 10.0], max_torque_rate=1000.0)
    assert not filt.saturated.any()
    filt.apply(np.array([1.0, 20.0, -3.0]), 0.0)
    np.testing.assert_array_equal(filt.saturated, [False, True, False])
    filt.apply(np.array([1.5, 0.0, -3.0]), 1e-3)  # the rate allows 1 Nm per step
    np.testing.assert_array_equal(filt.saturated, [False, True, False])
    with pytest.raises(ValueError):
        filt.saturated[0] = True
