"""Bounds on everything the page asks of the robot, checked on the server (no ROS)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from jointctl_ros.core.laws import LAWS

#: target range [rad] of a joint whose URDF gives no position limits (the slider's)
UNLIMITED_RANGE = math.pi


class CommandError(ValueError):
    """A request from the page that is not sent."""


@dataclass(frozen=True)
class CommandLimits:
    """What the page may ask for: the robot's joints, links and position limits [rad]
    (±inf where the URDF gives none), and the node's duration and force bounds.

    The browser's widgets have ranges too, but a page can send any value for any widget
    (viser casts what arrives to the widget's type and nothing more), so the node checks
    each request here before it publishes or calls anything. A refusal is a
    :class:`CommandError` naming the field, the value and the rule; the page shows it.
    """

    joints: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    links: tuple[str, ...]
    min_goal_duration: float  # [s]
    max_goal_duration: float  # [s]
    max_push_force: float  # [N], the norm of the force
    max_push_duration: float  # [s]

    def target_range(self, i: int) -> tuple[float, float]:
        lo, hi = self.lower[i], self.upper[i]
        if math.isfinite(lo) and math.isfinite(hi):
            return lo, hi
        return -UNLIMITED_RANGE, UNLIMITED_RANGE

    def go(self, positions: Sequence[Any], duration: Any) -> tuple[list[float], float]:
        """A goal: one position per joint inside its range, a duration inside the bounds."""
        if len(positions) != len(self.joints):
            raise CommandError(
                f"go: {len(positions)} targets for {len(self.joints)} joints "
                f"({', '.join(self.joints)})"
            )
        targets = []
        for i, (joint, value) in enumerate(zip(self.joints, positions, strict=True)):
            lo, hi = self.target_range(i)
            q = _number(f"go: target of {joint}", value)
            if not lo <= q <= hi:
                raise CommandError(f"go: target of {joint} {q:g} rad is outside [{lo:g}, {hi:g}]")
            targets.append(q)
        t = _number("go: duration", duration)
        if not self.min_goal_duration <= t <= self.max_goal_duration:
            raise CommandError(
                f"go: duration {t:g} s is outside [{self.min_goal_duration:g}, "
                f"{self.max_goal_duration:g}] s (min_goal_duration, max_goal_duration)"
            )
        return targets, t

    def push(
        self, link: Any, force: Sequence[Any], duration: Any
    ) -> tuple[str, tuple[float, float, float], float]:
        """A push: a known link, a force of norm <= max_push_force, 0 < duration <= max."""
        if link not in self.links:
            raise CommandError(f"push: {link!r} is not a link of the controlled chain")
        if len(force) != 3:
            raise CommandError(f"push: the force needs 3 values (got {len(force)})")
        fx, fy, fz = (
            _number(f"push: force {axis}", v) for axis, v in zip("xyz", force, strict=True)
        )
        norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        if norm > self.max_push_force:
            raise CommandError(
                f"push: |force| {norm:.4g} N is above max_push_force {self.max_push_force:g} N"
            )
        t = _number("push: duration", duration)
        if not 0 < t <= self.max_push_duration:
            raise CommandError(
                f"push: duration {t:g} s is outside (0, {self.max_push_duration:g}] s "
                "(max_push_duration)"
            )
        return str(link), (fx, fy, fz), t

    def gains(self, gains: Mapping[str, Sequence[Any]]) -> dict[str, list[float]]:
        """Gains of known laws, one finite value > 0 per joint (the controller checks the
        rest, e.g. its stability bound, and answers with its reason)."""
        known = {f"{law}.{gain}" for law, cls in LAWS.items() for gain in cls.parameters}
        out = {}
        for name, values in gains.items():
            if name not in known:
                raise CommandError(f"gains: {name!r} is not a gain of any law")
            if len(values) != len(self.joints):
                raise CommandError(f"{name}: {len(values)} values for {len(self.joints)} joints")
            row = []
            for joint, value in zip(self.joints, values, strict=True):
                x = _number(f"{name} of {joint}", value)
                if not x > 0:
                    raise CommandError(f"{name} of {joint}: {x:g} must be > 0")
                row.append(x)
            out[name] = row
        return out


def check_law(law: Any) -> str:
    if not isinstance(law, str) or law not in LAWS:
        raise CommandError(f"law: {law!r} is not one of {', '.join(LAWS)}")
    return str(law)


def _number(what: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CommandError(f"{what}: {value!r} is not a number")
    x = float(value)
    if not math.isfinite(x):
        raise CommandError(f"{what}: {x} is not a finite number")
    return x
