"""What the web dashboard costs the lockstep loop: steps/s with and without it.

    python -m bench.dashboard_cost --json out.json [--rounds 4] [--segment 5] [--browser]

One bridge + controller pair (iiwa, lockstep, the shipped config) runs throughout. Each
round measures a segment without a dashboard and a segment with one attached (started
for the segment, its page built, optionally a headless Chromium showing it), the order
alternating per round so a drift of the machine's load hits both alike. The rate is
the bridge's ``steps`` counter from ``/diagnostics`` over the wall time between two of
its reports; the figure of merit is the median over rounds of with / without.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from bench.browser import headless_chromium
from jointctl_ros.paths import SOURCE_ROOT
from jointctl_ros.ros.background_node import BackgroundNode
from jointctl_ros.tools.processes import NodeProcess, node_command, ros_env

CONFIG = SOURCE_ROOT / "config" / "iiwa.yaml"
BRIDGE = "/sim_bridge"
DIAG_PERIOD = 0.25  # [s] the bridge's diagnostics period here
PAGE_READY = "page ready for"
URL_MARK = "dashboard at "


class Probe(BackgroundNode):
    """Listens to the bridge's /diagnostics: (wall time, steps) per report."""

    def __init__(self, domain: int) -> None:
        super().__init__(domain, "dashboard_cost_probe")
        from diagnostic_msgs.msg import DiagnosticArray

        self.reports: list[tuple[float, int]] = []
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)

    def _on_diag(self, msg: Any) -> None:
        for status in msg.status:
            if status.name == f"{BRIDGE}: simulation":
                values = {kv.key: kv.value for kv in status.values}
                self.reports.append((time.monotonic(), int(values.get("steps", 0))))

    def rate(self, seconds: float) -> float:
        """Steps per wall second over the next ``seconds``, between two reports."""
        start = len(self.reports)
        self.wait_for(lambda: len(self.reports) > start, 30.0, "a diagnostics report")
        w0, s0 = self.reports[start]
        self.wait_for(
            lambda: self.reports[-1][0] - w0 >= seconds, seconds + 30.0, "the segment's end"
        )
        w1, s1 = self.reports[-1]
        return (s1 - s0) / (w1 - w0)


def _wait_output(proc: NodeProcess, mark: str, timeout: float) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        text = proc.output()
        if mark in text:
            return text
        if not proc.alive():
            raise RuntimeError(f"{proc.name} exited:\n{text[-3000:]}")
        time.sleep(0.2)  # a log file has no change notification
    raise RuntimeError(f"no '{mark}' from {proc.name} within {timeout} s:\n{proc.output()[-3000:]}")


def _browser(url: str) -> Any:
    driver = headless_chromium((1280, 800))
    driver.get(url)
    return driver


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process [s] (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@contextmanager
def dashboard(env: dict[str, str], log_dir: Path, browser: bool) -> Iterator[NodeProcess]:
    proc = NodeProcess(node_command("dashboard", params={"port": 0}), env, "dashboard", log_dir)
    driver = None
    try:
        text = _wait_output(proc, PAGE_READY, 120.0)
        if browser:
            url = text.split(URL_MARK, 1)[1].split()[0]
            driver = _browser(url)
        yield proc
    finally:
        if driver is not None:
            driver.quit()
        proc.stop()


def measure(
    domain: int, rounds: int, segment: float, settle: float, browser: bool, log_dir: Path
) -> dict[str, Any]:
    env = ros_env(domain)
    params = {"diagnostics_period": DIAG_PERIOD, "log_period": 3600.0}
    procs = [
        NodeProcess(node_command("sim_bridge", CONFIG, params), env, "sim_bridge", log_dir),
        NodeProcess(node_command("controller", CONFIG), env, "controller", log_dir),
    ]
    probe = Probe(domain)
    without: list[float] = []
    with_: list[float] = []
    cpu: list[float] = []  # the dashboard's CPU use during each "with" segment [%]
    try:
        # Running: the counter advances by more than the idle one step per timeout.
        probe.wait_for(lambda: len(probe.reports) >= 2, 60.0, "the bridge")
        probe.rate(1.0)
        for r in range(rounds):
            for attached in (r % 2 == 1, r % 2 == 0):
                if attached:
                    with dashboard(env, log_dir, browser) as dash:
                        time.sleep(settle)  # past the page's start-up burst
                        c0, w0 = cpu_seconds(dash.pid), time.monotonic()
                        with_.append(probe.rate(segment))
                        used = cpu_seconds(dash.pid) - c0
                        cpu.append(100.0 * used / (time.monotonic() - w0))
                else:
                    time.sleep(settle)
                    without.append(probe.rate(segment))
                print(
                    f"round {r + 1}: {'with' if attached else 'without'} dashboard "
                    f"{(with_ if attached else without)[-1]:.0f} steps/s",
                    flush=True,
                )
    finally:
        probe.close()
        for proc in reversed(procs):
            proc.stop()
    ratios = [a / b for a, b in zip(with_, without, strict=True)]
    return {
        "rounds": rounds,
        "segment_s": segment,
        "browser_attached": browser,
        "steps_per_s_without": without,
        "steps_per_s_with": with_,
        "ratio_per_round": ratios,
        "dashboard_cpu_percent": cpu,
        "median_ratio": statistics.median(ratios),
        "slowdown_percent": 100.0 * (1.0 - statistics.median(ratios)),
        "limit_percent": 10.0,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.dashboard_cost", description=__doc__)
    parser.add_argument("--json", type=Path, help="write the result here")
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--segment", type=float, default=5.0, help="[s] per measurement")
    parser.add_argument("--settle", type=float, default=2.0, help="[s] before each one")
    parser.add_argument("--browser", action="store_true", help="attach a headless Chromium too")
    parser.add_argument(
        "--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "96")), help="ROS domain"
    )
    parser.add_argument("--log-dir", type=Path, default=None)
    args = parser.parse_args(argv)
    log_dir = args.log_dir or Path(os.environ.get("TMPDIR", "/tmp")) / "jointctl-dashboard-cost"
    log_dir.mkdir(parents=True, exist_ok=True)
    result = measure(args.domain, args.rounds, args.segment, args.settle, args.browser, log_dir)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
