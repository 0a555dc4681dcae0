"""Where the default robots' URDFs live (pybullet_data ships them; no pybullet import)."""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from pathlib import Path

from jointctl_ros.core.exceptions import ConfigError, ModelError

# name -> (path inside pybullet_data, joints controlled by default)
_ROBOTS: dict[str, tuple[str, tuple[str, ...]]] = {
    "iiwa": ("kuka_iiwa/model.urdf", tuple(f"lbr_iiwa_joint_{i}" for i in range(1, 8))),
    "panda": ("franka_panda/panda.urdf", tuple(f"panda_joint{i}" for i in range(1, 8))),
}


def pybullet_data_path() -> Path:
    """Folder of the ``pybullet_data`` package, found without importing pybullet."""
    spec = importlib.util.find_spec("pybullet_data")
    if spec is None or spec.origin is None:
        raise ModelError("pybullet_data is not installed; install the 'pybullet' wheel")
    return Path(spec.origin).parent


def robot_names() -> tuple[str, ...]:
    return tuple(_ROBOTS)


def urdf_path(robot: str) -> Path:
    """URDF file of a named default robot (``iiwa`` or ``panda``)."""
    if robot not in _ROBOTS:
        raise ModelError(f"unknown robot {robot!r}; known: {', '.join(_ROBOTS)}")
    return pybullet_data_path() / _ROBOTS[robot][0]


def default_joints(robot: str) -> tuple[str, ...]:
    """Joints controlled by default (the Panda's fingers are left out and locked)."""
    if robot not in _ROBOTS:
        raise ModelError(f"unknown robot {robot!r}; known: {', '.join(_ROBOTS)}")
    return _ROBOTS[robot][1]


@dataclass(frozen=True)
class UrdfSource:
    """Where a node's URDF comes from, as its ``urdf_path`` / ``robot_description`` say."""

    #: the URDF file, or None when the XML text came in ``robot_description``
    path: Path | None
    #: the XML text when it came in ``robot_description``, else None (read on demand)
    xml: str | None
    #: the named default robot (``iiwa``, ``panda``) or None
    robot: str | None

    @property
    def path_or_xml(self) -> str:
        """What pinocchio's loaders take: the file path, or the XML text."""
        return self.xml if self.xml is not None else str(self.path)

    @property
    def source(self) -> str:
        """For logs: the file, or ``robot_description``."""
        return "robot_description" if self.xml is not None else str(self.path)

    @property
    def mesh_dirs(self) -> tuple[str, ...]:
        """The file's folder, where relative mesh paths are resolved."""
        if self.path is not None and self.path.is_file():
            return (str(self.path.resolve().parent),)
        return ()

    def text(self) -> str:
        """The URDF XML; ConfigError naming ``urdf_path`` if the file cannot be read."""
        if self.xml is not None:
            return self.xml
        assert self.path is not None
        try:
            return self.path.read_text()
        except OSError as exc:
            raise ConfigError("urdf_path", str(self.path), f"must be readable ({exc})") from exc


def resolve_urdf(urdf_path_param: str, robot_description: str) -> UrdfSource:
    """Validate the ``urdf_path`` and ``robot_description`` parameters of either node.

    ``robot_description`` (XML text) wins when set; ``urdf_path`` is a file or a default
    robot's name, and empty means the iiwa. A named robot's file stays known even with a
    description, so relative mesh paths in the text still resolve next to it.
    """
    robot: str | None = None
    path: Path | None = None
    if urdf_path_param == "" or urdf_path_param in robot_names():
        robot = urdf_path_param or "iiwa"
        try:
            path = urdf_path(robot)
        except ModelError as exc:
            raise ConfigError("urdf_path", urdf_path_param, str(exc)) from None
    else:
        path = Path(urdf_path_param).expanduser()
    if robot_description.strip():
        if not robot_description.lstrip().startswith("<"):
            raise ConfigError(
                "robot_description", robot_description[:40] + "...", "must be URDF XML text"
            )
        return UrdfSource(path, robot_description, None)
    if not path.is_file():
        raise ConfigError(
            "urdf_path",
            urdf_path_param,
            f"must be an existing URDF file or one of: {', '.join(robot_names())}",
        )
    return UrdfSource(path, None, robot)
