"""``bringup`` as a user runs it: a real process tree, stopped cleanly, nothing left behind.

The bringup's stdout is read line by line in a thread; the tests wait on lines (with
timeouts), parse the children's pids from "started NAME (pid N)" and check afterwards
that no process of their process groups is left.
"""

from __future__ import annotations

import contextlib
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from jointctl_ros.paths import SOURCE_ROOT
from jointctl_ros.ros.processes import ros_env

STARTED = re.compile(r"bringup: started (\w+) \(pid (\d+)\)")
SUMMARY = re.compile(r"\[demo\] t_sim=\s*([\d.]+) s .* max_e=([\d.e+-]+) rad .* state=(\w+)")


class Bringup:
    """A running ``python -m jointctl_ros.apps.bringup`` whose output lines are queued."""

    def __init__(self, args: list[str], domain: int | None) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "jointctl_ros.apps.bringup", *args],
            cwd=SOURCE_ROOT,
            env=ros_env(domain),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        self.lines: list[str] = []
        self._queue: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._queue.put(line.rstrip("\n"))
        self._queue.put(None)

    def wait_line(self, predicate: Callable[[str], bool], timeout: float, what: str) -> str:
        """Consume output until a line satisfies ``predicate``, for at most ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                line = self._queue.get(timeout=max(deadline - time.monotonic(), 0.0))
            except queue.Empty:
                raise AssertionError(f"no {what} within {timeout} s:\n" + self.text()) from None
            if line is None:
                raise AssertionError(f"bringup ended before {what}:\n" + self.text())
            self.lines.append(line)
            if predicate(line):
                return line

    def finish(self, timeout: float) -> int:
        """Wait for the exit and the end of the output; returns the exit code."""
        code = self.proc.wait(timeout)
        with contextlib.suppress(AssertionError):
            self.wait_line(lambda _line: False, 10.0, "end of output")
        return code

    def text(self) -> str:
        return "\n".join(self.lines)

    def children(self) -> dict[str, int]:
        return {m[1]: int(m[2]) for m in map(STARTED.search, self.lines) if m}


def group_alive(pgid: int) -> bool:
    """Whether any process of the process group ``pgid`` still exists."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextmanager
def bringup(args: list[str], domain: int | None) -> Iterator[Bringup]:
    """Run bringup; whatever happens, nothing it started survives the block."""
    run = Bringup(args, domain)
    try:
        yield run
    finally:
        if run.proc.poll() is None:
            os.killpg(run.proc.pid, signal.SIGINT)
            with contextlib.suppress(subprocess.TimeoutExpired):
                run.proc.wait(20)
        for pgid in [run.proc.pid, *run.children().values()]:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(pgid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            run.proc.wait(5)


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


def wait_both_nodes_up(run: Bringup) -> None:
    """Wait for the start-up lines of both nodes, in whichever order they come."""
    ready = {"[sim_bridge] ": "simulating", "[controller] ": "controlling"}
    seen: set[str] = set()

    def both(line: str) -> bool:
        seen.update(p for p, word in ready.items() if line.startswith(p) and word in line)
        return len(seen) == len(ready)

    run.wait_line(both, 90, "start-up lines of both nodes")


def test_sigterm_stops_everything(ros_domain: int) -> None:
    with bringup(["--domain-id", str(ros_domain)], ros_domain) as run:
        wait_both_nodes_up(run)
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
