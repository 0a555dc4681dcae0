"""``bringup`` as a user runs it: a real process tree, stopped cleanly, nothing left behind."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from jointctl_ros.core.robots import ROBOTS_PATH_ENV
from jointctl_ros.paths import SOURCE_ROOT
from jointctl_ros.ros.processes import ros_env
from test.support.bringup import bringup, group_alive, wait_both_nodes_up
from test.support.third_robot import add_robot

SUMMARY = re.compile(r"\[demo\] t_sim=\s*([\d.]+) s .* max_e=([\d.e+-]+) rad .* state=(\w+)")


def test_demo_run_exits_cleanly_and_tracks(ros_domain: int, tmp_path: Path) -> None:
    args = ["--demo", "--duration", "12", "--mode", "lockstep", "--domain-id", str(ros_domain)]
    with bringup([*args, "--log-dir", str(tmp_path)], ros_domain) as run:
        code = run.finish(timeout=60)
        out = run.text()
        children = run.children()
        assert code == 0, out
        assert set(children) == {"sim_bridge", "controller"}, out
        for name, pid in children.items():
            assert not group_alive(pid), f"{name} (pid {pid}) survived bringup"
        assert (tmp_path / "controller.log").read_text().strip(), "controller log is empty"
        running = [m for m in map(SUMMARY.search, run.lines) if m and m[3] == "running"]
        assert len(running) >= 2, f"too few tracking summaries:\n{out}"
        errors = sorted(float(m[2]) for m in running)
        typical, worst = errors[len(errors) // 2], errors[-1]
        print(
            f"bringup demo: {len(running)} summaries, max |e| {typical:.1e} (median), {worst:.1e}"
        )
        # Inverse dynamics tracks the 0.23-rad swing to ~1e-4 rad. On a loaded machine the
        # bridge's wall-clock watchdog (command_timeout) can brake the arm for a moment in
        # lockstep; that second's error is bounded by the swing, not by the law.
        assert typical < 2e-3, f"typical tracking error {typical} rad in the demo:\n{out}"
        assert worst < 0.1, f"tracking error {worst} rad in the demo:\n{out}"
        assert "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST" in out
        assert "all processes stopped cleanly" in out


def log_folder(out: str) -> Path:
    """The default log folder bringup printed at its start."""
    match = re.search(r"logs in (\S+)", out)
    assert match, out
    return Path(match[1])


def test_sigterm_stops_everything_on_a_third_robot_added_by_one_file(
    ros_domain: int, tmp_path: Path
) -> None:
    """The robot is the xArm 6 of a record in a folder of $JOINTCTL_ROBOTS_PATH, without a
    params file: bringup writes both nodes' parameters from the record, the nodes find
    the robot by its name, and the loop tracks the demo before SIGTERM stops it all."""
    add_robot(tmp_path)
    args = ["--config", "xarm6", "--demo", "--domain-id", str(ros_domain)]
    with bringup(args, ros_domain, **{ROBOTS_PATH_ENV: str(tmp_path)}) as run:

        def tracking(line: str) -> bool:
            m = SUMMARY.search(line)
            return bool(m and m[3] == "running" and float(m[1]) > 0.5 and "goals=0" not in line)

        line = run.wait_line(tracking, 90, "a demo summary of the running xArm")
        print(f"bringup on the third robot: {line}")
        match = SUMMARY.search(line)
        assert match and float(match[2]) < 0.05, run.text()
        children = run.children()
        assert all(group_alive(pid) for pid in children.values())
        run.proc.send_signal(signal.SIGTERM)
        code = run.finish(timeout=15)
        assert code == 0, run.text()
        assert "SIGTERM received" in run.text()
        for name, pid in children.items():
            assert not group_alive(pid), f"{name} (pid {pid}) survived SIGTERM to bringup"
        # A clean stop leaves nothing behind in the default log folder.
        assert not log_folder(run.text()).exists(), run.text()


def test_child_crash_is_reported(ros_domain: int) -> None:
    with bringup(["--domain-id", str(ros_domain)], ros_domain) as run:
        wait_both_nodes_up(run)
        children = run.children()
        os.killpg(children["sim_bridge"], signal.SIGKILL)
        code = run.finish(timeout=20)
        out = run.text()
        assert code == 1, out
        assert "sim_bridge exited unexpectedly" in out
        assert "last lines of" in out and "simulating" in out  # the tail of its log
        assert not group_alive(children["controller"])
        # A failure keeps the logs, and says where.
        folder = log_folder(out)
        assert (folder / "sim_bridge.log").exists() and f"logs kept in {folder}" in out, out


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "no such params file"),
        ("sim_bridge:\n  ros__parameters: {}\n", "no 'joint_space_controller: ros__parameters:'"),
        ("[1, 2", "cannot read"),
    ],
)
def test_bad_config_is_a_clear_error(
    content: str | None, message: str, ros_domain: int, tmp_path: Path
) -> None:
    config = tmp_path / "params.yaml"
    if content is not None:
        config.write_text(content)
    result = subprocess.run(
        [sys.executable, "-m", "jointctl_ros.apps.bringup", "--config", str(config)],
        cwd=SOURCE_ROOT,
        env=ros_env(ros_domain),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert message in result.stderr and str(config) in result.stderr
    assert result.stderr.count("\n") == 1, result.stderr  # one line, no traceback
    assert "started" not in result.stdout
