"""Child processes of a test: started, watched through their output, always stopped."""

from __future__ import annotations

import itertools
import os
import re
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from jointctl_ros.paths import SOURCE_ROOT
from jointctl_ros.ros.processes import NodeProcess, ros_env, scratch_root

#: how long a publish to a subscriber that was just SIGKILLed can block in Fast DDS's
#: shared-memory transport: about 1 s, which the publishing process spends doing nothing
#: else (docs/reliability.md). Bounds on a reaction to a kill
#: that is timed on the wall clock of the process that kept publishing must allow it.
SHM_PUBLISH_BLOCK = 1.05

#: niceness of the build steps some tests run (colcon, python -m build, pip): a compiler
#: at normal priority starves the 1 kHz loops that the other worker's tests time
BUILD_NICENESS = 10


def build_priority() -> None:
    """``preexec_fn`` of a build step's subprocess: lower its priority."""
    os.nice(BUILD_NICENESS)


# Participant ids handed to processes a test will SIGKILL (Fast DDS allows 0-119 with the
# default port mapping; automatic ids are the lowest free ones, so these stay clear).
_VICTIM_IDS = itertools.cycle(range(100, 120))


def start(cmd: Sequence[str], domain: int, name: str, **env: str) -> NodeProcess:
    """Start ``cmd`` in ``domain`` (loopback-only discovery) from the source tree."""
    child_env = ros_env(domain)
    child_env.update(env)
    return NodeProcess(cmd, child_env, name, cwd=SOURCE_ROOT)


@contextmanager
def managed(cmd: Sequence[str], domain: int, name: str, **env: str) -> Iterator[NodeProcess]:
    """Run ``cmd`` for the ``with`` block; its output is printed if the block fails.

    Every process is in its own process group and is stopped (SIGINT, then SIGKILL) when the
    ``with`` block of :func:`managed` ends, also when the test fails (see
    jointctl_ros.ros.processes). Its log goes where ``JOINTCTL_LOG_DIR`` says (the per-run
    folder test/conftest.py makes).
    """
    proc = start(cmd, domain, name, **env)
    try:
        yield proc
    except BaseException:
        proc.stop()
        sys.stderr.write(f"\n----- output of {name} -----\n{proc.output()}\n")
        raise
    else:
        proc.stop()


def run_to_exit(
    cmd: Sequence[str], domain: int, name: str, timeout: float = 60.0
) -> tuple[int, str]:
    """Run a process that should refuse to start; its exit code and output."""
    proc = start(cmd, domain, name)
    try:
        code = proc.wait(timeout)
    except Exception:
        proc.stop()
        raise AssertionError(f"{name} still running after {timeout} s:\n{proc.output()}") from None
    out = proc.output()
    proc.stop()
    return code, out


def crash_victim_env() -> dict[str, str]:
    """Environment for a node the test will SIGKILL: a reserved DDS participant id.

    A killed Fast DDS participant leaves its shared-memory port behind. A successor that
    picks the same (lowest free) participant id recreates that port, while the processes
    that were writing to it keep a handle to the removed segment, so the successor never
    hears from them (eProsima/Fast-DDS#5469). The test is about this package's recovery,
    not that bug, so the victim gets an id no automatic choice takes and its successor a
    clean port. ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` keeps shared memory on, so it
    cannot simply be switched off.
    """
    pid = next(_VICTIM_IDS)
    folder = Path(scratch_root() or tempfile.gettempdir()) / "jointctl-fastdds-profiles"
    folder.mkdir(exist_ok=True)
    path = folder / f"participant_{pid}.xml"
    if not path.exists():
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(
            '<?xml version="1.0" encoding="UTF-8" ?>\n'
            '<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">\n'
            '  <participant profile_name="crash_victim" is_default_profile="true">\n'
            f"    <rtps><participantID>{pid}</participantID></rtps>\n"
            "  </participant>\n"
            "</profiles>\n"
        )
        tmp.replace(path)  # atomic: parallel workers never read half a file
    return {"FASTRTPS_DEFAULT_PROFILES_FILE": str(path)}


def wait_output(
    proc: NodeProcess, pattern: str, timeout: float, count: int = 1, since: int = 0
) -> str:
    """Wait until ``pattern`` (regex, case-insensitive) occurs ``count`` times in the output
    after character ``since``; return that part of the output. Polls a log file, no events
    exist for it."""
    regex = re.compile(pattern, re.IGNORECASE)
    deadline = time.monotonic() + timeout
    event = threading.Event()
    while True:
        text = proc.output()[since:]
        if len(regex.findall(text)) >= count:
            return text
        if time.monotonic() > deadline or not proc.alive():
            raise AssertionError(
                f"{proc.name}: {count}× /{pattern}/ not seen in {timeout} s; output:\n{text}"
            )
        event.wait(0.05)


def lines_matching(text: str, pattern: str) -> list[str]:
    regex = re.compile(pattern, re.IGNORECASE)
    return [line for line in text.splitlines() if regex.search(line)]


def assert_no_traceback(proc: NodeProcess) -> None:
    out = proc.output()
    assert "Traceback" not in out, f"{proc.name} printed a Python traceback:\n{out}"
