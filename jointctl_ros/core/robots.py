"""The robot registry: one validated record per robot (config/robots/*.yaml), and both
nodes' urdf_path / robot_description rules."""

from __future__ import annotations

import functools
import importlib.util
import math
import os
import re
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import yaml

from jointctl_ros.core.exceptions import ConfigError, ModelError

#: extra folders of robot records, os.pathsep-separated, searched before the package's
ROBOTS_PATH_ENV = "JOINTCTL_ROBOTS_PATH"
#: the robot an empty ``urdf_path`` means
DEFAULT_ROBOT = "iiwa"
#: a record's file name (without .yaml) is the robot's name: it must not read as a path
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]*$")
_FIELDS = ("description", "urdf", "joints", "home", "end_effector", "locked", "params")
_REQUIRED = ("urdf", "joints", "home", "end_effector")


@dataclass(frozen=True)
class RobotRecord:
    """One robot of the registry, as its record file ``<name>.yaml`` describes it."""

    name: str
    #: the record file
    source: Path
    description: str
    #: the URDF's path inside pybullet_data, or None when it is a file of its own
    pybullet_data_urdf: str | None
    #: the URDF file when it is not in pybullet_data, else None
    urdf_file: Path | None
    #: controlled joints, in command order
    joints: tuple[str, ...]
    #: the home pose [rad or m], one per joint: the experiments' goal, and the bridge's
    #: start when the record names no params file
    home: tuple[float, ...]
    #: the link at the end of the controlled chain (where a push is applied)
    end_effector: str
    #: uncontrolled joints and their positions [rad or m], welded in both nodes' models
    locked: tuple[tuple[str, float], ...]
    #: the params file of both nodes, or None: their parameters derive from this record
    params: Path | None

    @property
    def urdf_path(self) -> Path:
        """The URDF file (pybullet_data's folder is found without importing pybullet)."""
        if self.urdf_file is not None:
            return self.urdf_file
        assert self.pybullet_data_urdf is not None
        return pybullet_data_path() / self.pybullet_data_urdf

    @property
    def locked_positions(self) -> dict[str, float]:
        return dict(self.locked)


def pybullet_data_path() -> Path:
    """Folder of the ``pybullet_data`` package, found without importing pybullet."""
    spec = importlib.util.find_spec("pybullet_data")
    if spec is None or spec.origin is None:
        raise ModelError("pybullet_data is not installed; install the 'pybullet' wheel")
    return Path(spec.origin).parent


def config_dir() -> Path | None:
    """The package's config folder: the source checkout's, else an install prefix's
    ``share/jointctl_ros/config`` (above this file, or Python's prefix); None if neither."""
    here = Path(__file__).resolve()
    checkout = here.parents[2] / "config"
    if (here.parents[2] / "package.xml").is_file() and checkout.is_dir():
        return checkout
    for prefix in (*here.parents, Path(sys.prefix)):
        candidate = prefix / "share" / "jointctl_ros" / "config"
        if candidate.is_dir():
            return candidate
    return None


def search_dirs() -> tuple[Path, ...]:
    """Folders of robot records: those of ``$JOINTCTL_ROBOTS_PATH``, then the package's
    ``config/robots``."""
    dirs: list[Path] = []
    for entry in os.environ.get(ROBOTS_PATH_ENV, "").split(os.pathsep):
        if not entry:
            continue
        folder = Path(entry).expanduser().resolve()
        if not folder.is_dir():
            raise ConfigError(ROBOTS_PATH_ENV, entry, "every entry must be a folder")
        dirs.append(folder)
    shipped = config_dir()
    if shipped is not None and (shipped / "robots").is_dir():
        dirs.append((shipped / "robots").resolve())
    return tuple(dict.fromkeys(dirs))


def registry() -> Mapping[str, RobotRecord]:
    """Every robot record of :func:`search_dirs`, by name; each file read and validated
    once (again only when it changes)."""
    files = []
    for folder in search_dirs():
        for path in sorted(folder.glob("*.yaml")):
            stat = path.stat()
            files.append((path, stat.st_mtime_ns, stat.st_size))
    return _registry(tuple(files))


@functools.lru_cache(maxsize=8)
def _registry(files: tuple[tuple[Path, int, int], ...]) -> Mapping[str, RobotRecord]:
    found: dict[str, RobotRecord] = {}
    for path, _mtime, _size in files:
        record = read_record(path)
        if record.name in found:
            raise ConfigError(
                f"{path}",
                record.name,
                f"a robot of this name is already defined in {found[record.name].source}",
            )
        found[record.name] = record
    return MappingProxyType(found)


def robot_names() -> tuple[str, ...]:
    return tuple(registry())


def robot(name: str) -> RobotRecord:
    """The record of ``name``; ModelError naming the known robots if there is none."""
    records = registry()
    if name not in records:
        where = ", ".join(str(d) for d in search_dirs()) or "no folder"
        raise ModelError(
            f"unknown robot {name!r}; known: {', '.join(records) or 'none'} (records "
            f"<name>.yaml in {where}; more folders in ${ROBOTS_PATH_ENV})"
        )
    return records[name]


def urdf_path(name: str) -> Path:
    """URDF file of a robot of the registry."""
    return robot(name).urdf_path


def default_joints(name: str) -> tuple[str, ...]:
    """Joints controlled by default (the Panda's fingers are left out and locked)."""
    return robot(name).joints


