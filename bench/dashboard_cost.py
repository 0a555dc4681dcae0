"""What an observer costs the lockstep loop: steps/s with and without it attached."""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from bench.browser import headless_chromium
from bench.demo_monitor import READY
from jointctl_ros.paths import SOURCE_ROOT
from jointctl_ros.ros.background_node import BackgroundNode
from jointctl_ros.ros.processes import NodeProcess, node_command, ros_env, scratch_root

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


OBSERVERS = ("dashboard", "browser", "demo")


@contextmanager
def attached(observer: str, env: dict[str, str], log_dir: Path) -> Iterator[NodeProcess]:
    """The observer's process, started and ready; stopped (with its browser) on exit."""
    if observer == "demo":
        cmd = [sys.executable, "-m", "bench.demo_monitor"]
        proc = NodeProcess(cmd, env, "demo_monitor", log_dir, cwd=SOURCE_ROOT)
        ready = READY
    else:
        cmd = node_command("dashboard", params={"port": 0})
        proc = NodeProcess(cmd, env, "dashboard", log_dir)
        ready = PAGE_READY
    driver = None
    try:
        text = _wait_output(proc, ready, 120.0)
        if observer == "browser":
            url = text.split(URL_MARK, 1)[1].split()[0]
            driver = _browser(url)
        yield proc
    finally:
        if driver is not None:
            driver.quit()
        proc.stop()


def measure(
    domain: int, rounds: int, segment: float, settle: float, observer: str, log_dir: Path
) -> dict[str, Any]:
    if observer not in OBSERVERS:
        raise ValueError(f"observer must be one of {', '.join(OBSERVERS)}, got {observer!r}")
    env = ros_env(domain)
    params = {"diagnostics_period": DIAG_PERIOD, "log_period": 3600.0}
    procs = [
        NodeProcess(node_command("sim_bridge", CONFIG, params), env, "sim_bridge", log_dir),
        NodeProcess(node_command("controller", CONFIG), env, "controller", log_dir),
    ]
    probe = Probe(domain)
    without: list[float] = []
    with_: list[float] = []
    cpu: list[float] = []  # the observer's CPU use during each "with" segment [%]
    try:
        # Running: the counter advances by more than the idle one step per timeout.
        probe.wait_for(lambda: len(probe.reports) >= 2, 60.0, "the bridge")
        probe.rate(1.0)
        for r in range(rounds):
            for on in (r % 2 == 1, r % 2 == 0):
                if on:
                    with attached(observer, env, log_dir) as proc:
                        time.sleep(settle)  # past the observer's start-up burst
                        c0, w0 = cpu_seconds(proc.pid), time.monotonic()
                        with_.append(probe.rate(segment))
                        used = cpu_seconds(proc.pid) - c0
                        cpu.append(100.0 * used / (time.monotonic() - w0))
                else:
                    time.sleep(settle)
                    without.append(probe.rate(segment))
                print(
                    f"round {r + 1}: {'with' if on else 'without'} {observer} "
                    f"{(with_ if on else without)[-1]:.0f} steps/s",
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
        "observer": observer,
        "steps_per_s_without": without,
        "steps_per_s_with": with_,
        "ratio_per_round": ratios,
        "observer_cpu_percent": cpu,
        "median_ratio": statistics.median(ratios),
        "slowdown_percent": 100.0 * (1.0 - statistics.median(ratios)),
        "limit_percent": 10.0,
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark from the command line:

        python -m bench.dashboard_cost --json out.json [--rounds 4] [--segment 5]
            [--observer dashboard|browser|demo]

    One bridge + controller pair (iiwa, lockstep, the shipped config) runs throughout. Each
    round measures a segment without the observer and a segment with it attached (started
    for the segment), the order alternating per round so a drift of the machine's load hits
    both alike. Observers: ``dashboard``, the web dashboard node with its page built;
    ``browser``, the same with a headless Chromium showing the page; ``demo``, the bringup
    demo's monitor (bench/demo_monitor.py: every controller_state read, a summary line a
    second; its goals are not sent, so the arm holds in both segments: a moving arm costs
    both nodes more per step, whoever watches). The rate is the bridge's ``steps`` counter
    from ``/diagnostics`` over the wall time between two of its reports; the figure of merit
    is the median over rounds of with / without.
    """
    parser = argparse.ArgumentParser(prog="python -m bench.dashboard_cost", description=__doc__)
    parser.add_argument("--json", type=Path, help="write the result here")
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--segment", type=float, default=5.0, help="[s] per measurement")
    parser.add_argument("--settle", type=float, default=2.0, help="[s] before each one")
    parser.add_argument("--observer", choices=OBSERVERS, default="dashboard")
    parser.add_argument(
        "--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "96")), help="ROS domain"
    )
    parser.add_argument("--log-dir", type=Path, default=None, help="keep the nodes' logs here")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="jointctl-dashboard-cost-", dir=scratch_root()) as tmp:
        log_dir = args.log_dir or Path(tmp)  # the nodes' logs: kept only where asked
        log_dir.mkdir(parents=True, exist_ok=True)
        result = measure(
            args.domain, args.rounds, args.segment, args.settle, args.observer, log_dir
        )
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
