"""The README's picture of the dashboard: `bringup`'s demo at real speed, shot in a
headless Chromium at the lowest CPU priority (python -m bench.screenshot --output PNG)."""

#     python -m bench.screenshot --output docs/dashboard.png [--window 1280x800]

from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from bench.browser import headless_chromium

REPO = Path(__file__).resolve().parent.parent
BRINGUP = Path(sys.executable).parent / "bringup"
#: the dashboard node's log line (bringup's own says "any free port" with --web-port 0)
URL_LINE = re.compile(r"dashboard at (http://127\.0\.0\.1:\d+/[\w-]+/)")
RTF = re.compile(r"rtf ([\d.]+)")
ROBOT_TIME = re.compile(r"t = ([\d.]+) s")


class DemoRun:
    """``bringup --demo --web`` in real time, its output collected in a thread."""

    def __init__(self, duration: float, log_dir: Path, mode: str) -> None:
        env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
        cmd = [str(BRINGUP), "--demo", "--web", "--web-port", "0", "--mode", mode]
        if mode == "lockstep":
            cmd += ["--max-rtf", "1"]
        self.dashboard_log = log_dir / "dashboard.log"
        self.proc = subprocess.Popen(
            [*cmd, "--duration", f"{duration:g}", "--log-dir", str(log_dir)],
            cwd=REPO,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        self.output: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.output.append(line)

    def url(self) -> str:
        """The page's address with its token, once the dashboard has logged it."""
        log = self.dashboard_log.read_text() if self.dashboard_log.exists() else ""
        match = URL_LINE.search(log)
        return match[1] if match else ""

    def stop(self) -> int | None:
        """Ctrl-C, as a user stops bringup; it stops its children itself."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(30.0)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        return self.proc.returncode


def page_text(driver: Any) -> str:
    return str(driver.execute_script("return document.body.innerText"))


def wait_for(predicate: Callable[[], object], timeout: float, what: str) -> None:
    """Poll the page (a browser has no event to wait on) until ``predicate()`` holds."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(0.5)


def shoot(
    output: Path, window: tuple[int, int], mode: str, settle: float, timeout: float
) -> tuple[list[str], bool]:
    """Take the picture; returns the page's status lines at that moment, and whether the
    bridge stayed below real speed until ``timeout`` (a busy machine)."""
    log_dir = Path(tempfile.mkdtemp(prefix="jointctl-screenshot-"))
    demo = DemoRun(settle + timeout + 120, log_dir, mode)
    driver = None
    try:
        try:
            wait_for(demo.url, 90.0, "the dashboard's URL in its log")
        except TimeoutError:
            print("".join(demo.output[-40:]), file=sys.stderr)
            raise
        # Children inherit the niceness: the browser and its GPU process get what the
        # bridge, the controller and the dashboard leave.
        os.nice(19)
        driver = headless_chromium(window)
        # The page's viewport exactly ``window`` (the window's own size includes what a
        # headless window still reserves for its frame).
        driver.execute_cdp_cmd(
            "Emulation.setDeviceMetricsOverride",
            {"width": window[0], "height": window[1], "deviceScaleFactor": 1, "mobile": False},
        )
        driver.get(demo.url())
        wait_for(lambda: "Connected" in page_text(driver), 120.0, "the page to connect")
        wait_for(lambda: "bridge: rtf" in page_text(driver), 120.0, "the bridge's diagnostics")
        driver.execute_script(  # viser's "software WebGL" notice covers part of the scene
            "document.querySelectorAll('.mantine-Notification-closeButton, "
            ".mantine-Notification-root button').forEach(b => b.click());"
        )

        # A full plot window of the demo motion, then the first moment the bridge reports
        # real speed (its rtf is a rate over the last diagnostics period).
        def robot_time() -> float:
            match = ROBOT_TIME.search(page_text(driver))
            return float(match[1]) if match else 0.0

        wait_for(lambda: robot_time() >= settle, settle + timeout, f"t >= {settle:g} s")

        def at_speed() -> bool:
            text = page_text(driver)
            match = RTF.search(text)
            return "controller: running" in text and bool(match and float(match[1]) >= 0.98)

        try:
            wait_for(at_speed, timeout, "the controller running, the bridge at rtf >= 0.98")
            slow = False
        except TimeoutError:
            slow = True  # the picture is taken all the same: it shows what the machine gave
        text = page_text(driver)
        png = driver.get_screenshot_as_png()
        output.parent.mkdir(parents=True, exist_ok=True)
        output.write_bytes(png)
        status = ("controller:", "bridge:", "peak")
        lines = [line for line in text.splitlines() if line.startswith(status)]
        return lines, slow
    finally:
        if driver is not None:
            driver.quit()
        demo.stop()
        shutil.rmtree(log_dir, ignore_errors=True)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.screenshot", description=__doc__)
    parser.add_argument("--output", type=Path, default=REPO / "docs" / "dashboard.png")
    parser.add_argument("--window", default="1280x800", help="page viewport, WIDTHxHEIGHT")
    parser.add_argument(
        "--mode",
        choices=("lockstep", "realtime"),
        default="lockstep",
        help="the bridge's mode (lockstep: held to real time at most, --max-rtf 1)",
    )
    parser.add_argument(
        "--settle", type=float, default=15.0, help="robot time [s] of demo before the picture"
    )
    parser.add_argument(
        "--timeout", type=float, default=60.0, help="seconds to wait then for rtf >= 0.98"
    )
    args = parser.parse_args(argv)
    size = re.fullmatch(r"([1-9]\d*)x([1-9]\d*)", args.window)
    if size is None:
        parser.error(
            f"--window must be WIDTHxHEIGHT in pixels, e.g. 1280x800 (got {args.window!r})"
        )
    if not (args.settle > 0 and args.timeout > 0):
        parser.error(f"--settle and --timeout must be > 0 s (got {args.settle}, {args.timeout})")
    window = (int(size[1]), int(size[2]))
    status, slow = shoot(args.output, window, args.mode, args.settle, args.timeout)
    print(f"{args.output}:", *status, sep="\n")
    if slow:
        print("the bridge stayed below real speed or the controller was not running (a busy")
        print("machine): the picture shows it; retake it on a quiet one")
        return 3
    return 0


if __name__ == "__main__":
    sys.exit(main())
