"""Shared test fixtures: an isolated ROS domain per test, loopback-only DDS, and one
temporary folder per run for every node log.

The run folder is made by the xdist controller (or the only process) before any worker
starts, so workers inherit it through ``JOINTCTL_LOG_DIR``; pytest's ``tmp_path`` folders
go under it too. It is removed when every test
passed and kept, with its path printed, when one failed: the logs of the failing nodes
are what to read then.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

from jointctl_ros.tools.processes import LOG_DIR_ENV
from test.support.domains import claim_domain

# DDS must never leave this machine, in any process the tests start.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)

_run_dir: Path | None = None  # set only in the process that made the folder


def pytest_configure(config: pytest.Config) -> None:
    global _run_dir
    if os.environ.get(LOG_DIR_ENV):
        return  # a worker (inherited) or a caller who chose the folder
    _run_dir = Path(tempfile.mkdtemp(prefix="jointctl-test-run-"))
    os.environ[LOG_DIR_ENV] = str(_run_dir)
    if config.option.basetemp is None:
        # tmp_path folders too (xdist gives each worker a subfolder of it)
        config.option.basetemp = str(_run_dir / "tmp")


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if _run_dir is None or not _run_dir.exists():
        return
    if exitstatus in (pytest.ExitCode.OK, pytest.ExitCode.NO_TESTS_COLLECTED):
        shutil.rmtree(_run_dir, ignore_errors=True)
        return
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        reporter.write_line(f"node logs of this run kept in {_run_dir}")


@pytest.fixture
def ros_domain() -> Iterator[int]:
    """A ROS_DOMAIN_ID no other test running at the same time uses (also set in os.environ)."""
    previous = os.environ.get("ROS_DOMAIN_ID")
    with claim_domain() as domain:
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        try:
            yield domain
        finally:
            if previous is None:
                os.environ.pop("ROS_DOMAIN_ID", None)
            else:
                os.environ["ROS_DOMAIN_ID"] = previous
