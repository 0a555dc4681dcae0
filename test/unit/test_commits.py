"""Every commit after the base keeps the commit message rule; the rule's own cases."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
import yaml

from jointctl_ros.paths import SOURCE_ROOT
from test.support.commits import BASE, MAX_SUBJECT, commits_after, main, message_problem


def test_every_commit_after_the_base_has_a_short_subject() -> None:
    known = subprocess.run(
        ["git", "cat-file", "-e", f"{BASE}^{{commit}}"], cwd=SOURCE_ROOT, capture_output=True
    )
    assert known.returncode == 0, (
        f"commit {BASE} is not in this clone's history (a shallow clone?): "
        "`git fetch --unshallow` gets it"
    )
    bad = [
        f"{sha}: {problem}"
        for sha, message in commits_after(BASE, SOURCE_ROOT)
        if (problem := message_problem(message))
    ]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize(
    ("message", "problem"),
    [
        ("Short subject\n\nThe detail.\n", None),
        ("Short subject\n", None),
        ("x" * MAX_SUBJECT + "\n", None),
        ("# a comment git strips\nShort subject\n", None),
        ("x" * (MAX_SUBJECT + 1) + "\n", f"has {MAX_SUBJECT + 1} characters, at most 72"),
        ("Subject\nrunning on\n", "followed by a blank line"),
        ("\n# only comments\n", "empty"),
    ],
)
def test_the_rule(message: str, problem: str | None) -> None:
    found = message_problem(message)
    assert (found is None) if problem is None else (found is not None and problem in found)


def test_the_hook_refuses_a_long_subject(tmp_path: Path) -> None:
    path = tmp_path / "COMMIT_EDITMSG"
    path.write_text("y" * 80 + "\n\nbody\n", encoding="utf-8")
    assert main([str(path)]) == 1
    path.write_text("Fine subject\n\nbody\n", encoding="utf-8")
    assert main([str(path)]) == 0


def test_the_hook_is_installed_for_commit_messages() -> None:
    config = yaml.safe_load((SOURCE_ROOT / ".pre-commit-config.yaml").read_text())
    assert "commit-msg" in config["default_install_hook_types"]
    hooks = [hook for repo in config["repos"] for hook in repo["hooks"]]
    [hook] = [hook for hook in hooks if hook.get("stages") == ["commit-msg"]]
    assert hook["entry"] == ".venv/bin/python -m test.support.commits"
