"""Parameter tables and the coercion of parameter values to their kinds, for every node."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from jointctl_ros.core.exceptions import ConfigError

#: kinds declared with a fixed ROS type; every other kind is dynamically typed
SCALAR_KINDS = ("str", "bool", "int")
#: kinds whose value is a list of floats once coerced
FLOAT_LIST_KINDS = ("float_list", "float_or_list")


@dataclass(frozen=True)
class ParamSpec:
    """One declared parameter.

    ``kind``: str | bool | int | float | str_list | float_list | float_or_list
    (float_or_list: a scalar broadcast to every joint, or one value per joint).
    """

    default: Any
    kind: str
    description: str
    runtime: bool = False  # may change through the parameter services while running


def typed(name: str, value: Any, kind: str) -> Any:
    """Coerce a ROS/Python parameter value to ``kind`` (ints count as floats).

    A node's parameters are one table of :class:`ParamSpec`; :func:`typed` turns a value as
    rclpy or a YAML/Python caller gives it into the plain Python value of the parameter's
    kind, or raises :class:`~jointctl_ros.core.exceptions.ConfigError`. The rules of what a
    value *means* (ranges, lengths, finiteness) stay with each config. No ROS in here.

    Returns a str, bool, int, float, or a new list of str / float.
    """

    def number(x: Any) -> float:
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise ConfigError(name, value, "must be a number")
        return float(x)

    if isinstance(value, bytes | bytearray) and len(value) == 0:
        value = []  # rclpy types an empty list without a declared type as a byte array
    if kind == "str":
        if not isinstance(value, str):
            raise ConfigError(name, value, "must be a string")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(name, value, "must be true or false")
        return value
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(name, value, "must be an integer")
        return value
    if kind == "float":
        return number(value)
    if kind == "float_or_list" and not isinstance(value, Sequence | np.ndarray):
        return number(value)
    if isinstance(value, str) or not isinstance(value, Sequence | np.ndarray):
        what = {"str_list": "a list of strings", "float_or_list": "a number or a list of numbers"}
        raise ConfigError(name, value, f"must be {what.get(kind, 'a list of numbers')}")
    if kind == "str_list":
        if not all(isinstance(x, str) for x in value):
            raise ConfigError(name, value, "must be a list of strings")
        return list(value)
    return [number(x) for x in value]


def require_unique_joints(name: str, joints: Sequence[str]) -> None:
    """ConfigError naming ``name`` if a joint appears twice in ``joints``."""
    if len(set(joints)) != len(joints):
        raise ConfigError(name, list(joints), "no joint may be listed twice")


def require_one_per_joint(
    name: str, values: Sequence[float], joints_name: str, joints: Sequence[str]
) -> None:
    """ConfigError naming ``name`` unless ``values`` has one entry per joint of ``joints``."""
    if len(values) != len(joints):
        raise ConfigError(
            name, values, f"needs one value per entry of {joints_name} ({len(joints)})"
        )


#: parameter names neither node takes any more -> the names that replaced them
RENAMED: dict[str, str] = {
    "locked_joint_names": "locked_joints",
    "locked_joint_positions": "locked_positions",
}


def refuse_renamed(params: Mapping[str, Any]) -> None:
    """ConfigError naming the new parameter if ``params`` uses a name of :data:`RENAMED`."""
    for old, new in RENAMED.items():
        if old in params:
            pair = " and ".join(n for n in dict.fromkeys(RENAMED.values()))
            raise ConfigError(old, params[old], f"was renamed {new} (both nodes take {pair})")
