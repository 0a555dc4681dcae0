"""Stamps <-> seconds (builtin_interfaces Time/Duration, or their two fields): the one
place a stamp is split or joined."""

from __future__ import annotations

from builtin_interfaces.msg import Duration, Time

from jointctl_ros.core.nanoseconds import NS_PER_S, seconds_from, split_ns


def _split(seconds: float) -> tuple[int, int]:
    return split_ns(round(seconds * NS_PER_S))


def to_time(seconds: float) -> Time:
    """A ``builtin_interfaces/Time`` for ``seconds`` [s] (≥ 0).

    Seconds are rounded to whole nanoseconds once, so ``seconds_of(to_time(t))`` is ``t`` to
    within 0.5 ns and two stamps built from the same float are equal field by field (the
    lockstep answer tag compares them).
    """
    sec, nanosec = _split(seconds)
    return Time(sec=sec, nanosec=nanosec)


def to_duration(seconds: float) -> Duration:
    """A ``builtin_interfaces/Duration`` for ``seconds`` [s] (≥ 0)."""
    sec, nanosec = _split(seconds)
    return Duration(sec=sec, nanosec=nanosec)


def seconds_of(stamp: Time | Duration) -> float:
    """A Time or Duration (or anything with ``sec``/``nanosec``) in seconds."""
    return seconds_from(stamp.sec, stamp.nanosec)
