"""``bringup`` picks its ROS domain as a user needs it: the one in ``ROS_DOMAIN_ID``, else
a free non-zero one of its own, and prints the line a second terminal needs to join."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from jointctl_ros.ros.domains import try_lock
from test.support.bringup import STARTED, Bringup, bringup, wait_both_nodes_up
from test.support.client import RosClient
from test.support.recorder import record_topics

# Never 0, every ROS program's default. What the children really got is read from their
# environment in /proc once they run, and a client in the printed domain reaches them.

EXPORT = re.compile(r"^\s*export ROS_DOMAIN_ID=(\d+) ROS_AUTOMATIC_DISCOVERY_RANGE=(\S+)$")


def environ(pid: int) -> dict[str, str]:
    """The environment ``pid`` was started with."""
    raw = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
    return dict(entry.decode().split("=", 1) for entry in raw if b"=" in entry)


def export_line(run: Bringup) -> re.Match[str]:
    line = run.wait_line(lambda text: EXPORT.match(text) is not None, 60, "the export line")
    match = EXPORT.match(line)
    assert match is not None
    return match


def children_env(run_lines: list[str]) -> dict[str, dict[str, str]]:
    return {m[1]: environ(int(m[2])) for m in map(STARTED.search, run_lines) if m}


def test_without_a_domain_bringup_claims_a_free_one_and_prints_the_export(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    with bringup([], None) as run:
        export = export_line(run)
        domain = int(export[1])
        assert domain != 0, run.text()
        assert export[2] == "LOCALHOST", run.text()
        held = try_lock(domain)
        assert held is None, f"bringup did not hold the lock of domain {domain}"
        wait_both_nodes_up(run)
        for name, env in children_env(run.lines).items():
            assert env.get("ROS_DOMAIN_ID") == str(domain), (name, run.text())
            assert env.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST", name
        # What the export line is for: a client in that domain reaches the controller.
        with RosClient(domain) as client:
            rec = record_topics(client).listen_status()
            rec.wait_status(lambda s: s["state"] == "running", 60.0, "running")


def test_bringup_uses_the_domain_of_the_environment(ros_domain: int) -> None:
    with bringup([], ros_domain) as run:
        export = export_line(run)
        assert int(export[1]) == ros_domain, run.text()
        assert f"ROS_DOMAIN_ID={ros_domain} (from your environment)" in run.text()
        wait_both_nodes_up(run)
        children = children_env(run.lines)
        assert set(children) == {"sim_bridge", "controller"}, run.text()
        for name, env in children.items():
            assert env.get("ROS_DOMAIN_ID") == str(ros_domain), name


def test_a_malformed_domain_in_the_environment_is_refused(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", "seven")
    with bringup([], None) as run:
        code = run.finish(timeout=60)
        assert code == 2, run.text()
        assert "ROS_DOMAIN_ID='seven' is not a domain id in 0..232" in run.text()
        assert STARTED.search(run.text()) is None, "bringup started nodes anyway"
