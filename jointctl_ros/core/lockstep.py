"""The lockstep answer tag shared by the controller and the bridge."""

from __future__ import annotations

from jointctl_ros.core.nanoseconds import seconds_from

PREFIX = "answers:"
_PREFIX_BYTES = PREFIX.encode()


def answer_label(sec: int, nanosec: int) -> bytes:
    """The label naming the joint state (by its header stamp) that a command answers, as
    the UTF-8 bytes a command encoder writes (no str built and encoded per cycle).

    ``std_msgs/Float64MultiArray`` has no header, so a bridge cannot tell which joint state
    a command answers. After one late answer, "the first command after the state" would pair
    every later command with the wrong state, one step late for good. The controller
    therefore labels the command's single layout dimension with the stamp of the state it
    answers; size and stride stay those of a plain n-vector, so drivers that ignore the
    layout (ros2_control's forward command controllers do) see an ordinary command.
    """
    return b"%s%d.%09d" % (_PREFIX_BYTES, sec, nanosec)


def answer_tag(sec: int, nanosec: int) -> str:
    """:func:`answer_label` as text, as a decoded command's label reads."""
    return answer_label(sec, nanosec).decode()


def answered_stamp(label: str) -> float | None:
    """The stamp [s] named by an :func:`answer_tag` label; None if it is not one."""
    if not label.startswith(PREFIX):
        return None
    sec, dot, nanosec = label[len(PREFIX) :].partition(".")
    if not (dot and sec.isdigit() and nanosec.isdigit()):
        return None
    return seconds_from(int(sec), int(nanosec))
