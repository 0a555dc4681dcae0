"""The robot registry: one record per robot, read by both nodes, bringup and the
experiments; a third robot added by one record file (test.support.third_robot)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from jointctl_ros.apps.bringup import BringupError, resolve_config
from jointctl_ros.core import robot_params, robots
from jointctl_ros.core.config import load
from jointctl_ros.core.controller import Controller
from jointctl_ros.core.exceptions import ConfigError, ModelError
from jointctl_ros.core.laws import LAWS, make_law, tracking_laws
from jointctl_ros.core.trajectory import JointTrajectory, TrajectoryPoint
from jointctl_ros.experiments.context import ExperimentContext
from jointctl_ros.experiments.params import load_params
from jointctl_ros.experiments.scenarios import (
    common,
    damping,
    gain_sets,
    mismatch,
    regulation,
    tracking,
)
from sim_bridge.config import BridgeConfig
from sim_bridge.simulator import Simulator
from test.support.third_robot import RECORD as XARM6
from test.support.third_robot import add_robot, write_urdf

DT = 0.001


@pytest.fixture
def robots_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An extra folder of robot records, searched before the package's, with the xArm's
    URDF in it."""
    folder = tmp_path / "robots"
    folder.mkdir()
    monkeypatch.setenv(robots.ROBOTS_PATH_ENV, str(folder))
    monkeypatch.setenv("JOINTCTL_LOG_DIR", str(tmp_path / "scratch"))
    write_urdf(folder)
    return folder


@pytest.fixture
def xarm6(robots_dir: Path) -> robots.RobotRecord:
    add_robot(robots_dir)
    return robots.robot("xarm6")


def sections(path: Path) -> tuple[dict[str, object], dict[str, object]]:
    doc = yaml.safe_load(path.read_text())
    return (
        doc["sim_bridge"]["ros__parameters"],
        doc["joint_space_controller"]["ros__parameters"],
    )


# ---------------------------------------------------------------------- the shipped records
@pytest.mark.parametrize("name", ["iiwa", "panda"])
def test_a_shipped_record_agrees_with_its_urdf_and_its_params_file(name: str) -> None:
    record = robots.robot(name)
    model = robot_params.record_model(record)  # joints, home limits, end-effector link
    assert model.joint_names == record.joints
    config_dir = robots.config_dir()
    assert config_dir is not None and record.params == config_dir / f"{name}.yaml"
    bridge, controller = sections(record.params)
    for section in (bridge, controller):
        assert section["urdf_path"] == name and section["joints"] == list(record.joints)
    # Both nodes take the record's locked joints by default: the same welded model.
    locked = dict(BridgeConfig.from_params(bridge).locked_positions)
    config, _ = load(controller)
    assert locked == dict(config.locked_positions) == record.locked_positions


def test_the_panda_fingers_are_locked_where_its_record_says_in_both_nodes() -> None:
    assert robots.robot("panda").locked_positions == {
        "panda_finger_joint1": 0.02,
        "panda_finger_joint2": 0.02,
    }
    bridge = BridgeConfig.from_params({"urdf_path": "panda"})
    assert dict(bridge.locked_positions) == robots.robot("panda").locked_positions
    # A controlled finger is no longer a locked one; an explicit list replaces the record's.
    nine = [*robots.default_joints("panda"), "panda_finger_joint1"]
    config, _ = load({"urdf_path": "panda", "joints": nine})
    assert dict(config.locked_positions) == {"panda_finger_joint2": 0.02}
    config, _ = load(
        {"urdf_path": "panda", "locked_joints": ["panda_finger_joint1"], "locked_positions": [0]}
    )
    assert dict(config.locked_positions) == {"panda_finger_joint1": 0.0}


