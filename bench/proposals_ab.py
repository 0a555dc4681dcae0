"""Current node parts vs. the proposals in bench/proposals.py, in process, A/B per round.

Each pair does the same work on the same input; a sample is the mean over a batch, the
two alternate in order round by round, and the speed-up is the median of the per-round
ratios. The adopted proposals (the lean TorqueFilter, check_finite's fast path) are
measured plainly, as the parts they now are.
"""

from __future__ import annotations

import time
from array import array
from collections.abc import Callable
from typing import Any

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from bench.proposals import RawCommandEncoder, RawJointStateReader
from bench.ros_io import config_params
from bench.stats import interleaved, per_round_ratio, summary
from jointctl_ros.core.config import load
from jointctl_ros.core.controller import Controller
from jointctl_ros.core.safety import TorqueFilter, check_finite
from jointctl_ros.ros.lockstep import answer_tag
from jointctl_ros.ros.messages import JointStateReader, doubles

Pair = tuple[Callable[[], Any], Callable[[], Any]]


def sample_state(names: list[str]) -> JointState:
    """A JointState in another order than ``names``, with one extra joint."""
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 5, 1000
    msg.header.frame_id = "world"
    msg.name = ["extra_joint", *reversed(names)]
    msg.position = array("d", np.linspace(-0.5, 0.5, len(names) + 1))
    msg.velocity = array("d", np.linspace(0.2, -0.2, len(names) + 1))
    return msg


def pairs(robot: str = "iiwa") -> tuple[dict[str, Pair], dict[str, Callable[[], Any]]]:
    """(current vs proposed pairs, plain measurements of the adopted parts)."""
    config, model = load(config_params(robot, "joint_space_controller"))
    names = list(config.joints)
    n = len(names)
    wire = serialize_message(sample_state(names))
    reader, raw_reader = JointStateReader(names), RawJointStateReader(names)

    def read_now() -> None:
        msg = deserialize_message(wire, JointState)
        reader.read(msg)

    tau = np.linspace(-5.0, 5.0, n)
    command = Float64MultiArray()
    dim = MultiArrayDimension(size=n, stride=n)
    command.layout.dim = [dim]
    encoder = RawCommandEncoder(n)
    label = answer_tag(5, 1000)

    def encode_now() -> None:
        command.data = doubles(tau)
        dim.label = label
        serialize_message(command)

    out = np.empty(n)
    filt = TorqueFilter(config.torque_limits, config.max_torque_rate)
    filt.reset(tau)
    q = 0.5 * (model.position_lower + model.position_upper)
    dq = np.zeros(n)
    ctl = Controller(config, model)
    stamp = [0.0]

    def update() -> None:
        stamp[0] += 1e-3
        ctl.update(stamp[0], q, dq, 0.0)

    ab = {
        "joint state in: deserialize + JointStateReader.read vs raw CDR reader": (
            read_now,
            lambda: raw_reader.read(wire),
        ),
        "command out: message fields + serialise vs raw CDR bytes": (
            encode_now,
            lambda: encoder.encode(tau, label),
        ),
    }
    plain = {
        "TorqueFilter.apply": lambda: filt.apply(tau, 1e-3, out),
        "safety.check_finite": lambda: check_finite("position", q, names),
        "Controller.update": update,
    }
    return ab, plain


def _batch(fn: Callable[[], Any], calls: int) -> Callable[[], float]:
    clock = time.perf_counter_ns

    def measure() -> float:
        t0 = clock()
        for _ in range(calls):
            fn()
        return (clock() - t0) / calls

    return measure


def measure(rounds: int, calls: int = 200) -> dict[str, Any]:
    """``pairs``: current vs proposed, A/B per round; ``adopted``: plain medians [µs] of
    parts whose proposals were adopted (safety.TorqueFilter, check_finite)."""
    current_vs_proposed, plain = pairs()
    out: dict[str, Any] = {"pairs": {}, "adopted": {}}
    for label, (current, proposed) in current_vs_proposed.items():
        samples = interleaved(
            {"current": _batch(current, calls), "proposed": _batch(proposed, calls)}, rounds
        )
        out["pairs"][label] = {
            "current_us": summary(samples["current"], 1e-3)["median"],
            "proposed_us": summary(samples["proposed"], 1e-3)["median"],
            "speedup": per_round_ratio(samples, "current", "proposed"),
        }
    samples = interleaved({label: _batch(fn, calls) for label, fn in plain.items()}, rounds)
    for label, values in samples.items():
        out["adopted"][label] = summary(values, 1e-3)
    return out
