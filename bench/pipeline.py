"""Where the controller's cycle spends its time, stage by stage, in process."""

from __future__ import annotations

import time
from array import array
from collections.abc import Callable
from typing import Any

from control_msgs.msg import JointTrajectoryControllerState
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from bench.stats import interleaved, summary
from bench.typed_joint_state import JointStateReader
from jointctl_ros.core.config import load
from jointctl_ros.core.controller import Controller
from jointctl_ros.core.lockstep import answer_label
from jointctl_ros.core.trajectory.tolerances import Tolerances
from jointctl_ros.ros.codec import CommandEncoder, ControllerStateEncoder, JointStateDecoder
from jointctl_ros.ros.messages import doubles


def _batch(fn: Callable[[], Any], calls: int) -> Callable[[], float]:
    clock = time.perf_counter_ns

    def measure() -> float:
        t0 = clock()
        for _ in range(calls):
            fn()
        return (clock() - t0) / calls

    return measure


def measure(robot: str, rounds: int, calls: int = 50) -> dict[str, Any]:
    """Per-call cost [µs] of each stage for the shipped config of ``robot``.

    The stages of ``JointSpaceController.handle_state`` are timed on the real objects (the
    codec, Controller and its parts, the controller-state message), interleaved in rounds
    like every benchmark here; beside them, what the typed rclpy path costs for the same
    messages (deserialize + convert, assign + serialize). What it cannot see is the wait and
    the DDS write; the node-latency benchmark measures those against the echo nodes.
    """
    from bench.ros_io import config_params

    config, model = load(config_params(robot, "joint_space_controller"))
    ctl = Controller(config, model)
    reader = JointStateReader(config.joints)
    msg = JointState()
    msg.name = list(config.joints)
    middle = 0.5 * (model.position_lower + model.position_upper)
    msg.position = array("d", middle.tobytes())
    msg.velocity = array("d", bytes(8 * model.n))
    wire = serialize_message(msg)
    received = deserialize_message(wire, JointState)
    q, dq = reader.read(received)
    decoder = JointStateDecoder(config.joints)
    decoder.decode(wire)
    encoder = CommandEncoder(config.n)
    stamp = [0.0]

    def update() -> None:
        stamp[0] += 1e-3
        ctl.update(stamp[0], q, dq, 0.0)

    update()
    # A goal whose path tolerances are checked every cycle and never end it, so that the
    # per-cycle tolerance check is part of "Controller.update (all)".
    wide = [1e3] * model.n
    ctl.goal_monitor.arm(Tolerances.create(wide, wide, wide, wide, 0.0), end_time=float("inf"))
    command = Float64MultiArray()
    state_encoder = ControllerStateEncoder(config.joints)
    state_msg = JointTrajectoryControllerState()
    state_msg.joint_names = list(config.joints)
    ref = ctl.ref

    def encode_state() -> None:
        state_encoder.encode(
            5, 1000, (ref.q, ref.dq, ref.ddq), (ctl.q, ctl.dq), (ctl.e, ctl.de), ctl.command
        )

    def typed_state() -> None:
        """What a typed publisher costs the loop: fill the message, then serialize it."""
        m = state_msg
        m.reference.positions = doubles(ref.q)
        m.reference.velocities = doubles(ref.dq)
        m.reference.accelerations = doubles(ref.ddq)
        m.feedback.positions, m.feedback.velocities = doubles(ctl.q), doubles(ctl.dq)
        m.error.positions, m.error.velocities = doubles(ctl.e), doubles(ctl.de)
        m.output.effort = doubles(ctl.command)
        serialize_message(m)

    def assign_command() -> None:
        command.data = doubles(ctl.command)

    assign_command()
    stages: dict[str, Callable[[], Any]] = {
        "decode JointState bytes (codec)": lambda: decoder.decode(wire),
        "typed: deserialize JointState": lambda: deserialize_message(wire, JointState),
        "typed: JointStateReader.read": lambda: reader.read(received),
        "Controller.update (all)": update,
        "update › sampler.sample": lambda: ctl.sampler.sample(stamp[0], ctl.ref),
        "update › monitor.check": lambda: ctl.monitor.check(ctl.e),
        "update › goal_monitor.check": lambda: ctl.goal_monitor.check(stamp[0], ctl.e, ctl.de),
        "update › law.compute_into": lambda: ctl.law.compute_into(ctl.q, ctl.dq, ctl.ref, ctl._tau),
        "update › filter.apply": lambda: ctl.filter.apply(ctl._tau, 1e-3),
        "encode command bytes with tag (codec)": lambda: encoder.encode(
            ctl.command, answer_label(5, 1000)
        ),
        "typed: command.data = doubles(τ)": assign_command,
        "typed: serialize command": lambda: serialize_message(command),
        "encode controller_state bytes (codec)": encode_state,
        "typed: fill + serialize controller_state": typed_state,
        "lyapunov (pd_gravity only)": lambda: ctl.lyapunov(),
    }
    samples = interleaved({k: _batch(fn, calls) for k, fn in stages.items()}, rounds)
    return {
        "robot": robot,
        "law": config.law,
        "us": {k: summary(v, 1e-3) for k, v in samples.items()},
    }
