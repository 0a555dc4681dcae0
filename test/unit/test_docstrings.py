"""Every module's docstring is one paragraph of at most two lines (CONTRIBUTING.md)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from jointctl_ros.paths import SOURCE_ROOT

FOLDERS = ("jointctl_ros", "sim_bridge", "bench", "test")
MAX_LINES = 2


def modules() -> list[Path]:
    return sorted(p for folder in FOLDERS for p in (SOURCE_ROOT / folder).rglob("*.py"))


def problem(path: Path) -> str | None:
    """Why the module's docstring breaks the rule, or None."""
    text = path.read_text(encoding="utf-8")
    if not text.strip():
        return None  # an empty package marker
    doc = ast.get_docstring(ast.parse(text, str(path)), clean=True)
    if doc is None:
        return "has no module docstring"
    lines = doc.strip().splitlines()
    if len(lines) > MAX_LINES or any(not line.strip() for line in lines):
        return (
            f"has a module docstring of {len(lines)} lines; it must be one paragraph of at "
            f"most {MAX_LINES} lines saying what the module holds (move the rest to the docs, "
            "the class or function it is about, or a comment)"
        )
    return None


@pytest.mark.parametrize("path", modules(), ids=lambda p: str(p.relative_to(SOURCE_ROOT)))
def test_module_docstring_is_one_or_two_lines(path: Path) -> None:
    found = problem(path)
    assert found is None, f"{path.relative_to(SOURCE_ROOT)} {found}"


def test_the_rule_itself(tmp_path: Path) -> None:
    cases = {
        '"""One line."""\n': None,
        '"""Two lines,\nat most."""\n': None,
        '"""One.\n\nMore after a blank line."""\n': "one paragraph",
        '"""One,\ntwo,\nthree."""\n': "3 lines",
        "import os\n": "no module docstring",
        "": None,
    }
    for text, expected in cases.items():
        path = tmp_path / "m.py"
        path.write_text(text, encoding="utf-8")
        found = problem(path)
        assert (found is None) if expected is None else (found and expected in found), text
