"""A load fixed to a link (a tool, a grasped object): its parameters and physical checks."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from jointctl_ros.core.exceptions import ConfigError
from jointctl_ros.core.param_types import ParamSpec

#: the inertia's six values, in the order payload.inertia lists them
INERTIA_ORDER = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
NO_INERTIA = (0.0,) * 6

PARAMETERS: dict[str, ParamSpec] = {
    "payload.mass": ParamSpec(
        0.0,
        "float",
        "Mass [kg] of a load fixed to payload.frame, finite, ≥ 0 (0: no load). The model is "
        "rebuilt with it off the loop and swapped in between two cycles.",
        True,
    ),
    "payload.com": ParamSpec(
        [0.0, 0.0, 0.0],
        "float_list",
        "Centre of mass [m] of the load in payload.frame's coordinates: 3 finite values.",
        True,
    ),
    "payload.inertia": ParamSpec(
        list(NO_INERTIA),
        "float_list",
        "Inertia [kg·m²] of the load about its centre of mass, axes of payload.frame: "
        "ixx, ixy, ixz, iyy, iyz, izz, finite, positive semi-definite, each principal "
        "moment ≤ the sum of the other two; zeros: a point mass.",
        True,
    ),
    "payload.frame": ParamSpec(
        "",
        "str",
        "Link of the URDF the load is fixed to. Empty: the robot record's end_effector, "
        "or the child link of the last controlled joint for a URDF without a record.",
        True,
    ),
}


@dataclass(frozen=True)
class Payload:
    """A rigid load fixed to a frame of the model.

    Attributes:
        mass: [kg], > 0.
        frame: name of a frame (link) of the URDF.
        com: centre of mass in that frame [m], shape (3,).
        inertia: ixx, ixy, ixz, iyy, iyz, izz about the centre of mass, axes of the frame
            [kg m²]; zeros: a point mass.
    """

    mass: float
    frame: str
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: tuple[float, float, float, float, float, float] = NO_INERTIA

    def inertia_matrix(self) -> np.ndarray:
        """The symmetric 3×3 inertia about the centre of mass [kg m²]."""
        xx, xy, xz, yy, yz, zz = self.inertia
        return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]], dtype=float)


def payload_status(payload: Payload | None) -> dict[str, Any]:
    """The ``~/status`` fields of a load: mass [kg], com [m] and frame (mass 0, frame
    empty: none)."""
    if payload is None:
        return {"mass": 0.0, "com": [0.0, 0.0, 0.0], "frame": ""}
    return {"mass": payload.mass, "com": list(payload.com), "frame": payload.frame}


def inertia_problem(inertia: np.ndarray) -> str | None:
    """Why a symmetric 3×3 inertia [kg m²] is not one of a rigid body, or None.

    A body's inertia about any point is positive semi-definite and its principal moments
    I_a, I_b, I_c satisfy I_a ≤ I_b + I_c (each is a sum of two of the three second
    moments of the mass distribution, which are ≥ 0).
    """
    moments = np.linalg.eigvalsh(inertia)
    # Rounding of the eigen-decomposition, relative to the body's size.
    tolerance = 1e-9 * max(1e-12, float(np.max(np.abs(moments))))
    if moments[0] < -tolerance:
        return (
            f"must be positive semi-definite: principal moments "
            f"{', '.join(f'{m:.6g}' for m in moments)} kg·m²"
        )
    total = float(np.sum(moments))
    for m in moments:
        if m > total - m + tolerance:
            return (
                f"breaks the triangle inequality of the principal moments: {m:.6g} kg·m² > "
                f"{total - m:.6g} kg·m², the sum of the other two"
            )
    return None


def from_values(
    values: Mapping[str, Any], has_frame: Callable[[str], bool], default_frame: str
) -> Payload | None:
    """The payload the ``payload.*`` parameter values describe, None without a load.

    Every value is checked, also with mass 0, so a refused value never waits for the
    next non-zero mass. ConfigError naming the parameter, the value and the rule.
    """
    mass = values["payload.mass"]
    if not (math.isfinite(mass) and mass >= 0.0):
        raise ConfigError("payload.mass", mass, "must be finite and ≥ 0 kg (0: no load)")
    com = values["payload.com"]
    if len(com) != 3 or not all(math.isfinite(x) for x in com):
        raise ConfigError("payload.com", com, "must be 3 finite values [m]")
    inertia = values["payload.inertia"]
    if len(inertia) != 6 or not all(math.isfinite(x) for x in inertia):
        raise ConfigError(
            "payload.inertia", inertia, f"must be 6 finite values ({', '.join(INERTIA_ORDER)})"
        )
    frame = values["payload.frame"] or default_frame
    if not has_frame(frame):
        raise ConfigError("payload.frame", values["payload.frame"], "must be a link of the URDF")
    payload = Payload(
        float(mass),
        frame,
        (float(com[0]), float(com[1]), float(com[2])),
        tuple(float(x) for x in inertia),  # type: ignore[arg-type]
    )
    problem = inertia_problem(payload.inertia_matrix())
    if problem is not None:
        raise ConfigError("payload.inertia", inertia, problem)
    return payload if mass > 0.0 else None
