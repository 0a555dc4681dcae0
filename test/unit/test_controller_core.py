"""The ROS-free controller pipeline (jointctl_ros.core.controller), its config and converters."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg
from trajectory_msgs.msg import JointTrajectoryPoint

from jointctl_ros.core.config import PARAMETERS, load, usage
from jointctl_ros.core.controller import Controller
from jointctl_ros.core.exceptions import ConfigError, TrajectoryError
from jointctl_ros.core.laws import make_law
from jointctl_ros.core.trajectory import JointTrajectory, TrajectoryPoint
from jointctl_ros.paths import SOURCE_ROOT as REPO
from jointctl_ros.ros.messages import trajectory_to_msg
from test.support.loop import trajectory_from_msg
from test.support.names import PD_GAINS

# References are independent of the pipeline: g(q) from the model, the fault torque formula,
# a second controller that never switched, and a semi-implicit Euler closed loop on
# pinocchio's forward dynamics for the shipped gains.

Q0 = np.array([0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0])
DT = 1e-3


def step(c: Controller, t: float, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """One cycle that must produce a command."""
    command = c.update(t, q, dq)
    assert command is not None, f"no command at t = {t} s (state {c.state})"
    return command


def make(**params: object) -> Controller:
    config, model = load({"law": "pd_gravity", **PD_GAINS, **params})
    return Controller(config, model)


def move(c: Controller, offset: float, duration: float) -> JointTrajectory:
    target = tuple(float(x) + offset for x in c.q)
    return JointTrajectory(c.joint_names, (TrajectoryPoint(duration, target, (0.0,) * c.n),))


# ---------------------------------------------------------------------- startup, stamps
def test_startup_holds_the_measured_position_with_gravity_torque() -> None:
    c = make()
    q = Q0 + 0.05
    command = c.update(0.0, q, np.zeros(7))
    assert command is not None
    np.testing.assert_allclose(command, c.model.g(q), atol=1e-9)
    np.testing.assert_allclose(c.ref.q, q)
    assert c.state == "running"
    # Still g(q) while nothing moves: no jump after the first command either.
    for k in range(1, 5):
        np.testing.assert_allclose(step(c, k * DT, q, np.zeros(7)), c.model.g(q), atol=1e-9)


def test_first_command_is_gravity_even_when_the_arm_moves() -> None:
    c = make()
    command = c.update(0.0, Q0, np.full(7, 0.5))
    assert command is not None
    np.testing.assert_allclose(command, c.model.g(Q0), atol=1e-9)


def test_one_command_per_state_and_repeated_or_old_stamps_are_refused() -> None:
    c = make()
    for k in range(10):
        assert c.update(k * DT, Q0, np.zeros(7)) is not None
    assert c.commands == 10
    assert c.update(9 * DT, Q0, np.zeros(7)) is None
    assert "repeated" in c.last_rejection
    assert c.update(5 * DT, Q0, np.zeros(7)) is None
    assert "out of order" in c.last_rejection
    assert (c.commands, c.rejected_states) == (10, 2)
    assert c.update(10 * DT, Q0, np.zeros(7)) is not None


def test_a_state_stamped_too_far_ahead_is_refused_and_keeps_the_newest_state() -> None:
    """A state's lead (stamp − arrival) may exceed the largest lead of the recent accepted
    states by max_state_future (0.1 s by default)."""
    c = make(max_tracking_error=float("inf"))
    for k in range(5):
        assert c.update(k * DT, Q0, np.zeros(7), wall_time=50.0 + k * DT) is not None
    last = c.last_stamp
    assert c.update(1000.0, Q0 + 0.3, np.zeros(7), wall_time=50.0045) is None
    assert "max_state_future 0.1 s in the future" in c.last_rejection
    assert "refused, the newest state is kept" in c.last_rejection
    assert (c.last_stamp, c.commands, c.rejected_states) == (last, 5, 1)
    # The real states go on from where they were; the reference was never at Q0 + 0.3.
    for k in range(5, 10):
        command = c.update(k * DT, Q0, np.zeros(7), wall_time=50.0 + k * DT)
        assert command is not None
        np.testing.assert_allclose(command, c.model.g(Q0), atol=1e-9)
    # Within the tolerance: accepted; and the allowed lead grows with the wall time.
    assert c.update(0.009 + 0.09, Q0, np.zeros(7), wall_time=50.0095) is not None
    assert c.update(0.099 + 0.2, Q0, np.zeros(7), wall_time=50.0095 + 0.15) is not None
    assert c.update(0.299 + 0.3, Q0, np.zeros(7), wall_time=50.16) is None
    # After a stale spell (a restarted driver) any stamp starts afresh.
    assert c.check_stale(60.0)
    assert c.update(5000.0, Q0, np.zeros(7), wall_time=60.001) is not None


def test_fresh_states_after_a_delayed_one_are_not_taken_for_future_ones() -> None:
    """A driver that stalls 0.3 s and then flushes its queue: the controller answers a
    state that arrived 0.3 s late, and the fresh states after it (0.3 s further on in
    stamp than in arrival) are still accepted: the check compares with the least
    delayed recent state, not with the newest one."""
    c = make(max_tracking_error=float("inf"))
    for k in range(100):
        assert c.update(k * DT, Q0, np.zeros(7), wall_time=50.0 + k * DT) is not None
    # Stamped 0.1 s, arriving 0.3 s late; then on time again.
    assert c.update(0.1, Q0, np.zeros(7), wall_time=50.4) is not None
    for k in range(401, 500):
        assert c.update(k * DT, Q0, np.zeros(7), wall_time=50.0 + k * DT) is not None, k
    assert c.rejected_states == 0
    # A stamp 1000 s ahead is still refused.
    assert c.update(1000.0, Q0, np.zeros(7), wall_time=50.5) is None


def test_the_nodes_cycle_on_the_checked_state_array_matches_update() -> None:
    """update_state (the node's cycle: [q; q̇] as the decoder checked it) gives the same
    commands as update and still refuses a stamp that does not advance."""
    plain, node_cycle = make(), make()
    rng = np.random.default_rng(3)
    for k in range(20):
        q, dq = Q0 + 0.01 * rng.standard_normal(7), 0.1 * rng.standard_normal(7)
        expected = step(plain, k * DT, q, dq).copy()
        got = node_cycle.update_state(k * DT, np.concatenate([q, dq]))
        assert got is not None
        np.testing.assert_array_equal(got, expected)
    assert node_cycle.update_state(19 * DT, np.concatenate([Q0, np.zeros(7)])) is None
    assert "repeated" in node_cycle.last_rejection
    assert node_cycle.update_state(math.nan, np.concatenate([Q0, np.zeros(7)])) is None
    assert "not finite" in node_cycle.last_rejection


def test_non_finite_or_misshaped_state_is_refused_naming_the_joint() -> None:
    c = make()
    q = Q0.copy()
    q[3] = np.nan
    assert c.update(0.0, q, np.zeros(7)) is None
    assert "lbr_iiwa_joint_4" in c.last_rejection
    dq = np.zeros(7)
    dq[6] = np.inf
    assert c.update(0.0, Q0, dq) is None
    assert "velocity" in c.last_rejection and "lbr_iiwa_joint_7" in c.last_rejection
    assert c.update(0.0, Q0[:5], np.zeros(5)) is None
    assert c.state == "waiting" and c.rejected_states == 3


def test_gravity_compensated_by_driver_leaves_g_out() -> None:
    c = make(gravity_compensated_by_driver=True, max_torque_rate=float("inf"))
    command = c.update(0.0, Q0, np.zeros(7))
    assert command is not None
    np.testing.assert_allclose(command, 0.0, atol=1e-12)
    # A position error gives the pure PD torque, no g(q).
    q = Q0.copy()
    q[0] -= 0.01
    kp = c.law.gains()["kp"]
    expected = kp * (Q0 - q)
    np.testing.assert_allclose(step(c, DT, q, np.zeros(7)), expected, atol=1e-9)


# ---------------------------------------------------------------------- law changes
def test_law_switch_keeps_the_reference_continuous() -> None:
    a, b = make(), make()
    for c in (a, b):
        c.update(0.0, Q0, np.zeros(7))
        c.set_trajectory(move(c, 0.2, 1.0))
    for k in range(1, 400):
        if k == 200:
            a.switch_law("inverse_dynamics")
        for c in (a, b):
            c.update(k * DT, Q0, np.zeros(7))
        # The same sampler: the reference is exactly that of the controller that stayed.
        np.testing.assert_array_equal(a.ref.q, b.ref.q)
        np.testing.assert_array_equal(a.ref.dq, b.ref.dq)
    assert a.law.name == "inverse_dynamics"


def test_runtime_gain_change_is_validated_and_refusal_changes_nothing() -> None:
    c = make(max_torque_rate=float("inf"))
    c.update(0.0, Q0, np.zeros(7))
    law = c.law
    with pytest.raises(ConfigError, match=r"pd_gravity\.kp: entry 0 must be > 0"):
        c.set_gains({"kp": [-1.0] + [1.0] * 6})
    with pytest.raises(ConfigError, match="law"):
        c.switch_law("bang_bang")
    assert c.law is law
    c.set_gains({"kp": 50.0})
    q = Q0.copy()
    q[1] += 0.01
    expected = c.model.g(q) + 50.0 * (Q0 - q)
    np.testing.assert_allclose(step(c, DT, q, np.zeros(7)), expected, atol=1e-9)


def test_runtime_config_changes_are_validated_against_the_rules() -> None:
    config, model = load({"law": "pd_gravity", **PD_GAINS})
    new = config.with_changes({"law": "impedance", "impedance.stiffness": 80.0}, model)
    assert new.law == "impedance"
    np.testing.assert_allclose(new.gains["impedance"]["stiffness"], 80.0)
    assert config.law == "pd_gravity"  # frozen: the old config is untouched
    with pytest.raises(ConfigError, match="restart"):
        config.with_changes({"joints": ["lbr_iiwa_joint_1"]}, model)
    with pytest.raises(ConfigError, match=r"inverse_dynamics\.omega"):
        config.with_changes({"inverse_dynamics.omega": 0.0}, model)
    with pytest.raises(ConfigError, match="torque_limits: may only lower"):
        config.with_changes({"torque_limits": 301.0}, model)


def test_apply_config_keeps_the_rate_limit_across_the_change() -> None:
    c = make(max_torque_rate=100.0)
    c.update(0.0, Q0, np.zeros(7))
    before = c.command.copy()
    # Much stiffer gains and a position error: the filter still allows 100 Nm/s only.
    c.apply_config(c.config.with_changes({"pd_gravity.kp": 1000.0}, c.model))
    q = Q0 + 0.05
    command = c.update(DT, q, np.zeros(7))
    assert command is not None
    assert np.all(np.abs(command - before) <= 100.0 * DT + 1e-12)


# ---------------------------------------------------------------------- faults
def test_fault_holds_with_damping_until_hold_or_a_new_trajectory() -> None:
    c = make(max_tracking_error=0.1, fault_damping=1.5, max_torque_rate=float("inf"))
    c.update(0.0, Q0, np.zeros(7))
    q, dq = Q0.copy(), np.full(7, 0.3)
    q[2] += 0.15  # beyond 0.1 rad
    command = step(c, DT, q, dq)
    assert c.state == "fault" and "lbr_iiwa_joint_3" in c.fault_reason
    np.testing.assert_allclose(command, c.model.g(q) - 1.5 * dq, atol=1e-9)
    # Latched, even when the error is gone.
    np.testing.assert_allclose(step(c, 2 * DT, Q0, dq), c.model.g(Q0) - 1.5 * dq, atol=1e-9)
    assert c.state == "fault"
    # An invalid trajectory does not clear it.
    bad = JointTrajectory(("nope",), (TrajectoryPoint(1.0, (0.0,)),))
    with pytest.raises(TrajectoryError, match="unknown joint"):
        c.set_trajectory(bad)
    assert c.state == "fault" and c.rejected_trajectories == 1
    # hold() clears it and holds where the arm IS, not the old reference.
    c.update(3 * DT, q, np.zeros(7))
    assert "measured" in c.hold()
    np.testing.assert_allclose(step(c, 4 * DT, q, np.zeros(7)), c.model.g(q), atol=1e-9)
    assert c.state == "running"


def test_new_trajectory_clears_a_fault_and_starts_at_the_measured_position() -> None:
    c = make(max_tracking_error=0.1)
    c.update(0.0, Q0, np.zeros(7))
    q = Q0 + 0.2
    c.update(DT, q, np.zeros(7))
    assert c.state == "fault"
    c.set_trajectory(move(c, 0.1, 1.0))
    assert c.state == "running"
    c.update(2 * DT, q, np.zeros(7))
    np.testing.assert_allclose(c.ref.q, q, atol=1e-6)  # no jump back to Q0


def test_tracking_monitor_off_with_infinite_limit() -> None:
    c = make(max_tracking_error=float("inf"))
    c.update(0.0, Q0, np.zeros(7))
    c.update(DT, Q0 + 1.0, np.zeros(7))
    assert c.state == "running"


# ---------------------------------------------------------------------- staleness
def test_stale_then_resume_holds_the_new_measured_position_within_the_rate_limit() -> None:
    c = make(state_timeout=0.2, max_torque_rate=500.0)
    c.update(10.0, Q0, np.zeros(7), wall_time=100.0)
    assert not c.check_stale(100.1)
    assert c.check_stale(100.3)
    assert not c.check_stale(100.4)  # reported once
    assert c.state == "stale"
    # A restarted driver: its clock starts again at 0, the arm is elsewhere and moving.
    q, dq = Q0 + 0.3, np.full(7, 0.2)
    command = c.update(0.0, q, dq, wall_time=101.0)
    assert command is not None and c.state == "running"
    np.testing.assert_allclose(c.ref.q, q)
    assert np.all(np.abs(command - c.model.g(q)) <= 500.0 * DT + 1e-9)
    second = c.update(DT, q, dq, wall_time=101.001)
    assert second is not None
    assert np.all(np.abs(second - c.model.g(q)) <= 2 * 500.0 * DT + 1e-9)


def test_a_goal_sent_while_stale_is_refused_not_silently_dropped() -> None:
    c = make(state_timeout=0.2)
    c.update(10.0, Q0, np.zeros(7), wall_time=100.0)
    assert c.check_stale(100.3)
    goal = JointTrajectory(c.joint_names, (TrajectoryPoint(1.0, tuple(Q0 + 0.1)),))
    with pytest.raises(TrajectoryError, match=r"no current joint state \(stale\)"):
        c.set_trajectory(goal)
    assert c.rejected_trajectories == 1
    assert "stale" in c.hold()
    # Once states flow again, the same goal is accepted and runs.
    c.update(0.0, Q0, np.zeros(7), wall_time=101.0)
    c.set_trajectory(goal)
    c.update(1.0, Q0, np.zeros(7), wall_time=102.0)
    np.testing.assert_allclose(c.ref.q, Q0 + 0.1)


def test_status_counts_accepted_goals_and_says_when_each_started() -> None:
    c = make()
    assert (c.status()["accepted_trajectories"], c.status()["goal_start"]) == (0, None)
    c.update(2.0, Q0, np.zeros(7), wall_time=100.0)
    c.set_trajectory(JointTrajectory(c.joint_names, (TrajectoryPoint(1.0, tuple(Q0 + 0.1)),)))
    # stamp 0: the goal starts at the stamp of the state being handled when it arrives
    assert (c.status()["accepted_trajectories"], c.status()["goal_start"]) == (1, 2.0)
    later = JointTrajectory(c.joint_names, (TrajectoryPoint(1.0, tuple(Q0)),), start_time=2.5)
    c.set_trajectory(later)
    assert (c.status()["accepted_trajectories"], c.status()["goal_start"]) == (2, 2.5)
    with pytest.raises(TrajectoryError):
        c.set_trajectory(JointTrajectory(("no_such_joint",), (TrajectoryPoint(1.0, (0.0,)),)))
    status = c.status()
    assert (status["accepted_trajectories"], status["goal_start"]) == (2, 2.5)
    assert status["rejected_trajectories"] == 1


def test_commands_stay_finite_and_within_limits_for_wild_states() -> None:
    c = make(torque_limits=50.0)
    rng = np.random.default_rng(7)
    for k in range(200):
        command = c.update(k * DT, rng.uniform(-3, 3, 7), rng.uniform(-1e3, 1e3, 7))
        assert command is not None
        assert np.all(np.isfinite(command)) and np.all(np.abs(command) <= 50.0)


# ---------------------------------------------------------------------- config
@pytest.mark.parametrize(
    ("params", "expected"),
    [
        ({"law": "bang"}, "law: must be one of"),
        ({"pd_gravity.kd": [1.0, 2.0]}, "pd_gravity.kd: must be a scalar or a list of 7"),
        ({"joints": ["lbr_iiwa_joint_1", "elbow"]}, "joints: must give a usable robot model"),
        ({"urdf_path": "/no/such.urdf"}, "urdf_path: must be an existing URDF file"),
        ({"state_timeout": 0.0}, "state_timeout: must be > 0"),
        ({"state_decimation": -1}, "state_decimation: must be >= 0"),
        ({"fault_damping": -1.0}, "fault_damping: entry 0 must be ≥ 0"),
        ({"max_torque_rate": "fast"}, "max_torque_rate: must be a number or a list of numbers"),
        ({"locked_joints": ["panda_finger_joint1"]}, "locked_positions: needs one"),
        ({"kp": 1.0}, "kp: is not a parameter of the controller"),
    ],
)
def test_bad_config_names_parameter_and_rule(params: dict[str, object], expected: str) -> None:
    with pytest.raises(ConfigError) as info:
        load(params)
    assert expected in str(info.value)


def test_usage_lists_every_parameter() -> None:
    text = usage()
    assert all(name in text for name in PARAMETERS)


@pytest.mark.parametrize("robot", ["iiwa", "panda"])
def test_shipped_gains_are_stable_at_1khz_for_every_law(robot: str) -> None:
    """Semi-implicit Euler at 1 kHz (as PyBullet steps), zero-order-hold torque."""
    text = yaml.safe_load((REPO / "config" / f"{robot}.yaml").read_text())
    params = text["joint_space_controller"]["ros__parameters"]
    q0 = np.array(text["sim_bridge"]["ros__parameters"]["initial_positions"])
    for law in ("pd_gravity", "inverse_dynamics", "impedance"):
        config, model = load({**params, "law": law})
        c = Controller(config, model)
        q, dq, worst = q0.copy(), np.zeros(7), 0.0
        for k in range(1200):
            if k == 100:
                c.set_trajectory(move(c, 0.2, 0.8))
            tau = c.update(k * DT, q, dq)
            assert tau is not None
            worst = max(worst, float(np.abs(c.e).max()))
            dq = dq + DT * model.forward_dynamics(q, dq, tau)
            q = q + DT * dq
        assert c.state == "running", f"{robot} {law}: {c.fault_reason}"
        assert worst < 0.02, f"{robot} {law}: max tracking error {worst:.3g} rad"
        assert np.abs(q - (q0 + 0.2)).max() < 2e-3, f"{robot} {law}: did not arrive"


def test_uniform_pd_gains_would_trip_the_fault_on_the_light_iiwa_wrist() -> None:
    """Why the shipped PD gains are inertia-scaled (docs/theory.md, item 7): the config
    refuses the uniform gains, and run anyway (the law built directly) they trip the
    tracking fault on the wrist."""
    uniform = {"pd_gravity.kp": 100.0, "pd_gravity.kd": 10.0}
    with pytest.raises(ConfigError, match=r"pd_gravity\.kd: .*'lbr_iiwa_joint_7' unstable"):
        make(**uniform)
    c = make(max_tracking_error=0.3)
    c.law = make_law("pd_gravity", c.model, {"kp": 100.0, "kd": 10.0})
    q, dq = Q0.copy(), np.zeros(7)
    q[6] += 0.01
    for k in range(300):
        tau = c.update(k * DT, q, dq)
        assert tau is not None
        dq = dq + DT * c.model.forward_dynamics(q, dq, tau)
        q = q + DT * dq
    assert c.state == "fault"


# ---------------------------------------------------------------------- messages
def test_trajectory_message_conversion_keeps_times_and_fields() -> None:
    msg = JointTrajectoryMsg()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 3, 500_000_000
    msg.joint_names = ["a", "b"]
    point = JointTrajectoryPoint(positions=[0.1, 0.2], velocities=[0.0, 0.0])
    point.time_from_start.sec, point.time_from_start.nanosec = 1, 250_000_000
    msg.points = [point]
    traj = trajectory_from_msg(msg)
    assert traj.start_time == pytest.approx(3.5)
    assert traj.joint_names == ("a", "b")
    assert traj.points[0].time_from_start == pytest.approx(1.25)
    assert traj.points[0].positions == (0.1, 0.2) and traj.points[0].accelerations == ()
    back = trajectory_to_msg(traj)
    assert (back.header.stamp.sec, back.header.stamp.nanosec) == (3, 500_000_000)
    assert list(back.joint_names) == ["a", "b"]
    [p] = back.points
    assert (p.time_from_start.sec, p.time_from_start.nanosec) == (1, 250_000_000)
    assert list(p.positions) == [0.1, 0.2] and list(p.velocities) == [0.0, 0.0]
    assert trajectory_from_msg(back) == traj
