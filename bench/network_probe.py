"""The operator's tool on the controller's host of a two-host run (bench/network.py)."""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jointctl_ros.experiments.motions import move, via_points
from jointctl_ros.harness import netlab
from jointctl_ros.harness.commander import Commander
from jointctl_ros.harness.recorder import TopicRecorder
from jointctl_ros.ros.background_node import BackgroundNode
from jointctl_ros.ros.messages import trajectory_to_msg


class _Node(BackgroundNode):
    timeout_error = RuntimeError


class Probe(TopicRecorder):
    """Records the loop in the recorder's reader threads; the plan runs in the main thread."""

    def __init__(self, domain: int, joints: list[str]) -> None:
        super().__init__(_Node(domain, "network_probe"), joints, depth=2000)
        self.listen_controller_state().listen_status().listen_diagnostics()
        # The commands as sent (local) and the torques the bridge reports it applied
        # (through the link): which state each applied torque answers, independently of
        # the bridge's counters. Best effort matches either QoS of the writers.
        self.listen_commands(reliable=False).listen_states(reliable=False)

    def last_q_d(self) -> np.ndarray:
        return self.controller_states[-1].q_d


def starved(probe: Probe, record: dict[str, Any]) -> bool:
    """A phase without loss or partition in which the controller went stale or the
    bridge's watchdog fired: with a link that loses nothing, a gap of hundreds of ms
    means a process got no CPU (a busy machine), so the phase is run again. Loss and
    partition phases are never repeated: gaps are what they measure."""
    if record.get("loss") or record.get("partition"):
        return False
    w0, w1 = record["wall_start"], record["wall_end"]
    if any(s.get("state") == "stale" for w, s in probe.statuses if w0 <= w <= w1):
        return True
    timeouts = [float(d.get("timeouts", "nan")) for w, d in probe.diagnostics if w0 <= w <= w1]
    return len(timeouts) >= 2 and timeouts[-1] > timeouts[0]


def apply_condition(lab: dict[str, Any], phase: dict[str, Any], stretch: float = 1.0) -> None:
    """The phase's link; delays in simulated time, stretched to wall time by ``stretch``."""
    delay, jitter = float(phase.get("delay", 0.0)), float(phase.get("jitter", 0.0))
    netlab.set_delay(lab, delay * stretch, jitter * stretch)
    netlab.set_loss(lab, float(phase.get("loss", 0.0)))


