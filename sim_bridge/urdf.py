"""URDF text handling for the simulator, with the standard library only (no pybullet)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jointctl_ros.core.meshes import resolve_mesh

# The simulator never loads the user's URDF unchanged. It loads a rewritten copy in which
#
# * every movable joint that is not controlled becomes a ``fixed`` joint at its locked
#   position (exactly what pinocchio's reduced model does: the link is rigidly welded, so no
#   stiffness or drift is involved);
# * an optional point-ish payload is an extra link on a fixed joint (a deliberate model
#   mismatch the controller does not know about);
# * relative and ``package://`` mesh file names are made absolute, so the copy can live in a
#   temporary folder.

MOVABLE_TYPES = ("revolute", "continuous", "prismatic")
PAYLOAD_LINK = "sim_bridge_payload"


class UrdfError(ValueError):
    """The URDF text cannot be used (does not parse, bad joint selection, ...)."""


@dataclass(frozen=True)
class JointSpec:
    name: str
    type: str
    parent: str
    child: str
    lower: float
    upper: float
    effort: float  # [Nm] or [N]; inf when the URDF gives none


def parse(text: str) -> ET.Element:
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise UrdfError(f"URDF does not parse as XML: {exc}") from exc
    if root.tag != "robot":
        raise UrdfError(f"URDF root element must be <robot>, got <{root.tag}>")
    return root


def joints(root: ET.Element) -> list[JointSpec]:
    """All joints of the URDF in document order (movable and fixed)."""
    out = []
    for j in root.findall("joint"):
        limit = j.find("limit")

        def attr(name: str, default: float, limit: ET.Element | None = limit) -> float:
            if limit is None or limit.get(name) is None:
                return default
            return float(limit.get(name, default))

        effort = attr("effort", math.inf)
        out.append(
            JointSpec(
                name=j.get("name", ""),
                type=j.get("type", ""),
                parent=_child_link(j, "parent"),
                child=_child_link(j, "child"),
                lower=attr("lower", -math.inf),
                upper=attr("upper", math.inf),
                effort=effort if effort > 0 else math.inf,
            )
        )
    return out


def movable_joints(root: ET.Element) -> list[JointSpec]:
    return [j for j in joints(root) if j.type in MOVABLE_TYPES]


def link_names(root: ET.Element) -> list[str]:
    return [link.get("name", "") for link in root.findall("link")]


def _child_link(joint: ET.Element, tag: str) -> str:
    el = joint.find(tag)
    return "" if el is None else el.get("link", "")


def chain_tip(root: ET.Element, controlled: Sequence[str]) -> str:
    """Child link of the deepest controlled joint (the last link of the chain)."""
    by_child = {j.child: j for j in joints(root)}
    specs = {j.name: j for j in joints(root)}

    def depth(link: str) -> int:
        d = 0
        while link in by_child:
            link = by_child[link].parent
            d += 1
        return d

    tip = max(controlled, key=lambda name: depth(specs[name].child))
    return specs[tip].child


# ---------------------------------------------------------------------- rotations
def _rpy_to_matrix(rpy: Sequence[float] | np.ndarray) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    # URDF: fixed-axis roll about x, then pitch about y, then yaw about z.
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _matrix_to_rpy(R: np.ndarray) -> tuple[float, float, float]:
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if abs(math.cos(pitch)) > 1e-9:
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
    else:  # gimbal lock: put everything into roll
        roll = math.atan2(-R[1, 2], R[1, 1])
        yaw = 0.0
    return roll, pitch, yaw


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * (K @ K)


def _floats(text: str | None, default: Sequence[float]) -> np.ndarray:
    if text is None or not text.split():
        return np.array(default, dtype=float)
    return np.array([float(v) for v in text.split()], dtype=float)


def _fmt(values: Sequence[float] | np.ndarray) -> str:
    return " ".join(repr(float(v)) for v in values)


# ---------------------------------------------------------------------- rewriting
def lock_joints(root: ET.Element, positions: Mapping[str, float]) -> None:
    """Turn the named movable joints into fixed joints at the given positions (in place)."""
    by_name = {j.get("name"): j for j in root.findall("joint")}
    for name, value in positions.items():
        j = by_name[name]
        jtype = j.get("type")
        origin = j.find("origin")
        if origin is None:
            origin = ET.SubElement(j, "origin")
        xyz = _floats(origin.get("xyz"), (0, 0, 0))
        R = _rpy_to_matrix(_floats(origin.get("rpy"), (0, 0, 0)))
        axis_el = j.find("axis")
        axis = _floats(None if axis_el is None else axis_el.get("xyz"), (1, 0, 0))
        if jtype == "prismatic":
            xyz = xyz + R @ (axis / np.linalg.norm(axis)) * value
        else:
            R = R @ _axis_rotation(axis, value)
        origin.set("xyz", _fmt(xyz))
        origin.set("rpy", _fmt(_matrix_to_rpy(R)))
        j.set("type", "fixed")
        for tag in ("axis", "limit", "dynamics", "mimic", "safety_controller", "calibration"):
            for el in j.findall(tag):
                j.remove(el)


def add_payload(root: ET.Element, parent_link: str, mass: float, offset: Sequence[float]) -> None:
    """Attach a point-ish mass (tiny inertia) to ``parent_link`` at ``offset`` (in place)."""
    link = ET.SubElement(root, "link", name=PAYLOAD_LINK)
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz="0 0 0", rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=repr(float(mass)))
    # A true point mass has zero inertia; a tiny one keeps every physics engine happy.
    i = repr(1e-6 * float(mass))
    ET.SubElement(inertial, "inertia", ixx=i, iyy=i, izz=i, ixy="0", ixz="0", iyz="0")
    joint = ET.SubElement(root, "joint", name=f"{PAYLOAD_LINK}_joint", type="fixed")
    ET.SubElement(joint, "parent", link=parent_link)
    ET.SubElement(joint, "child", link=PAYLOAD_LINK)
    ET.SubElement(joint, "origin", xyz=_fmt(offset), rpy="0 0 0")


def absolutize_meshes(root: ET.Element, base_dirs: Sequence[Path]) -> list[str]:
    """Resolve relative / ``package://`` mesh file names against ``base_dirs`` (in place).

    pybullet refuses a URDF whose mesh it cannot open, so a <visual>/<collision> whose
    mesh is nowhere to be found is removed (the dynamics come from <inertial> and do not
    change; the robot just is not drawn there). Returns the names of the dropped meshes.
    """
    dropped = []
    for link in root.findall("link"):
        for tag in ("visual", "collision"):
            for element in link.findall(tag):
                for mesh in element.iter("mesh"):
                    name = mesh.get("filename", "")
                    hit = resolve_mesh(name, base_dirs)
                    if hit is None:
                        dropped.append(name)
                        link.remove(element)
                        break
                    mesh.set("filename", hit)
    return dropped


def to_text(root: ET.Element) -> str:
    return ET.tostring(root, encoding="unicode")
