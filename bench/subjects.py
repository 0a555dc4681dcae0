"""The robots the benchmarks run on, from 6 to 30 degrees of freedom."""

from __future__ import annotations

import atexit
import tempfile
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

from bench.synthetic_chain import chain_urdf, joint_names
from jointctl_ros.core import robots
from jointctl_ros.core.model import RobotModel

_FINGERS = robots.robot("panda").locked
_IIWA = robots.default_joints("iiwa")
_PANDA = robots.default_joints("panda")


@dataclass(frozen=True)
class Subject:
    """One robot configuration under test.

    A subject names a URDF (file or generated text), the controlled joints and the locked
    ones; it builds the in-process :class:`RobotModel` and the controller's parameters.
    """

    name: str
    joints: tuple[str, ...]
    urdf: str  # file path, or a synthetic chain's length as "chain:<n>"
    locked: tuple[tuple[str, float], ...] = ()  # (joint, position [rad or m])

    @property
    def n(self) -> int:
        return len(self.joints)

    def urdf_path(self) -> Path:
        """A URDF file (synthetic chains are written once to a temporary file)."""
        if self.urdf.startswith("chain:"):
            return _chain_file(int(self.urdf.split(":", 1)[1]))
        return Path(self.urdf)

    def model(self) -> RobotModel:
        return _model(self)

    def controller_params(self) -> dict[str, Any]:
        params: dict[str, Any] = {"urdf_path": str(self.urdf_path()), "joints": list(self.joints)}
        if self.locked:
            params["locked_joints"] = [name for name, _ in self.locked]
            params["locked_positions"] = [float(value) for _, value in self.locked]
        return params


@cache
def _chain_file(n: int) -> Path:
    fd, path = tempfile.mkstemp(prefix=f"chain{n}-", suffix=".urdf")
    with open(fd, "w") as f:
        f.write(chain_urdf(n))
    atexit.register(Path(path).unlink, True)  # missing_ok
    return Path(path)


@cache
def _model(subject: Subject) -> RobotModel:
    return RobotModel.from_urdf(subject.urdf_path(), subject.joints, dict(subject.locked))


def _subjects() -> dict[str, Subject]:
    iiwa, panda = str(robots.urdf_path("iiwa")), str(robots.urdf_path("panda"))
    return {
        "iiwa": Subject("iiwa", _IIWA, iiwa),
        "panda": Subject("panda", _PANDA, panda, _FINGERS),
        # 6 DoF: the iiwa with its last wrist joint locked at 0.
        "iiwa-6": Subject("iiwa-6", _IIWA[:6], iiwa, ((_IIWA[6], 0.0),)),
        # 9 DoF: the Panda with both finger joints controlled.
        "panda-9": Subject("panda-9", (*_PANDA, *(name for name, _ in _FINGERS)), panda),
        "chain-30": Subject("chain-30", tuple(joint_names(30)), "chain:30"),
    }


SUBJECTS = _subjects()
#: subjects of the cost-vs-DoF scaling, in DoF order
SCALING = ("iiwa-6", "iiwa", "panda-9", "chain-30")
