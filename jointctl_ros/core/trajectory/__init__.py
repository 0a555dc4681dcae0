"""Trajectory goals and their sampling with joint_trajectory_controller semantics."""

from jointctl_ros.core.trajectory.sampler import (
    JointNamesError,
    JointTrajectory,
    PackedTrajectory,
    PreparedTrajectory,
    StartTimeError,
    TrajectoryLimits,
    TrajectoryPoint,
    TrajectorySampler,
    check_caps,
    pack,
)

__all__ = [
    "JointNamesError",
    "JointTrajectory",
    "PackedTrajectory",
    "PreparedTrajectory",
    "StartTimeError",
    "TrajectoryLimits",
    "TrajectoryPoint",
    "TrajectorySampler",
    "check_caps",
    "pack",
]
