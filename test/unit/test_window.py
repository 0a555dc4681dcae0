"""Camera framing of the GUI window and its options, without a window."""

from __future__ import annotations

import numpy as np
import pytest

from jointctl_ros.core.exceptions import ConfigError
from sim_bridge.config import BridgeConfig
from sim_bridge.window import (
    WindowOptions,
    aabb_corners,
    frame_distance,
    recentre,
    silhouette,
)

# The geometry is checked against an independent pinhole projection: at the distance
# :func:`frame_distance` returns, every point projects inside the allowed part of the view
# and at least one touches its edge (so the distance is the smallest one).


def rotation(yaw: float, pitch: float) -> np.ndarray:
    """A world-to-camera rotation (camera looks along its −z), from two angles [rad]."""
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    return rx @ rz


def project(points: np.ndarray, target: np.ndarray, rot: np.ndarray, d: float) -> np.ndarray:
    """Pinhole projection (k, 2) of world points with the camera d in front of target."""
    eye = target + rot.T @ np.array([0.0, 0.0, d])  # the camera's +z points back at it
    cam = (points - eye) @ rot.T
    return cam[:, :2] / -cam[:, 2:3]


@pytest.mark.parametrize("seed", range(5))
def test_frame_distance_is_the_smallest_that_keeps_every_point_in_view(seed: int) -> None:
    rng = np.random.default_rng(seed)
    points = rng.uniform(-0.5, 0.5, (12, 3)) + np.array([0.3, 0.0, 0.5])
    target = points.mean(axis=0)
    rot = rotation(*rng.uniform(-1.0, 1.0, 2))
    tan = (4 / 3, 1.0)
    fill = 0.8
    d = frame_distance(points, target, rot, tan, fill)
    ndc = project(points, target, rot, d) / np.array(tan)
    assert np.max(np.abs(ndc)) == pytest.approx(fill, rel=1e-9)


def test_frame_distance_of_one_point_above_the_target() -> None:
    # y = 1 m above the target, vertical half-angle 45°: in view at half height from 2 m.
    d = frame_distance([[0.0, 1.0, 0.0]], [0.0, 0.0, 0.0], np.eye(3), (1.0, 1.0), fill=0.5)
    assert d == pytest.approx(2.0)


def test_aabb_corners() -> None:
    corners = aabb_corners([0, 0, 0], [1, 2, 3])
    assert corners.shape == (8, 3)
    assert {tuple(c) for c in corners} == {
        (x, y, z) for x in (0.0, 1.0) for y in (0.0, 2.0) for z in (0.0, 3.0)
    }


def test_silhouette_box_in_device_coordinates() -> None:
    mask = np.zeros((100, 200), bool)
    mask[10:30, 150:190] = True  # upper right
    s = silhouette(mask)
    assert s is not None
    assert s.centre == pytest.approx((0.7, 0.6))
    assert s.half == pytest.approx(0.2)  # 20 of 100 rows: 0.4 of the height, halved
    assert not s.clipped
    mask[0, 150] = True
    assert silhouette(mask).clipped  # type: ignore[union-attr]
    assert silhouette(np.zeros((4, 4), bool)) is None


def test_recentre_brings_the_seen_point_to_the_middle() -> None:
    rot = rotation(0.4, -0.3)
    target, d, tan = np.array([0.2, 0.1, 0.5]), 1.5, (4 / 3, 1.0)
    new = recentre(target, d, rot, tan, (0.5, -0.25))
    # The new target, seen from the old camera, is where NDC (0.5, -0.25) was.
    ndc = project(new[None, :], target, rot, d)[0] / np.array(tan)
    assert ndc == pytest.approx([0.5, -0.25])


def test_bridge_window_options_name_robot_and_mode() -> None:
    window = BridgeConfig.from_params({"urdf_path": "panda", "mode": "realtime"}).window
    assert window == WindowOptions(title="jointctl_ros sim_bridge: panda (realtime)")
    custom = BridgeConfig.from_params(
        {
            "gui_panels": True,
            "window_title": "arm",
            "camera_yaw": 90,
            "camera_pitch": -45.0,
            "camera_distance": 2.0,
            "camera_target": [0, 0, 1],
        }
    ).window
    assert custom == WindowOptions(True, "arm", 90.0, -45.0, 2.0, (0.0, 0.0, 1.0))


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"camera_pitch": 90.0}, "camera_pitch"),
        ({"camera_yaw": float("nan")}, "camera_yaw"),
        ({"camera_distance": -1.0}, "camera_distance"),
        ({"camera_target": [0.0, 1.0]}, "camera_target"),
    ],
)
def test_bad_window_parameters_are_refused(params: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        BridgeConfig.from_params(params)
