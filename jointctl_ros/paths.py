"""Where the package's files are: the source checkout, or an installed share folder."""

from __future__ import annotations

from pathlib import Path

PACKAGE = "jointctl_ros"

#: the folder holding ``jointctl_ros/`` and ``sim_bridge/``; in a source checkout (and an
#: editable install) it is the repository root, with package.xml, config/ and docs/
SOURCE_ROOT = Path(__file__).resolve().parent.parent


def is_source_checkout() -> bool:
    """True when the package runs from its repository (package.xml and config/ beside it)."""
    return (SOURCE_ROOT / "package.xml").is_file() and (SOURCE_ROOT / "config").is_dir()
