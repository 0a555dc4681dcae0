"""The lockstep answer tag shared by the controller and the bridge.

``std_msgs/Float64MultiArray`` has no header, so a bridge cannot tell which joint state
a command answers. After one late answer, "the first command after the state" would pair
every later command with the wrong state, one step late for good. The controller
therefore labels the command's single layout dimension with the stamp of the state it
answers; size and stride stay those of a plain n-vector, so drivers that ignore the
layout (ros2_control's forward command controllers do) see an ordinary command.
"""

from __future__ import annotations

from jointctl_ros.core.nanoseconds import seconds_from

PREFIX = "answers:"


def answer_tag(sec: int, nanosec: int) -> str:
    """Label naming the joint state (by its header stamp) that a command answers."""
    return f"{PREFIX}{sec}.{nanosec:09d}"


def answered_stamp(label: str) -> float | None:
    """The stamp [s] named by an :func:`answer_tag` label; None if it is not one."""
    if not label.startswith(PREFIX):
        return None
    sec, dot, nanosec = label[len(PREFIX) :].partition(".")
    if not (dot and sec.isdigit() and nanosec.isdigit()):
        return None
    return seconds_from(int(sec), int(nanosec))