# ---------------------------------------------------------------------- unknown and bad
def test_an_unknown_robot_is_an_error_naming_the_known_ones(tmp_path: Path) -> None:
    known = "known: iiwa, panda"
    with pytest.raises(ModelError, match=known):
        robots.robot("ur5")
    with pytest.raises(ModelError, match=known):
        common.home("ur5")
    with pytest.raises(ModelError, match=known):
        ExperimentContext(tmp_path, robot="ur5", stream=None)
    with pytest.raises(ConfigError, match=r"^--robot: unknown robot 'ur5'; known: iiwa, panda"):
        load_params("ur5")
    with pytest.raises(BringupError, match=r"no such params file \(ur5\) nor a known robot"):
        resolve_config("ur5")
    with pytest.raises(ConfigError, match=r"^urdf_path: must be an existing URDF file or one of"):
        BridgeConfig.from_params({"urdf_path": "ur5"})


@pytest.mark.parametrize(
    ("text", "field", "rule"),
    [
        (XARM6.replace("end_effector: link6\n", ""), "end_effector", "is required"),
        (XARM6 + "gains: {}\n", "gains", "is not a field of a robot record"),
        (XARM6.replace("home: [0.0, ", "home: ["), "home", "one finite number per joint (6)"),
        (XARM6.replace("joint6]", "joint5]"), "joints", "no joint may be listed twice"),
        (XARM6 + "locked: {joint6: 0.0}\n", "locked", "cannot be controlled and locked"),
        (XARM6.replace("{file:", "{package:"), "urdf", "must be {pybullet_data"),
        (XARM6.replace("xarm6.urdf", "xarm7.urdf"), "urdf", "must name an existing file"),
        (XARM6.replace("file: xarm6.urdf", "pybullet_data: ../x.urdf"), "urdf", "stay inside"),
        (XARM6 + "params: xarm6_params.yaml\n", "params", "must name an existing file"),
    ],
)
def test_a_bad_record_names_its_file_field_and_rule(
    robots_dir: Path, text: str, field: str, rule: str
) -> None:
    path = robots_dir / "xarm6.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        robots.robot_names()
    assert info.value.parameter == f"{path.resolve()}: {field}"
    assert rule in info.value.rule


def test_a_record_the_urdf_contradicts_is_refused_naming_the_field(robots_dir: Path) -> None:
    (robots_dir / "xarm6.yaml").write_text(XARM6.replace("-0.8, 0.0, 1.1", "0.8, 0.0, 1.1"))
    with pytest.raises(ConfigError, match=r"xarm6\.yaml: home: joint3 must be within its URDF"):
        robot_params.record_model(robots.robot("xarm6"))
    (robots_dir / "xarm6.yaml").write_text(XARM6.replace("link6", "gripper"))
    with pytest.raises(ConfigError, match=r"xarm6\.yaml: end_effector: must be a link"):
        robot_params.record_model(robots.robot("xarm6"))


def test_a_urdf_with_an_inertia_no_rigid_body_has_is_refused_naming_the_joint(
    robots_dir: Path,
) -> None:
    """pybullet_data's own xArm URDF: link2's principal moments 0.003058 + 0.02364 <
    0.0269 kg·m²; PyBullet would simulate that link without rotational inertia."""
    text = XARM6.replace("{file: xarm6.urdf}", "{pybullet_data: xarm/xarm6_robot.urdf}")
    (robots_dir / "xarm6.yaml").write_text(text)
    with pytest.raises(ConfigError, match=r"xarm6\.yaml: urdf: the body moved by joint2 has"):
        robot_params.record_model(robots.robot("xarm6"))


def test_a_robot_defined_twice_names_both_files(robots_dir: Path) -> None:
    shipped = robots.robot("iiwa").source
    (robots_dir / "iiwa.yaml").write_text(XARM6)
    with pytest.raises(ConfigError) as info:
        robots.robot_names()
    assert info.value.parameter == str(shipped)
    assert f"already defined in {(robots_dir / 'iiwa.yaml').resolve()}" in info.value.rule


