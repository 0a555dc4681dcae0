"""Where the default robots' URDFs live (pybullet_data ships them; no pybullet import)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from jointctl_ros.core.exceptions import ModelError

# name -> (path inside pybullet_data, joints controlled by default)
_ROBOTS: dict[str, tuple[str, tuple[str, ...]]] = {
    "iiwa": ("kuka_iiwa/model.urdf", tuple(f"lbr_iiwa_joint_{i}" for i in range(1, 8))),
    "panda": ("franka_panda/panda.urdf", tuple(f"panda_joint{i}" for i in range(1, 8))),
}


def pybullet_data_path() -> Path:
    """Folder of the ``pybullet_data`` package, found without importing pybullet."""
    spec = importlib.util.find_spec("pybullet_data")
    if spec is None or spec.origin is None:
        raise ModelError("pybullet_data is not installed; install the 'pybullet' wheel")
    return Path(spec.origin).parent


def robot_names() -> tuple[str, ...]:
    return tuple(_ROBOTS)


def urdf_path(robot: str) -> Path:
    """URDF file of a named default robot (``iiwa`` or ``panda``)."""
    if robot not in _ROBOTS:
        raise ModelError(f"unknown robot {robot!r}; known: {', '.join(_ROBOTS)}")
    return pybullet_data_path() / _ROBOTS[robot][0]


def default_joints(robot: str) -> tuple[str, ...]:
    """Joints controlled by default (the Panda's fingers are left out and locked)."""
    if robot not in _ROBOTS:
        raise ModelError(f"unknown robot {robot!r}; known: {', '.join(_ROBOTS)}")
    return _ROBOTS[robot][1]
