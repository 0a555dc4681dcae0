"""The commit message rule (subject of at most 72 characters, then a blank line) and its hook."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

MAX_SUBJECT = 72
#: commits after this one keep the rule; the history before it predates the rule
BASE = "ed84126"


def message_problem(message: str) -> str | None:
    """What breaks the rule in a commit message, or None. Git's comment lines are ignored."""
    lines = [line for line in message.splitlines() if not line.startswith("#")]
    while lines and not lines[0].strip():
        lines.pop(0)
    if not lines:
        return "the message is empty"
    subject = lines[0]
    if len(subject) > MAX_SUBJECT:
        return (
            f"the subject has {len(subject)} characters, at most {MAX_SUBJECT}: put the "
            f"detail in the body, after a blank line ({subject[:40]!r}...)"
        )
    if len(lines) > 1 and lines[1].strip():
        return "the subject must be one line, followed by a blank line before the body"
    return None


def commits_after(base: str, repo: Path) -> list[tuple[str, str]]:
    """(short hash, message) of every commit reachable from HEAD and not from ``base``."""
    out = subprocess.run(
        ["git", "log", "--format=%h%x00%B%x01", f"{base}..HEAD"],
        cwd=repo,
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    ).stdout
    commits = []
    for record in out.split("\x01"):
        if record.strip():
            sha, message = record.lstrip("\n").split("\x00", 1)
            commits.append((sha, message))
    return commits


def main(argv: Sequence[str] | None = None) -> int:
    """The commit-msg hook: check the message file git passes; exit 1 naming the problem."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m test.support.commits <commit message file>", file=sys.stderr)
        return 2
    problem = message_problem(Path(args[0]).read_text(encoding="utf-8"))
    if problem:
        print(f"commit message: {problem}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