# ---------------------------------------------------------------------- a third robot
def test_a_third_robot_is_one_file(xarm6: robots.RobotRecord, tmp_path: Path) -> None:
    assert robots.robot_names() == ("xarm6", "iiwa", "panda")
    # bringup: the record names no params file, so one is written from the record.
    path = resolve_config("xarm6")
    bridge_params, controller_params = sections(path)
    assert bridge_params["urdf_path"] == controller_params["urdf_path"] == "xarm6"
    assert bridge_params["initial_positions"] == list(xarm6.home)
    bridge = BridgeConfig.from_params(bridge_params)
    for law in LAWS:  # the gains computed at home are accepted for every law
        config, model = load({**controller_params, "law": law})
    assert bridge.joints == config.joints == xarm6.joints and model.n == 6
    # The experiments look the robot up in the same registry.
    ctx = ExperimentContext(tmp_path / "out", robot="xarm6", stream=None)
    assert ctx.end_effector == "link6" and ctx.joint_names == xarm6.joints
    np.testing.assert_array_equal(ctx.home, xarm6.home)
    np.testing.assert_array_equal(common.home("xarm6"), xarm6.home)
    assert ctx.base_params.bridge["initial_positions"] == list(xarm6.home)
    # Its inertias and limits load alike in pinocchio and in PyBullet.
    home = np.array(xarm6.home)
    with Simulator(**bridge.simulator_kwargs()) as sim:
        np.testing.assert_allclose(sim.mass_matrix(home), model.B(home), rtol=0, atol=1e-6)
        np.testing.assert_allclose(sim.effort_limit, model.effort_limit)
        np.testing.assert_allclose(sim.effort_limit, [50, 50, 32, 32, 32, 20])
    assert model.B(home)[5, 5] < 1e-4  # the light wrist the computed gains must respect


@pytest.mark.parametrize("law", tracking_laws())  # hand guiding follows no move
def test_the_third_robot_tracks_a_move_in_pybullet_with_the_gains_from_its_record(
    xarm6: robots.RobotRecord, law: str
) -> None:
    bridge_params, controller_params = robot_params.node_params(xarm6)
    bridge = BridgeConfig.from_params(bridge_params)
    config, model = load({**controller_params, "law": law})
    controller = Controller(config, model)
    target = tuple(x + 0.1 for x in xarm6.home)
    worst = 0.0
    with Simulator(**bridge.simulator_kwargs()) as sim:
        for k in range(1500):
            q, dq, _ = sim.state()
            if k == 10:
                controller.set_trajectory(
                    JointTrajectory(model.joint_names, (TrajectoryPoint(0.8, target, (0.0,) * 6),))
                )
            tau = controller.update(k * DT, q, dq)
            assert tau is not None and controller.state == "running", controller.fault_reason
            sim.step(tau)
            worst = max(worst, float(np.abs(controller.e).max()))
        q, _, _ = sim.state()
    assert worst < 0.05, f"{law}: max tracking error {worst:.3g} rad"
    assert np.abs(q - np.array(target)).max() < 0.01, f"{law}: did not arrive"


