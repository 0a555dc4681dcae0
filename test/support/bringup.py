"""``bringup`` run as a user runs it, for the system tests: its output lines queued, its
children's pids parsed, nothing it started left behind."""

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

from jointctl_ros.paths import SOURCE_ROOT
from jointctl_ros.ros.processes import ros_env

STARTED = re.compile(r"bringup: started (\w+) \(pid (\d+)\)")


class Bringup:
    """A running ``python -m jointctl_ros.apps.bringup`` whose output lines are queued."""

    def __init__(self, args: list[str], domain: int | None, **env: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "jointctl_ros.apps.bringup", *args],
            cwd=SOURCE_ROOT,
            env={**ros_env(domain), **env},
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
def bringup(args: list[str], domain: int | None, **env: str) -> Iterator[Bringup]:
    """Run bringup; whatever happens, nothing it started survives the block."""
    run = Bringup(args, domain, **env)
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


def wait_both_nodes_up(run: Bringup) -> None:
    """Wait for the start-up lines of both nodes, in whichever order they come."""
    ready = {"[sim_bridge] ": "simulating", "[controller] ": "controlling"}
    seen: set[str] = set()

    def both(line: str) -> bool:
        seen.update(p for p, word in ready.items() if line.startswith(p) and word in line)
        return len(seen) == len(ready)

    run.wait_line(both, 90, "start-up lines of both nodes")
