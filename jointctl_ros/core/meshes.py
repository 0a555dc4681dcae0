"""URDF mesh file names to files on disk (ROS-free: a caller in a ROS workspace passes
the lookup of a package's share folder)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path


def resolve_mesh(
    name: str,
    dirs: Sequence[Path],
    package_share: Callable[[str], Path | None] | None = None,
) -> str | None:
    """An absolute path for a URDF mesh file name, or None when it is nowhere.

    A mesh is named ``/abs/path``, ``file:///abs/path``, ``package://<pkg>/<rest>`` or a
    path relative to the URDF; :func:`resolve_mesh` tries an installed package's share
    folder for ``package://`` names (``package_share``, when given), then each search folder
    with the name as given and, for ``package://<pkg>/<rest>``, with ``<rest>`` alone
    (meshes shipped next to the URDF).
    """
    if name.startswith("file://"):
        name = name[len("file://") :]
    if name.startswith("/"):
        return name if Path(name).is_file() else None
    candidates = []
    if name.startswith("package://"):
        rel = name[len("package://") :]
        package, _, rest = rel.partition("/")
        share = package_share(package) if rest and package_share is not None else None
        if share is not None and (share / rest).is_file():
            return str(share / rest)
        candidates.append(rel)
        if rest:
            candidates.append(rest)  # package://<pkg>/<rest> next to the URDF
    else:
        candidates.append(name)
    for folder in dirs:
        for candidate in candidates:
            path = folder / candidate
            if path.is_file():
                return str(path.resolve())
    return None