def run_plan(plan: dict[str, Any]) -> dict[str, Any]:
    """Runs inside the controller's network namespace, so everything it reads from the
    robot's host (the bridge's ``/diagnostics``) comes through the link, like the
    controller's ``joint_states``, while ``~/controller_state`` and ``~/status`` are local.
    For each phase of the plan it sets the link's condition (delay line, nftables loss or
    partition), sends the same motion (out and back, two rest-to-rest quintics), records
    until the motion is over, and at the end writes what it saw (``<output>.npz`` arrays and
    ``<output>.json`` events) and exits.

    A partition phase cuts the link ``partition_at`` s of simulated time into the motion,
    heals it ``partition`` s of wall time later (the controller's clock stops with the
    link), and records ``after_heal`` s of the loop holding the pose it resumed at.
    """
    lab = plan["netlab"]
    motion = plan["motion"]
    probe = Probe(int(plan["domain"]), list(plan["joints"]))
    commander = Commander(probe)
    phases_out: list[dict[str, Any]] = []
    error = ""
    pause = threading.Event()
    try:
        probe.wait_for(
            lambda: probe.status.get("state") == "running" and probe.sim_time >= 0,
            float(plan.get("startup_timeout", 60.0)),
            "the controller running on the bridge's states",
        )
        probe.wait_for(lambda: probe.diagnostics, 30.0, "the bridge's diagnostics over the link")
        queue = [(phase, 1) for phase in plan["phases"]]
        while queue:
            phase, attempt = queue.pop(0)
            apply_condition(lab, phase, float(plan.get("delay_stretch", 1.0)))
            pause.wait(float(plan.get("settle", 0.3)))  # queues of the previous setting drain
            q0 = np.asarray(plan["home"], dtype=float)
            if (
                probe.status.get("state") != "running"
                or np.max(np.abs(probe.last_q_d() - q0)) > 1e-6
            ):
                # After a fault (or a partition) the arm is elsewhere, and a goal from there
                # may leave the joint limits: a rest-to-rest move home first, unrecorded.
                back = probe.sim_time + float(plan.get("lead", 0.3))
                commander.trajectory_pub.publish(
                    trajectory_to_msg(move(plan["joints"], q0, back, 1.0))
                )
                probe.wait_sim_time(back + 1.2, timeout=60.0)
            start = probe.sim_time + float(plan.get("lead", 0.3))
            duration = float(motion["duration"])
            out = q0 + np.asarray(motion["amplitude"])
            traj = via_points(plan["joints"], q0, [out, q0], [duration / 2, duration], start)
            record: dict[str, Any] = {**phase, "start": start, "end": start + duration}
            record["attempt"] = attempt
            record["wall_start"] = time.monotonic()
            commander.trajectory_pub.publish(trajectory_to_msg(traj))
            margin = 30.0 + 20.0 * (duration + 1.0)  # wall per simulated second, busy machine
            if phase.get("partition"):
                probe.wait_sim_time(start + float(phase["partition_at"]), timeout=margin)
                record["last_before"] = probe.sim_time
                netlab.partition(lab)
                record["partition_wall"] = time.monotonic()
                pause.wait(float(phase["partition"]))
                # Stamped before the nft calls: states flow again while they still run.
                record["heal_wall"] = time.monotonic()
                heal_rows = len(probe.controller_states)
                netlab.heal(lab)
                record["healed_wall"] = time.monotonic()

                def resumed_rows(n: int = heal_rows) -> bool:
                    return len(probe.controller_states) > n

                probe.wait_for(resumed_rows, 30.0, "states after heal")
                resumed = probe.controller_states[heal_rows].stamp
                record["resumed"] = resumed
                record["end"] = resumed + float(phase.get("after_heal", 1.0))
                probe.wait_sim_time(record["end"], timeout=margin)
            else:
                probe.wait_sim_time(record["end"] + float(plan.get("tail", 0.2)), timeout=margin)
            record["wall_end"] = time.monotonic()
            phases_out.append(record)
            if starved(probe, record) and attempt < int(plan.get("attempts", 3)):
                record["discarded"] = "starved"
                queue.insert(0, (phase, attempt + 1))
        apply_condition(lab, {})
        # A diagnostics message stamped past the last phase's end closes its counters
        # (one merely received after it may still describe an earlier moment).
        last_end = max((float(p["end"]) for p in phases_out), default=0.0)

        def closed() -> bool:
            return any(
                float(d.get("sim_time", "nan")) >= last_end for _w, d in list(probe.diagnostics)
            )

        probe.wait_for(closed, 10.0, "diagnostics closing the last phase")
    except Exception as exc:  # reported in the output, the caller decides
        error = f"{type(exc).__name__}: {exc}"
    finally:
        rows = list(probe.controller_states)
        statuses = [(wall, str(status.get("state"))) for wall, status in list(probe.statuses)]
        diagnostics = list(probe.diagnostics)
        commands = [(c.answers, c.data) for c in list(probe.commands) if c.answers is not None]
        # the states that report the torque the bridge applied
        joint_states = [
            (s.stamp, s.effort) for s in list(probe.states) if np.isfinite(s.effort).all()
        ]
        probe.close()
    arrays = {
        "wall": np.array([r.wall for r in rows]),
        "t": np.array([r.stamp for r in rows]),
        "q_d": np.array([r.q_d for r in rows]),
        "q": np.array([r.q for r in rows]),
        "e": np.array([r.e for r in rows]),
        "tau": np.array([r.tau for r in rows]),
        "cmd_t": np.array([c[0] for c in commands]),
        "cmd": np.array([c[1] for c in commands]),
        "js_t": np.array([j[0] for j in joint_states]),
        "js_effort": np.array([j[1] for j in joint_states]),
    }
    return {
        "arrays": arrays,
        "events": {
            "phases": phases_out,
            "statuses": statuses,
            "diagnostics": diagnostics,
            "error": error,
        },
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.network_probe")
    parser.add_argument("--plan", required=True, help="JSON plan written by bench.network")
    parser.add_argument("--output", required=True, help="path prefix of .npz and .json")
    args = parser.parse_args(argv)
    plan = json.loads(Path(args.plan).read_text())
    result = run_plan(plan)
    np.savez(f"{args.output}.npz", **result["arrays"])
    Path(f"{args.output}.json").write_text(json.dumps(result["events"]))
    return 1 if result["events"]["error"] else 0


if __name__ == "__main__":
    sys.exit(main())
