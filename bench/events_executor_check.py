"""Does rclpy's experimental EventsExecutor work in this build?"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from bench.node_latency import Target
from bench.ros_io import Fleet, echo_command, probe


def _cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    # utime and stime are fields 14 and 15 of stat; fields[0] here is field 3
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def check(domain: int, answer_timeout: float, idle: float, pings: int) -> dict[str, Any]:
    """The echo node is started twice, once spinning the SingleThreadedExecutor and once the
    EventsExecutor; each is pinged, and the CPU time each burns while idle is read from
    /proc/<pid>/stat: an EventsExecutor that busy-loops and delivers nothing shows as no
    answer and a full core.
    """
    out: dict[str, Any] = {}
    with Fleet(domain) as fleet, probe(domain, "executor_probe") as pr:
        procs = {
            kind: fleet.start(echo_command(f"/exec_{kind}", executor=kind), f"echo_{kind}")
            for kind in ("single", "events")
        }
        clock = [0]
        targets = {kind: Target(pr, f"/exec_{kind}", "iiwa", clock) for kind in procs}
        for kind, target in targets.items():
            entry: dict[str, Any] = {}
            try:
                target.wait_ready(answer_timeout, fleet)
                rtts = np.array([target.ping() for _ in range(pings)])
                entry["answers"] = True
                entry["median_rtt_us"] = float(np.nanmedian(rtts) * 1e-3)
                entry["lost"] = int(np.sum(~np.isfinite(rtts)))
            except RuntimeError:
                entry["answers"] = False
            out[kind] = entry
        before = {kind: _cpu_seconds(p.pid) for kind, p in procs.items()}
        pr.spin_for(idle)  # nobody publishes: both nodes should sleep
        for kind, p in procs.items():
            out[kind]["idle_cpu_fraction"] = (_cpu_seconds(p.pid) - before[kind]) / idle
    return out
