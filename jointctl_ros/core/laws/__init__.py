"""Control-law registry. A new law is one module plus one line in ``LAWS``."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from jointctl_ros.core.exceptions import ConfigError
from jointctl_ros.core.laws.base import ControlLaw
from jointctl_ros.core.laws.impedance import Impedance
from jointctl_ros.core.laws.inverse_dynamics import InverseDynamics
from jointctl_ros.core.laws.pd_gravity import PDGravity
from jointctl_ros.core.model import RobotModel

LAWS: dict[str, type[ControlLaw]] = {
    PDGravity.name: PDGravity,
    InverseDynamics.name: InverseDynamics,
    Impedance.name: Impedance,
}


def law_class(name: str) -> type[ControlLaw]:
    """The law registered as ``name``; ConfigError listing the known laws otherwise."""
    if name not in LAWS:
        raise ConfigError("law", name, f"must be one of {', '.join(LAWS)}")
    return LAWS[name]


def make_law(
    name: str,
    model: RobotModel,
    gains: Mapping[str, Any] | None = None,
    gravity_compensated_by_driver: bool = False,
) -> ControlLaw:
    """Build a law by name; gains not given take the law's defaults."""
    cls = law_class(name)
    merged = {key: default for key, (default, _doc) in cls.parameters.items()}
    for key, value in (gains or {}).items():
        if key not in cls.parameters:
            raise ConfigError(
                f"{name}.{key}", value, f"unknown gain; known: {', '.join(cls.parameters)}"
            )
        merged[key] = value
    return cls(model, merged, gravity_compensated_by_driver)


__all__ = [
    "LAWS",
    "ControlLaw",
    "Impedance",
    "InverseDynamics",
    "PDGravity",
    "law_class",
    "make_law",
]