def test_the_scenarios_plan_their_motions_gains_and_goals_for_the_third_robot(
    xarm6: robots.RobotRecord, tmp_path: Path
) -> None:
    ctx = ExperimentContext(tmp_path / "out", robot="xarm6", stream=None)
    model, q_d = ctx.model, common.home("xarm6")

    def inside(q: np.ndarray) -> bool:
        return bool(np.all(q > model.position_lower) and np.all(q < model.position_upper))

    # The goals: the step responses start off home on every joint, inside the limits.
    starts = [*regulation.start_poses(ctx, q_d), damping.start_pose(ctx, q_d)]
    assert len(starts) == len(regulation.OFFSETS) + 1
    for q0 in starts:
        assert q0.shape == (6,) and inside(q0) and np.all(q0 != q_d), q0
    # xArm joint3 has 0.99 rad above home: the sine's 2A = 0.6 rad is bounded to half that.
    amplitude = tracking.amplitude(model, q_d)
    assert amplitude[2] == pytest.approx(common.ROOM * (model.position_upper[2] - q_d[2]) / 2)
    np.testing.assert_array_equal(np.delete(amplitude, 2), [0.3, 0.25, 0.25, 0.3, 0.25])
    # The motions: every trajectory passes the controller's checks and stays inside.
    builders = tracking.trajectories(ctx, q_d)
    assert len(builders) == 2
    for build in builders.values():
        traj = build(1.0)
        t = np.arange(1.0, 1.0 + traj.points[-1].time_from_start, DT)
        q_ref = common.expected_reference(model, traj, q_d, t)
        assert q_ref.shape == (t.size, 6) and all(inside(q) for q in q_ref)
    # The gains: every law's preset at home gives the scenarios' (ω, ζ).
    for law, gains in gain_sets.comparable(model, q_d).items():
        make_law(law, model, gains)
        omega, zeta = gain_sets.omega_zeta(model, q_d, law, gains)
        assert (omega, zeta) == pytest.approx((gain_sets.OMEGA, gain_sets.ZETA)), law
    # The mismatch conditions: the bridge takes each one for six joints.
    for cond in mismatch.CONDITIONS:
        params = ctx.base_params.with_bridge(initial_positions=list(q_d), **cond.for_joints(6))
        bridge = BridgeConfig.from_params(params.bridge)
        assert len(bridge.joint_friction) in (0, 6), cond.label


@pytest.mark.parametrize("name", ["iiwa", "panda"])
def test_the_scenarios_keep_their_motions_on_the_7_joint_arms(name: str, tmp_path: Path) -> None:
    """The values docs/experiments.md's runs used: no limit bound binds on these arms."""
    ctx = ExperimentContext(tmp_path / "out", robot=name, stream=None)
    q_d = common.home(name)
    np.testing.assert_array_equal(
        tracking.amplitude(ctx.model, q_d), [0.3, 0.25, 0.3, 0.25, 0.3, 0.25, 0.3]
    )
    np.testing.assert_array_equal(
        tracking.via_offsets(ctx.model, q_d),
        [
            [0.3, 0.2, -0.2, 0.3, 0.3, -0.3, 0.4],
            [-0.2, 0.35, 0.2, -0.1, -0.3, 0.2, -0.3],
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ],
    )
    offsets = [
        [0.2, -0.2, 0.2, -0.2, 0.2, -0.2, 0.2],
        [-0.3, 0.25, -0.2, 0.3, -0.3, 0.25, -0.3],
        [0.1, 0.3, -0.1, 0.15, 0.3, -0.2, 0.1],
    ]
    starts = regulation.start_poses(ctx, q_d)
    np.testing.assert_array_equal(starts, [q_d + np.array(d) for d in offsets])
    np.testing.assert_array_equal(damping.start_pose(ctx, q_d), q_d + np.array(offsets[0]))
    friction = next(c for c in mismatch.CONDITIONS if c.label == "friction").for_joints(7)
    assert friction == {"joint_friction": [1.0, 1.0, 0.5, 0.5, 0.2, 0.2, 0.1]}


# ---------------------------------------------------------------------- one name per concept
@pytest.mark.parametrize(
    ("old", "new", "value"),
    [
        ("locked_joint_names", "locked_joints", ["panda_finger_joint1"]),
        ("locked_joint_positions", "locked_positions", [0.02]),
    ],
)
def test_the_old_locked_joint_names_are_refused_naming_the_new_ones(
    old: str, new: str, value: list[object]
) -> None:
    for build in (load, BridgeConfig.from_params):
        with pytest.raises(ConfigError) as info:
            build({"urdf_path": "panda", old: value})
        assert info.value.parameter == old
        both = "both nodes take locked_joints and locked_positions"
        assert info.value.rule == f"was renamed {new} ({both})"
