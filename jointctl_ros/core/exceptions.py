"""Exceptions of the core. Each carries the offending value so callers can report it."""

from __future__ import annotations

from typing import Any


class JointCtlError(Exception):
    """Base class of every error the core raises on purpose."""


class ModelError(JointCtlError):
    """The URDF or the joint selection cannot give a usable model."""


class ConfigError(JointCtlError):
    """A configuration value breaks a rule.

    Attributes:
        parameter: dotted parameter name, e.g. ``pd_gravity.kp``.
        value: the value that was refused.
        rule: what the value should have been.
    """

    def __init__(self, parameter: str, value: Any, rule: str) -> None:
        self.parameter = parameter
        self.value = value
        self.rule = rule
        super().__init__(f"{parameter}: {rule} (got {value!r})")


class TrajectoryError(JointCtlError):
    """A trajectory was rejected; the message says what and where."""


class StateError(JointCtlError):
    """A measured joint state is unusable (missing joint, wrong length, NaN/Inf)."""


#: longest reason [characters] a node puts in a log line, ~/status or a service reply: a
#: reason can quote what a sender chose (joint names, values), of any length
REASON_LIMIT = 400


def bounded(text: str, limit: int = REASON_LIMIT) -> str:
    """``text`` cut to at most ``limit`` characters, the cut marked with how much went."""
    if len(text) <= limit:
        return text
    tail = f"… ({len(text) - limit} more characters)"
    return text[: max(0, limit - len(tail))] + tail
