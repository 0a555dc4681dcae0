"""Node latency: joint state in -> command out, controller vs. the echo nodes."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from bench.ros_io import Fleet, Probe, config_params, controller_command, echo_command, probe
from bench.stats import interleaved, per_round_ratio, ratio, summary
from bench.subjects import SUBJECTS
from jointctl_ros.core.exceptions import StateError
from jointctl_ros.ros.codec import JointStateEncoder, decode_float64_array
from jointctl_ros.ros.qos import io_qos
from jointctl_ros.ros.wait_loop import WaitLoop, raw_publisher

#: the candidates of every subject: (role, namespace of the shared echo or None)
ECHOES = {"echo": "/echo", "lean_echo": "/lean_echo"}


def namespace(subject: str) -> str:
    return "/ctl_" + subject.replace("-", "_")


class Target:
    """One node to ping with one subject's joint state, through the lean path."""

    def __init__(
        self, pr: Probe, ns: str, subject: str, clock: list[int], best_effort: bool = False
    ) -> None:
        model = SUBJECTS[subject].model()
        self.n = model.n
        # Mid-range of the limits: a valid configuration for every subject.
        self._q = 0.5 * (model.position_lower + model.position_upper)
        self._zeros = np.zeros(model.n)
        self._encoder = JointStateEncoder(model.joint_names)
        self.sent = 0
        self.bad_size = 0
        self._clock = clock  # shared, strictly increasing stamp counter [ms]
        qos = io_qos(best_effort)
        self._publish = raw_publisher(pr.node, JointState, f"{ns}/joint_states", qos)
        self.topic = f"{ns}/joint_states"
        self._answers = WaitLoop(
            pr.node, Float64MultiArray, f"{ns}/effort_controller/commands", qos
        )

    def ping(self, timeout: float = 1.0) -> float:
        """One round trip [ns]; NaN when no answer came within ``timeout``."""
        loop = self._answers
        while loop.take() is not None:  # answers that arrived after an earlier timeout
            pass
        self._clock[0] += 1
        sec, ms = divmod(self._clock[0], 1000)
        raw = self._encoder.encode(sec, ms * 1_000_000, self._q, self._zeros, self._zeros)
        clock = time.perf_counter_ns
        t0 = clock()
        self._publish(raw)
        self.sent += 1
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            if loop.wait(left) and (answer := loop.take()) is not None:
                t1 = clock()
                try:
                    if decode_float64_array(answer).data.shape[0] != self.n:
                        self.bad_size += 1
                except StateError:
                    self.bad_size += 1
                return float(t1 - t0)
        return float("nan")

    def wait_ready(self, timeout: float, fleet: Fleet) -> None:
        """Ping until answered (discovery, node start-up); RuntimeError on timeout."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            fleet.check_alive()
            if np.isfinite(self.ping(0.25)):
                return
        raise RuntimeError(f"no answer on {self.topic} within {timeout} s")

    def close(self) -> None:
        self._answers.destroy()


def shipped_decimation() -> int:
    """``state_decimation`` of the shipped configs (config/*.yaml; the same in each)."""
    return int(config_params("iiwa", "joint_space_controller")["state_decimation"])


def measure(
    subjects: Sequence[str],
    domain: int,
    rounds: int,
    burst: int,
    warmup: int = 50,
    variants: bool = False,
) -> dict[str, Any]:
    """Round-trip summaries [µs] per candidate and the controller/echo ratios per subject.

    One measuring process publishes a JointState and waits for the answer on
    ``effort_controller/commands``: the round trip [µs] is one sample. The probe itself is
    lean (jointctl_ros.ros.wait_loop: one wait set per answer topic, CDR bytes both ways),
    so that its own executor does not hide the nodes' differences. Every node runs in its
    own process and namespace (``/ctl_<subject>``, ``/echo``, ``/lean_echo``) in one private
    domain; candidates alternate in rounds (a burst of pings each, the order rotating), so
    every candidate sees the same machine load. The echo nodes answer every subject's state
    with the subject's number of zeros, so each subject has its own echo baselines: the
    executor echo (rclpy's SingleThreadedExecutor) and the lean echo (the product's loop
    without the control), the floor.

    Every controller runs the inverse-dynamics law with the shipped configs'
    ``state_decimation``. With ``variants`` the first subject is also measured as the extra
    subjects ``<name>/every_cycle`` (a controller_state with every command, as the
    experiments record) and ``<name>/be`` (best-effort, depth-1 QoS on both nodes).
    """
    with Fleet(domain) as fleet, probe(domain, "latency_probe") as pr:
        fleet.start(echo_command("/echo"), "echo")
        fleet.start(echo_command("/lean_echo", executor="lean"), "lean_echo")
        decimation = shipped_decimation()

        def params_of(subject: str, **extra: Any) -> dict[str, Any]:
            return {
                **SUBJECTS[subject].controller_params(),
                "law": "inverse_dynamics",
                "state_decimation": decimation,
                **extra,
            }

        for subject in subjects:
            fleet.start(
                controller_command(params_of(subject), namespace(subject)), f"controller_{subject}"
            )
        clock = [0]
        targets: dict[str, Target] = {}
        for subject in subjects:
            targets[f"controller:{subject}"] = Target(pr, namespace(subject), subject, clock)
            targets[f"echo:{subject}"] = Target(pr, "/echo", subject, clock)
            targets[f"lean_echo:{subject}"] = Target(pr, "/lean_echo", subject, clock)
        # label -> whose echo measurements it is compared with
        baseline = {subject: subject for subject in subjects}
        if variants:
            subject = subjects[0]
            every = f"{subject}/every_cycle"
            every_cycle = params_of(subject, state_decimation=1)
            fleet.start(controller_command(every_cycle, "/ctl_every"), "controller_every")
            targets[f"controller:{every}"] = Target(pr, "/ctl_every", subject, clock)
            baseline[every] = subject  # the same echoes and QoS as the subject
            fleet.start(
                controller_command(params_of(subject, qos_best_effort=True), "/ctl_be"), "ctl_be"
            )
            fleet.start(echo_command("/echo_be", best_effort=True), "echo_be")
            fleet.start(
                echo_command("/lean_echo_be", best_effort=True, executor="lean"), "lean_echo_be"
            )
            label = f"{subject}/be"
            baseline[label] = label
            targets[f"controller:{label}"] = Target(pr, "/ctl_be", subject, clock, True)
            targets[f"echo:{label}"] = Target(pr, "/echo_be", subject, clock, True)
            targets[f"lean_echo:{label}"] = Target(pr, "/lean_echo_be", subject, clock, True)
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
        for target in targets.values():
            target.close()
    samples = {name: [x for b in bs for x in b] for name, bs in raw.items()}
    # Per-round medians give the round-by-round ratio of the two candidates.
    round_medians = {name: [float(np.nanmedian(b)) for b in bs] for name, bs in raw.items()}
    result: dict[str, Any] = {
        "rounds": rounds,
        "burst": burst,
        "state_decimation": shipped_decimation(),
        "subjects": {},
    }
    for subject, base in baseline.items():
        ctl = np.asarray(samples[f"controller:{subject}"])
        echo = np.asarray(samples[f"echo:{base}"])
        lean = np.asarray(samples[f"lean_echo:{base}"])
        s_ctl = summary(ctl[np.isfinite(ctl)], 1e-3)
        s_echo = summary(echo[np.isfinite(echo)], 1e-3)
        s_lean = summary(lean[np.isfinite(lean)], 1e-3)
        result["subjects"][subject] = {
            "dof": targets[f"controller:{subject}"].n,
            "controller_us": s_ctl,
            "lean_echo_us": s_lean,
            "echo_us": s_echo,
            "ratio": ratio(s_ctl, s_lean),
            "ratio_to_executor_echo": ratio(s_ctl, s_echo),
            "ratio_per_round_median": per_round_ratio(
                round_medians, f"controller:{subject}", f"lean_echo:{base}"
            ),
            "lost": {
                "controller": int(np.sum(~np.isfinite(ctl))),
                "lean_echo": int(np.sum(~np.isfinite(lean))),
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
