"""The dashboard's ROS-free parts: plot decimation, throttling, gain fields, mesh paths."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from jointctl_ros.core import robots
from jointctl_ros.core.meshes import resolve_mesh
from jointctl_ros.dashboard.buffers import (
    PlotBuffer,
    Throttle,
    format_number,
    parse_joint_values,
    per_joint,
)
from jointctl_ros.dashboard.meshes import load_robot, search_dirs
from jointctl_ros.dashboard.model import DashboardModel


def filled(n: int, window: float = 1e9, capacity: int = 100_000) -> PlotBuffer:
    buf = PlotBuffer(2, window, capacity)
    for k in range(n):
        t = k * 1e-3
        buf.append(t, [math.sin(7 * t), math.cos(3 * t)])
    return buf


def test_short_history_is_returned_whole_and_in_order() -> None:
    buf = filled(50)
    t, a, b = buf.decimated(400)
    assert len(t) == 50 and np.all(np.diff(t) > 0)
    np.testing.assert_allclose(a, np.sin(7 * t))
    np.testing.assert_allclose(b, np.cos(3 * t))


def test_decimation_bounds_the_length_and_keeps_every_extreme() -> None:
    buf = filled(20_000)
    t_all, a_all, _ = buf.decimated(10**6)
    a_all = a_all.copy()
    # One-sample spike, as a push gives: it must survive whatever bucket it falls in.
    spike = PlotBuffer(2, 1e9, 100_000)
    for k, (t, a) in enumerate(zip(t_all, a_all, strict=True)):
        spike.append(t, [5.0 if k == 12_345 else a, -3.0 if k == 777 else 0.0])
    t, a, b = spike.decimated(400)
    assert len(t) <= 400 and np.all(np.diff(t) >= 0)
    assert a.max() == 5.0 and b.min() == -3.0
    assert a.min() == pytest.approx(a_all.min())
    assert t[0] == t_all[0] and t[-1] == t_all[-1]


def test_window_and_capacity_drop_the_oldest_samples() -> None:
    buf = filled(5000, window=1.0)
    t, *_ = buf.decimated(10**6)
    assert t[-1] - t[0] <= 1.0 and t[-1] == pytest.approx(4.999)
    small = filled(5000, capacity=100)
    assert len(small) == 100 and small.decimated(1000)[0][0] == pytest.approx(4.9)


def test_a_clock_that_restarts_starts_the_plot_over() -> None:
    buf = filled(100)
    buf.append(0.0, [1.0, 2.0])
    assert len(buf) == 1


def test_non_finite_values_are_gaps_and_the_peak_ignores_them() -> None:
    buf = PlotBuffer(1, 10.0, 16)
    buf.append(0.0, [math.inf])
    assert buf.peak_abs() == 0.0
    buf.append(0.1, [-0.25])
    assert buf.peak_abs() == 0.25
    assert math.isnan(buf.decimated(10)[1][0])


def test_bad_shapes_and_arguments_are_refused_with_the_value() -> None:
    with pytest.raises(ValueError, match=r"expected 2 values, got shape \(3,\)"):
        filled(1).append(1.0, [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="max_points must be >= 2"):
        filled(1).decimated(1)
    with pytest.raises(ValueError, match=r"window must be a positive number of seconds \(got 0"):
        PlotBuffer(1, 0.0)


def test_throttle_allows_at_most_the_rate_and_does_not_burst() -> None:
    throttle = Throttle(30.0)
    ticks = [k * 1e-3 for k in range(1000)]  # 1 s at 1 kHz
    assert sum(throttle.ready(t) for t in ticks) == 30
    later = Throttle(10.0)
    assert later.ready(0.0) and not later.ready(0.05)
    assert later.ready(5.0) and not later.ready(5.01)  # after a stall: one, not fifty


def test_gain_fields_parse_or_name_the_joint_and_the_text() -> None:
    joints = ["j1", "j2", "j3"]
    assert parse_joint_values([" 1", "2.5", "3e2"], joints, "pd_gravity.kp") == [1.0, 2.5, 300.0]
    with pytest.raises(ValueError, match=r"pd_gravity.kp of joint 'j2': 'fast' is not a number"):
        parse_joint_values(["1", "fast", "3"], joints, "pd_gravity.kp")
    with pytest.raises(ValueError, match=r"of joint 'j3': 'nan' is not a finite number"):
        parse_joint_values(["1", "2", "nan"], joints, "x")
    # The sign is the controller's rule: its refusal, with its reason, is what is shown.
    assert parse_joint_values(["-5", "0", "1"], joints, "x") == [-5.0, 0.0, 1.0]


def test_parameter_values_become_one_value_per_joint() -> None:
    assert per_joint(20.0, 3) == [20.0] * 3
    assert per_joint([1.0], 2) == [1.0, 1.0]
    assert per_joint([1, 2], 2) == [1.0, 2.0]
    with pytest.raises(ValueError, match="expected 1 or 3 values, got 2"):
        per_joint([1.0, 2.0], 3)
    for value in (0.1, 620.4, 1e-7, 1 / 3):
        assert float(format_number(value)) == value


def test_model_normalises_torque_by_the_limits_and_snapshots_are_copies() -> None:
    model = DashboardModel(window=5.0)
    joints = ["a", "b"]
    model.set_torque_limits([10.0, 20.0])
    model.on_controller_state(1.0, joints, [0.1, 0.2], [0.0, 0.1], [0.1, 0.1], [5.0, -20.0])
    snap = model.snapshot()
    assert snap.joints == ("a", "b") and snap.version == 1
    assert snap.q is not None
    snap.q[0] = 99.0
    assert model.snapshot().q is not None and model.snapshot().q[0] == 0.0  # type: ignore[index]
    _t, ta, tb = model.plots(10)["torque"]
    assert ta[-1] == 0.5 and tb[-1] == -1.0
    assert model.error_peak() == pytest.approx(0.1)
    with pytest.raises(ValueError, match="torque limits must be positive"):
        model.set_torque_limits([10.0, 0.0])


def test_relative_and_package_mesh_names_are_found(tmp_path: Path) -> None:
    mesh = tmp_path / "meshes" / "visual" / "link1.obj"
    mesh.parent.mkdir(parents=True)
    mesh.write_text("v 0 0 0\n")
    dirs = [tmp_path]
    assert resolve_mesh("meshes/visual/link1.obj", dirs) == str(mesh.resolve())
    assert resolve_mesh("package://meshes/visual/link1.obj", dirs) == str(mesh.resolve())
    assert resolve_mesh("package://some_robot/meshes/visual/link1.obj", dirs) == str(mesh.resolve())
    assert resolve_mesh(f"file://{mesh}", dirs) == str(mesh)
    assert resolve_mesh("meshes/none.obj", dirs) is None
    # An installed package's share folder comes first when a lookup is given.
    share = tmp_path / "share" / "some_robot"
    (share / "meshes").mkdir(parents=True)
    (share / "meshes" / "link1.obj").write_text("v 0 0 0\n")
    found = resolve_mesh("package://some_robot/meshes/link1.obj", [], lambda pkg: share)
    assert found == str(share / "meshes" / "link1.obj")
    assert resolve_mesh("package://some_robot/meshes/link1.obj", [], lambda pkg: None) is None


@pytest.mark.parametrize("robot", ["iiwa", "panda"])
def test_the_default_robots_load_with_every_mesh_from_their_description(robot: str) -> None:
    """From robot_description text alone, as the bridge publishes it."""
    urdf, missing = load_robot(robots.urdf_path(robot).read_text(), search_dirs())
    assert not missing
    assert len(urdf.scene.geometry) >= 8
    for joint in robots.default_joints(robot):
        assert joint in urdf.actuated_joint_names
