"""Trajectory goals and their sampling with joint_trajectory_controller semantics."""

from jointctl_ros.core.trajectory.sampler import JointTrajectory, TrajectoryPoint, TrajectorySampler

__all__ = ["JointTrajectory", "TrajectoryPoint", "TrajectorySampler"]
