"""What a sleep costs the next cycle: the controller's stages timed right after a wake-up."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from bench.ros_io import config_params
from bench.stats import interleaved, summary
from jointctl_ros.core.config import load
from jointctl_ros.core.controller import Controller
from jointctl_ros.core.lockstep import answer_label
from jointctl_ros.ros.codec import (
    CommandEncoder,
    JointStateDecoder,
    JointStateEncoder,
    decode_joint_state,
)

#: sleep before each timed call [µs]; 0: back to back
GAPS_US = (0, 50, 200, 1000)


def _stages(robot: str) -> dict[str, Callable[[], Any]]:
    config, model = load(
        {**config_params(robot, "joint_space_controller"), "law": "inverse_dynamics"}
    )
    ctl = Controller(config, model)
    q = 0.5 * (model.position_lower + model.position_upper)
    zeros = np.zeros(model.n)
    raw = JointStateEncoder(config.joints).encode(1, 0, q, zeros, zeros)
    decoder = JointStateDecoder(config.joints)
    encoder = CommandEncoder(config.n)
    clock = [1.0]

    decoder.decode(raw)
    state = decoder.state.copy()

    def update() -> None:
        clock[0] += 1e-3
        ctl.update_state(clock[0], state, 0.0)

    def cycle() -> None:  # the node's _cycle
        decoder.decode(raw)
        clock[0] += 1e-3
        tau = ctl.update_state(clock[0], decoder.state, 0.0)
        assert tau is not None
        encoder.encode(tau, answer_label(decoder.sec, decoder.nanosec))

    def echo() -> None:
        state = decode_joint_state(raw)
        encoder.encode(zeros, answer_label(state.sec, state.nanosec))

    stages = {
        "controller: decode": lambda: decoder.decode(raw),
        "controller: Controller.update": update,
        "controller: decode + update + encode": cycle,
        "lean echo: decode + encode": echo,
    }
    for fn in stages.values():
        fn()
    return stages


def _after_sleep(fn: Callable[[], Any], gap_s: float, calls: int) -> Callable[[], list[float]]:
    clock = time.perf_counter_ns

    def run() -> list[float]:
        out: list[float] = []
        for _ in range(calls):
            if gap_s:
                time.sleep(gap_s)
            t0 = clock()
            fn()
            out.append(clock() - t0)
        return out

    return run


def measure(
    robot: str, rounds: int, calls: int = 50, gaps_us: Sequence[int] = GAPS_US
) -> dict[str, Any]:
    """Per-call cost [µs] of each stage after each sleep, and its ratio to back to back.

    A node's loop thread sleeps in ``rcl_wait`` between two states. On a virtual machine an
    idle vCPU is handed back to the host, and the code that runs after the wake-up finds its
    caches cold: the same Python costs several times what it costs in a back-to-back loop.
    Here the stages of a cycle (decode the state, ``Controller.update``, encode the command)
    and the lean echo's own work (the general decoder, the command encoder) are timed once
    per wake-up after sleeping a given time, the gaps interleaved in rounds. What it shows:
    how much of a node's answer time is the machine's wake-up cost, proportional to the
    Python a cycle runs, rather than the arithmetic.
    """
    stages = _stages(robot)
    candidates = {
        f"{name}|{gap}": _after_sleep(fn, gap * 1e-6, calls)
        for name, fn in stages.items()
        for gap in gaps_us
    }
    samples = interleaved(candidates, rounds)
    out: dict[str, Any] = {"robot": robot, "gaps_us": list(gaps_us), "stages": {}}
    for name in stages:
        per_gap = {
            gap: summary([x for batch in samples[f"{name}|{gap}"] for x in batch], 1e-3)
            for gap in gaps_us
        }
        base = per_gap[gaps_us[0]]["median"]
        out["stages"][name] = {
            str(gap): {**s, "ratio_to_back_to_back": s["median"] / base}
            for gap, s in per_gap.items()
        }
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(measure("iiwa", 10), indent=1))
