"""The test harness itself: a failing run names every failing test and the folder of the
kept logs, and ends without a traceback of its own."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from jointctl_ros.paths import SOURCE_ROOT
from jointctl_ros.ros.processes import LOG_DIR_ENV

SAMPLE = """
def test_fails_after_writing(tmp_path):
    (tmp_path / "evidence.txt").write_text("kept for the reader")
    assert 1 == 2, "meant to fail"


def test_fails_with_an_empty_tmp_path(tmp_path):
    assert tmp_path.is_dir() and False, "meant to fail"


def test_passes(tmp_path):
    (tmp_path / "scratch.txt").write_text("goes with the passing test")
"""
KEPT = re.compile(r"^node logs of this run kept in (\S+)$", re.MULTILINE)


def run_sample(folder: Path, *options: str) -> subprocess.CompletedProcess[str]:
    (folder / "test_sample.py").write_text(SAMPLE)
    # The inner run makes its own run folder: nothing of this session's may leak in.
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_")}
    env.pop(LOG_DIR_ENV, None)
    cmd = [
        sys.executable, "-m", "pytest", "-p", "test.conftest", "-p", "no:cacheprovider",
        "-c", str(SOURCE_ROOT / "pyproject.toml"), "--rootdir", str(folder),
        *options, str(folder / "test_sample.py"),
    ]  # fmt: skip
    return subprocess.run(
        cmd, cwd=SOURCE_ROOT, env=env, capture_output=True, text=True, timeout=240
    )


@pytest.mark.parametrize("options", [(), ("-n", "2")], ids=["serial", "xdist"])
def test_a_failing_run_names_its_failures_and_the_kept_logs(
    tmp_path: Path, options: tuple[str, ...]
) -> None:
    """A small generated test file runs in a pytest subprocess with this suite's
    ``test/conftest.py`` as a plugin and the project's pytest settings (pyproject.toml:
    ``tmp_path`` folders of failing tests kept), alone and on two xdist workers. Its failing
    tests use ``tmp_path``, one leaving its folder empty: pytest's ``*current`` links to
    such folders are what a clean-up must not trip over.
    """
    done = run_sample(tmp_path, *options)
    out = done.stdout + done.stderr
    kept = KEPT.search(done.stdout)
    try:
        assert "INTERNALERROR" not in out, out
        assert "Traceback (most recent call last)" not in out, out
        assert done.returncode == pytest.ExitCode.TESTS_FAILED, out
        for name in ("test_fails_after_writing", "test_fails_with_an_empty_tmp_path"):
            assert re.search(rf"^FAILED \S*test_sample\.py::{name}\b", done.stdout, re.M), out
        assert "1 passed" in done.stdout, out
        assert kept is not None, f"no line names the kept log folder:\n{out}"
        folder = Path(kept[1])
        files = {p.name for p in folder.rglob("*") if p.is_file()}
        assert "evidence.txt" in files, f"the failing test's tmp_path is not in {folder}"
        assert "scratch.txt" not in files, "the passing test's tmp_path was kept"
        dangling = [p for p in folder.rglob("*") if p.is_symlink() and not p.exists()]
        assert not dangling, f"dangling links left in {folder}: {dangling}"
    finally:
        if kept is not None:
            shutil.rmtree(kept[1], ignore_errors=True)
