"""What a release promises: one version everywhere, the changelog, the licence, --version."""

from __future__ import annotations

import ast
import datetime
import importlib
import re
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

import jointctl_ros
from jointctl_ros.paths import SOURCE_ROOT as REPO

#: a version heading as catkin_generate_changelog writes it
HEADING = re.compile(r"^(\d+\.\d+\.\d+) \((\d{4}-\d{2}-\d{2})\)$")


def console_scripts() -> dict[str, str]:
    """name -> "module:function" of setup.py's console_scripts, read from its source."""
    tree = ast.parse((REPO / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values, strict=True):
                if isinstance(key, ast.Constant) and key.value == "console_scripts":
                    entries = ast.literal_eval(value)
                    pairs = (entry.split("=", 1) for entry in entries)
                    return {name.strip(): target.strip() for name, target in pairs}
    raise AssertionError("setup.py has no console_scripts")


def setup_py(*options: str) -> list[str]:
    result = subprocess.run(
        [sys.executable, "setup.py", *options],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    return result.stdout.strip().splitlines()[-len(options) :]


def changelog_entries() -> list[tuple[str, datetime.date, list[str]]]:
    """(version, date, bullet lines) per entry, in file order; checks the layout."""
    lines = (REPO / "CHANGELOG.rst").read_text().splitlines()
    title = "Changelog for package jointctl_ros"
    assert lines[:3] == ["^" * len(title), title, "^" * len(title)]
    entries: list[tuple[str, datetime.date, list[str]]] = []
    for i, line in enumerate(lines):
        match = HEADING.match(line)
        if match:
            assert lines[i + 1] == "-" * len(line), f"underline of {line!r}"
            date = datetime.date.fromisoformat(match[2])
            entries.append((match[1], date, []))
        elif entries and line.startswith("* "):
            entries[-1][2].append(line)
    assert entries, "CHANGELOG.rst has no version heading"
    return entries


def test_one_version_everywhere() -> None:
    """The version is written once (``jointctl_ros.__version__``); package.xml, setup.py (as
    setuptools evaluates it) and the top entry of CHANGELOG.rst must agree with it.
    """
    version = jointctl_ros.__version__
    assert re.fullmatch(r"\d+\.\d+\.\d+", version)
    assert ET.parse(REPO / "package.xml").getroot().findtext("version") == version
    assert setup_py("--version") == [version]
    assert changelog_entries()[0][0] == version, "the top changelog entry must be this version"


def test_changelog_entries_are_newest_first_and_not_empty() -> None:
    entries = changelog_entries()
    versions = [tuple(int(x) for x in v.split(".")) for v, _d, _b in entries]
    assert versions == sorted(versions, reverse=True) and len(set(versions)) == len(versions)
    dates = [d for _v, d, _b in entries]
    assert dates == sorted(dates, reverse=True)
    assert all(bullets for _v, _d, bullets in entries)


def test_licence_is_declared_once_and_shipped() -> None:
    text = (REPO / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text
    assert "END OF TERMS AND CONDITIONS" in text
    [element] = ET.parse(REPO / "package.xml").getroot().findall("license")
    assert (element.text, element.get("file")) == ("Apache-2.0", "LICENSE")
    assert setup_py("--license") == ["Apache-2.0"]
    readme = (REPO / "README.md").read_text()
    assert "Apache-2.0" in readme.split("## License", 1)[1] and "(LICENSE)" in readme


@pytest.mark.parametrize("script", sorted(console_scripts()))
def test_version_option_prints_and_exits_0_without_ros(
    script: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import rclpy

    module, function = console_scripts()[script].split(":")
    main = getattr(importlib.import_module(module), function)
    monkeypatch.setattr(sys, "argv", [script, "--version"])
    try:
        code = main()
    except SystemExit as exc:  # argparse's version action
        code = exc.code
    assert code == 0
    assert capsys.readouterr().out == f"jointctl_ros {jointctl_ros.__version__}\n"
    assert not rclpy.ok(), f"{script} --version initialised rclpy"
