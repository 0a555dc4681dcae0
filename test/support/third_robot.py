"""A third robot added by one record file: the 6-dof xArm of pybullet_data."""

# Its URDF there gives link2 and link3 inertia tensors no rigid body has (the two smaller
# principal moments sum to less than the largest; PyBullet zeroes such a tensor, pinocchio
# keeps it), so the record names a copy with their products of inertia dropped, which
# makes both tensors physical.

from __future__ import annotations

from pathlib import Path

from jointctl_ros.core import robots

NAME = "xarm6"
RECORD = """\
description: UFACTORY xArm 6
urdf: {file: xarm6.urdf}
joints: [joint1, joint2, joint3, joint4, joint5, joint6]
home: [0.0, -0.3, -0.8, 0.0, 1.1, 0.0]
end_effector: link6
"""
#: the two non-physical inertia tensors of pybullet_data's xarm6_robot.urdf -> physical ones
INERTIA_FIXES = {
    'ixy="-0.00430651" ixz="-0.00067797" iyy="0.00485548" iyz="0.00457245"': (
        'ixy="0" ixz="0" iyy="0.00485548" iyz="0"'
    ),
    'ixy="0.0014185" ixz="-0.00092094" iyy="0.0032423" iyz="-0.00169178"': (
        'ixy="0" ixz="0" iyy="0.0032423" iyz="0"'
    ),
}


def write_urdf(folder: Path) -> Path:
    """The xArm's URDF with its two bad tensors fixed and its meshes found in pybullet_data."""
    original = robots.pybullet_data_path() / "xarm" / "xarm6_robot.urdf"
    text = original.read_text()
    for bad, good in INERTIA_FIXES.items():
        assert text.count(bad) == 1, f"{original} changed: {bad!r} not found once"
        text = text.replace(bad, good)
    meshes = f"{original.parent}/xarm_description/"
    path = folder / f"{NAME}.urdf"
    path.write_text(text.replace("package://xarm_description/", meshes))
    return path


def add_robot(folder: Path, record: str = RECORD) -> Path:
    """The URDF, then the one file that adds the robot; returns the record's path."""
    write_urdf(folder)
    path = folder / f"{NAME}.yaml"
    path.write_text(record)
    return path
