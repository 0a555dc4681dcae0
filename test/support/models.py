"""Robot models shared by the core tests (built once per process)."""

from __future__ import annotations

from functools import cache

from jointctl_ros.core import robots
from jointctl_ros.core.model import RobotModel


@cache
def iiwa() -> RobotModel:
    return RobotModel.from_urdf(robots.urdf_path("iiwa"), robots.default_joints("iiwa"))


@cache
def panda() -> RobotModel:
    """Panda arm joints only; the two finger joints are locked."""
    return RobotModel.from_urdf(
        robots.urdf_path("panda"),
        robots.default_joints("panda"),
        locked_positions={"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02},
    )


ROBOTS = {"iiwa": iiwa, "panda": panda}
