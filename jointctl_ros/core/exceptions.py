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
