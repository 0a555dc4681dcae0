"""Integer-nanosecond time, split into and joined from a stamp's ``sec`` / ``nanosec``."""

from __future__ import annotations

# ROS-free, so the bridge's stepping state machine and the lockstep tag use it as the
# message glue does (jointctl_ros.ros.stamps builds Time/Duration messages on top).

NS_PER_S = 1_000_000_000


def split_ns(ns: int) -> tuple[int, int]:
    """(sec, nanosec) of a time in integer nanoseconds (≥ 0)."""
    return divmod(ns, NS_PER_S)


def seconds_from(sec: int, nanosec: int) -> float:
    """A stamp's ``sec`` and ``nanosec`` fields in seconds."""
    return sec + nanosec * 1e-9
