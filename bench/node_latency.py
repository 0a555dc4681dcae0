"""Node latency: joint state in -> command out, controller vs. the echo node.

One measuring process publishes a JointState and spins until the answer on
``effort_controller/commands`` arrives: the round trip [µs] is one sample. Every node runs
in its own process and namespace (``/ctl_<subject>``, ``/echo``) in one private domain;
candidates alternate in rounds (a burst of pings each, the order rotating), so controller
and echo see the same machine load. The echo node answers every subject's state with the
subject's number of zeros, so each subject has its own echo baseline.
"""

from __future__ import annotations

import time
from array import array
from collections.abc import Sequence
from typing import Any

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from bench.ros_io import Fleet, Probe, controller_command, echo_command, io_qos, probe
from bench.stats import interleaved, per_round_ratio, ratio, summary
from bench.subjects import SUBJECTS


def namespace(subject: str) -> str:
    return "/ctl_" + subject.replace("-", "_")


class Target:
    """One node to ping with one subject's joint state."""

    def __init__(
        self, pr: Probe, ns: str, subject: str, clock: list[int], best_effort: bool = False
    ) -> None:
        model = SUBJECTS[subject].model()
        self.msg = JointState()
        self.msg.name = list(model.joint_names)
        # Mid-range of the limits: a valid configuration for every subject.
        middle = 0.5 * (model.position_lower + model.position_upper)
        self.msg.position = array("d", middle.tobytes())
        self.msg.velocity = array("d", bytes(8 * model.n))
        self.n = model.n
        self.sent = 0
        self.received = 0
        self.t_recv = 0
        self.bad_size = 0
        self._clock = clock  # shared, strictly increasing stamp counter [ms]
        self._pr = pr
        qos = io_qos(best_effort)
        self.pub = pr.node.create_publisher(JointState, f"{ns}/joint_states", qos)
        pr.node.create_subscription(
            Float64MultiArray, f"{ns}/effort_controller/commands", self._on_command, qos
        )

    def _on_command(self, msg: Float64MultiArray) -> None:
        self.t_recv = time.perf_counter_ns()
        self.received += 1
        if len(msg.data) != self.n:
            self.bad_size += 1

    def _publish(self) -> None:
        self._clock[0] += 1
        ms = self._clock[0]
        self.msg.header.stamp.sec, self.msg.header.stamp.nanosec = divmod(ms, 1000)
        self.msg.header.stamp.nanosec *= 1_000_000
        self.sent += 1
        self.pub.publish(self.msg)

    def ping(self, timeout: float = 1.0) -> float:
        """One round trip [ns]; NaN when no answer came within ``timeout``."""
        self.received = self.sent  # forget answers that arrived after an earlier timeout
        t0 = time.perf_counter_ns()
        self._publish()
        if not self._pr.spin_until(lambda: self.received >= self.sent, timeout):
            return float("nan")
        return float(self.t_recv - t0)

    def wait_ready(self, timeout: float, fleet: Fleet) -> None:
        """Ping until answered (discovery, node start-up); RuntimeError on timeout."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            fleet.check_alive()
            if np.isfinite(self.ping(0.25)):
                return
        raise RuntimeError(f"no answer on {self.pub.topic_name} within {timeout} s")


def measure(
    subjects: Sequence[str],
    domain: int,
    rounds: int,
    burst: int,
    warmup: int = 50,
    best_effort_variant: bool = False,
) -> dict[str, Any]:
    """Round-trip summaries [µs] per candidate and the controller/echo ratios per subject.

    With ``best_effort_variant`` the first subject is also measured with best-effort,
    depth-1 QoS on both nodes (``qos_best_effort``) as the extra subject ``<name>/be``.
    """
    with Fleet(domain) as fleet, probe(domain, "latency_probe") as pr:
        fleet.start(echo_command("/echo"), "echo")
        for subject in subjects:
            params = {**SUBJECTS[subject].controller_params(), "law": "inverse_dynamics"}
            fleet.start(controller_command(params, namespace(subject)), f"controller_{subject}")
        clock = [0]
        targets: dict[str, Target] = {}
        for subject in subjects:
            targets[f"controller:{subject}"] = Target(pr, namespace(subject), subject, clock)
            targets[f"echo:{subject}"] = Target(pr, "/echo", subject, clock)
        labels = {subject: subject for subject in subjects}
        if best_effort_variant:
            subject = subjects[0]
            params = {
                **SUBJECTS[subject].controller_params(),
                "law": "inverse_dynamics",
                "qos_best_effort": True,
            }
            fleet.start(controller_command(params, "/ctl_be"), "controller_be")
            fleet.start(echo_command("/echo_be", best_effort=True), "echo_be")
            label = f"{subject}/be"
            labels[label] = subject
            targets[f"controller:{label}"] = Target(pr, "/ctl_be", subject, clock, True)
            targets[f"echo:{label}"] = Target(pr, "/echo_be", subject, clock, True)
        for target in targets.values():
            target.wait_ready(60.0, fleet)
        for target in targets.values():
            for _ in range(warmup):
                target.ping()

        def bursts(target: Target) -> Any:
            def run() -> list[float]:
                return [target.ping() for _ in range(burst)]

            return run

        raw = interleaved({name: bursts(t) for name, t in targets.items()}, rounds)
        fleet.check_alive()
    samples = {name: [x for b in bs for x in b] for name, bs in raw.items()}
    # Per-round medians give the round-by-round ratio of the two candidates.
    round_medians = {name: [float(np.nanmedian(b)) for b in bs] for name, bs in raw.items()}
    result: dict[str, Any] = {"rounds": rounds, "burst": burst, "subjects": {}}
    for subject in labels:
        ctl = np.asarray(samples[f"controller:{subject}"])
        echo = np.asarray(samples[f"echo:{subject}"])
        s_ctl, s_echo = summary(ctl[np.isfinite(ctl)], 1e-3), summary(echo[np.isfinite(echo)], 1e-3)
        result["subjects"][subject] = {
            "dof": targets[f"controller:{subject}"].n,
            "controller_us": s_ctl,
            "echo_us": s_echo,
            "ratio": ratio(s_ctl, s_echo),
            "ratio_per_round_median": per_round_ratio(
                round_medians, f"controller:{subject}", f"echo:{subject}"
            ),
            "lost": {
                "controller": int(np.sum(~np.isfinite(ctl))),
                "echo": int(np.sum(~np.isfinite(echo))),
            },
            "wrong_size_replies": targets[f"controller:{subject}"].bad_size,
        }
    return result


if __name__ == "__main__":
    import json
    import sys

    domain = int(sys.argv[1]) if len(sys.argv) > 1 else 97
    print(json.dumps(measure(["iiwa"], domain, rounds=20, burst=20), indent=1))
