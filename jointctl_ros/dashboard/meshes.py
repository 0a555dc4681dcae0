"""The URDF as a drawable robot: yourdfpy/trimesh with mesh paths resolved (no ROS calls)."""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from jointctl_ros.core import robots
from jointctl_ros.core.meshes import resolve_mesh


def search_dirs(urdf_path: str = "") -> list[Path]:
    """Folders to resolve relative mesh names in: ``urdf_path``'s, then the defaults'.

    ``robot_description`` carries only text, so a mesh named ``meshes/link_0.obj`` or
    ``package://meshes/visual/link1.obj`` has to be found on disk: next to ``urdf_path`` if
    that is a file, in an installed ROS package's share folder for ``package://<pkg>/...``,
    then in the folders of the default robots and in pybullet_data (where the iiwa and Panda
    files live).
    """
    dirs: list[Path] = []
    if urdf_path:
        try:
            source = robots.resolve_urdf(urdf_path, "")
        except Exception:  # a bad path only loses this folder; the others still apply
            source = None
        if source is not None and source.path is not None:
            dirs.append(source.path.resolve().parent)
    try:
        for name in robots.robot_names():
            folder = robots.urdf_path(name).parent
            if folder not in dirs:
                dirs.append(folder)
        dirs.append(robots.pybullet_data_path())
    except Exception:  # pybullet_data missing: only urdf_path's folder (a real robot)
        pass
    return dirs


def _package_share(package: str) -> Path | None:
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory(package))
    except Exception:  # not a ROS workspace, or no such package
        return None


def load_robot(urdf_xml: str, dirs: Sequence[Path]) -> tuple[Any, list[str]]:
    """A ``yourdfpy.URDF`` with visual meshes loaded, and the mesh names not found (those
    links are drawn without them).

    Raises:
        ValueError: the text is not a URDF yourdfpy can read.
    """
    import yourdfpy

    missing: list[str] = []

    def handler(fname: str) -> str:
        path = resolve_mesh(fname, dirs, _package_share)
        if path is None:
            missing.append(fname)
            return fname  # yourdfpy then skips the geometry with a warning of its own
        return path

    try:
        robot = yourdfpy.URDF.load(
            io.StringIO(urdf_xml),
            filename_handler=handler,
            build_scene_graph=True,
            load_meshes=True,
            build_collision_scene_graph=False,
            load_collision_meshes=False,
        )
    except Exception as exc:
        raise ValueError(f"robot_description is not a URDF yourdfpy can read ({exc})") from exc
    return robot, missing
