"""Control-law registry: ``LAWS`` holds the law of every module of this package, so a new
law is one new module."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from typing import Any

from jointctl_ros.core.exceptions import ConfigError
from jointctl_ros.core.laws.base import ControlLaw
from jointctl_ros.core.laws.hand_guiding import HandGuiding
from jointctl_ros.core.laws.impedance import Impedance
from jointctl_ros.core.laws.inverse_dynamics import InverseDynamics
from jointctl_ros.core.laws.pd_gravity import PDGravity
from jointctl_ros.core.model import RobotModel


def discover(
    package: str = __name__, path: Iterable[str] = __path__
) -> dict[str, type[ControlLaw]]:
    """The laws defined in the modules of ``package`` (one or more ControlLaw subclasses
    each), keyed by name, in their ``order``; TypeError naming a law that declares too
    little or a name used twice."""
    found: dict[str, type[ControlLaw]] = {}
    for info in sorted(pkgutil.iter_modules(path), key=lambda m: m.name):
        module = importlib.import_module(f"{package}.{info.name}")
        for cls in vars(module).values():
            if not (
                isinstance(cls, type)
                and issubclass(cls, ControlLaw)
                and cls.__module__ == module.__name__
                and not inspect.isabstract(cls)
            ):
                continue
            check_law_class(cls)
            if cls.name in found:
                raise TypeError(
                    f"law name {cls.name!r} is used by {found[cls.name].__module__} and "
                    f"{module.__name__}"
                )
            found[cls.name] = cls
    return dict(sorted(found.items(), key=lambda item: (item[1].order, item[0])))


#: what a law's ``name`` may be: it is a ROS parameter value and the prefix of its gains
_NAME = re.compile(r"[a-z][a-z0-9_]*")
_COLOR = re.compile(r"#[0-9a-fA-F]{6}")


def check_law_class(cls: type) -> None:
    """Raise TypeError naming what ``cls`` fails to declare for the registry."""
    where = getattr(cls, "__name__", repr(cls))
    if not (isinstance(cls, type) and issubclass(cls, ControlLaw)):
        raise TypeError(f"{where}: a law must subclass ControlLaw")
    if inspect.isabstract(cls):
        missing = ", ".join(sorted(cls.__abstractmethods__))
        raise TypeError(f"{where}: implements no {missing}")
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise TypeError(f"{where}.name = {name!r}: must match {_NAME.pattern}")
    for attribute in ("label", "preset_rule"):
        value = getattr(cls, attribute, None)
        if not isinstance(value, str) or not value:
            raise TypeError(f"{where}.{attribute} = {value!r}: must be a non-empty text")
    order = getattr(cls, "order", None)
    if not isinstance(order, int) or isinstance(order, bool):
        raise TypeError(f"{where}.order = {order!r}: must be an integer (its place in LAWS)")
    color = getattr(cls, "color", None)
    if not isinstance(color, str) or not _COLOR.fullmatch(color):
        raise TypeError(f"{where}.color = {color!r}: must look like #rrggbb")
    parameters = getattr(cls, "parameters", None)
    if not isinstance(parameters, Mapping) or not parameters:
        raise TypeError(f"{where}.parameters: must map each gain to (default, description)")
    for gain, entry in parameters.items():
        if not (isinstance(gain, str) and _NAME.fullmatch(gain)):
            raise TypeError(f"{where}.parameters: gain name {gain!r} must match {_NAME.pattern}")
        if not (
            isinstance(entry, tuple)
            and len(entry) == 2
            and isinstance(entry[0], int | float)
            and isinstance(entry[1], str)
        ):
            raise TypeError(f"{where}.parameters[{gain!r}] = {entry!r}: must be (default, text)")
    for attribute in ("stiffness_gain", "damping_gain"):
        gain = getattr(cls, attribute, None)
        if gain is None and attribute == "stiffness_gain" and not cls.tracks_reference:
            continue  # no stiffness: nothing for the stability check to name
        if gain not in parameters:
            raise TypeError(f"{where}.{attribute} = {gain!r}: must name one of its parameters")


LAWS: dict[str, type[ControlLaw]] = discover()


@contextmanager
def registered(*classes: type[ControlLaw]) -> Iterator[None]:
    """``LAWS`` with ``classes`` added for the ``with`` block, in this process only (a
    test's throwaway law); a shipped law is a module of this package instead."""
    for cls in classes:
        check_law_class(cls)
        if cls.name in LAWS:
            raise ValueError(f"law {cls.name!r} is registered already")
    names = [cls.name for cls in classes]
    if len(set(names)) != len(names):
        raise ValueError(f"laws registered twice: {names}")
    LAWS.update({cls.name: cls for cls in classes})
    try:
        yield
    finally:
        for name in names:
            del LAWS[name]


def tracking_laws() -> tuple[str, ...]:
    """The registered laws that hold the arm on a reference (``tracks_reference``): the
    ones the experiments compare on (ω, ζ)."""
    return tuple(name for name, cls in LAWS.items() if cls.tracks_reference)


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
    merged: dict[str, Any] = cls.defaults()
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
    "HandGuiding",
    "Impedance",
    "InverseDynamics",
    "PDGravity",
    "check_law_class",
    "law_class",
    "make_law",
    "registered",
    "tracking_laws",
]