def read_record(path: Path) -> RobotRecord:
    """A record file -> a RobotRecord; ConfigError naming the file, the field and the rule."""
    name = path.stem

    def refuse(field: str, value: Any, rule: str) -> ConfigError:
        return ConfigError(f"{path}: {field}", value, rule)

    if not _NAME.match(name):
        raise refuse("name", name, "the file name must be a letter, then letters, digits, _ or -")
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise refuse("file", str(path), f"must be a readable YAML file ({exc})") from None
    if not isinstance(doc, dict):
        raise refuse("file", doc, f"must map the fields {', '.join(_FIELDS)}")
    for key in doc:
        if key not in _FIELDS:
            raise refuse(
                str(key), doc[key], f"is not a field of a robot record ({', '.join(_FIELDS)})"
            )
    for key in _REQUIRED:
        if key not in doc:
            raise refuse(key, None, "is required")
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise refuse("description", description, "must be a string")
    in_data, urdf_file = _urdf(doc["urdf"], path, refuse)
    joints = _names(doc["joints"], "joints", refuse)
    if not joints:
        raise refuse("joints", doc["joints"], "needs at least one joint")
    home = doc["home"]
    if not isinstance(home, list) or len(home) != len(joints) or not all(map(_finite, home)):
        raise refuse("home", home, f"needs one finite number per joint ({len(joints)})")
    end_effector = doc["end_effector"]
    if not isinstance(end_effector, str) or not end_effector:
        raise refuse("end_effector", end_effector, "must be a link name")
    locked_doc = doc.get("locked") or {}
    if not isinstance(locked_doc, dict) or not all(map(_finite, locked_doc.values())):
        raise refuse("locked", locked_doc, "must map joint names to finite positions")
    _names(list(locked_doc), "locked", refuse)
    both = [j for j in locked_doc if j in joints]
    if both:
        raise refuse("locked", both, "a joint cannot be controlled and locked")
    params = doc.get("params")
    params_path: Path | None = None
    if params is not None:
        if not isinstance(params, str) or not params:
            raise refuse("params", params, "must be a params file path (relative to the record)")
        params_path = (path.parent / params).resolve()
        if not params_path.is_file():
            raise refuse("params", params, f"must name an existing file ({params_path})")
    return RobotRecord(
        name=name,
        source=path.resolve(),
        description=description,
        pybullet_data_urdf=in_data,
        urdf_file=urdf_file,
        joints=tuple(joints),
        home=tuple(float(x) for x in home),
        end_effector=end_effector,
        locked=tuple((str(j), float(x)) for j, x in locked_doc.items()),
        params=params_path,
    )


def _finite(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


_Refuse = Callable[[str, Any, str], ConfigError]


def _names(value: Any, field: str, refuse: _Refuse) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(x, str) and x for x in value):
        raise refuse(field, value, "must be a list of joint names")
    if len(set(value)) != len(value):
        raise refuse(field, value, "no joint may be listed twice")
    return value


def _urdf(value: Any, path: Path, refuse: _Refuse) -> tuple[str | None, Path | None]:
    """(path inside pybullet_data, None) or (None, file) from the record's ``urdf``."""
    rule = "must be {pybullet_data: <path inside it>} or {file: <path, relative to the record>}"
    if not isinstance(value, dict) or len(value) != 1:
        raise refuse("urdf", value, rule)
    ((kind, where),) = value.items()
    if kind not in ("pybullet_data", "file") or not isinstance(where, str) or not where:
        raise refuse("urdf", value, rule)
    if kind == "file":
        urdf_file = (path.parent / Path(where).expanduser()).resolve()
        if not urdf_file.is_file():
            raise refuse("urdf", value, f"must name an existing file ({urdf_file})")
        return None, urdf_file
    inner = Path(where)
    if inner.is_absolute() or ".." in inner.parts:
        raise refuse("urdf", value, "a pybullet_data path must stay inside pybullet_data")
    return where, None


@dataclass(frozen=True)
class UrdfSource:
    """Where a node's URDF comes from, as its ``urdf_path`` / ``robot_description`` say."""

    #: the URDF file, or None when the XML text came in ``robot_description``
    path: Path | None
    #: the XML text when it came in ``robot_description``, else None (read on demand)
    xml: str | None
    #: the robot of the registry ``urdf_path`` named, or None
    robot: str | None

    @property
    def record(self) -> RobotRecord | None:
        """The registry's record of :attr:`robot`, or None."""
        return robot(self.robot) if self.robot is not None else None

    def default_joints(self) -> list[str] | None:
        """The named robot's joints (for an empty ``joints``), else None."""
        record = self.record
        return list(record.joints) if record is not None else None

    def default_locked(self, joints: Sequence[str]) -> dict[str, float]:
        """The named robot's locked joints that are not among ``joints`` (for an empty
        ``locked_joints``); none for a file or a description."""
        record = self.record
        if record is None:
            return {}
        return {name: x for name, x in record.locked if name not in joints}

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

    ``robot_description`` (XML text) wins when set; ``urdf_path`` is a file or the name
    of a robot of the registry, and empty means the iiwa. A named robot's file stays known
    even with a description, so relative mesh paths in the text still resolve next to it.
    """
    robot: str | None = None
    path: Path | None = None
    if urdf_path_param == "" or urdf_path_param in robot_names():
        robot = urdf_path_param or DEFAULT_ROBOT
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
