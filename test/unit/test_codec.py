"""jointctl_ros.ros.codec against rclpy.serialization, both ways."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from control_msgs.msg import JointTrajectoryControllerState
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension

from jointctl_ros.core.exceptions import StateError
from jointctl_ros.ros import codec
from test.support import messages

# rclpy's ``serialize_message`` leaves CDR padding bytes uninitialised and returns a few
# bytes past the end of the message; so "byte-identical" is checked as: every byte of the
# codec's encoding equals rclpy's at the same offset, except padding, which the codec writes
# as zero; rclpy decodes the codec's bytes to an equal message, and the codec decodes
# rclpy's bytes to equal fields. Lengths 0..4 of names and labels cover every alignment of
# the fields after them.

FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# Joint names: any Unicode but NUL and surrogates (a ROS string is NUL-terminated UTF-8).
names_text = st.text(
    st.characters(exclude_categories=["Cs"], exclude_characters="\x00"),
    max_size=6,
)
floats = st.floats(allow_nan=False, width=64)
stamps = st.tuples(st.integers(-(2**31), 2**31 - 1), st.integers(0, 2**32 - 1))


def assert_same_bytes(ours: bytes, theirs: bytes) -> None:
    assert len(theirs) >= len(ours)
    differ = [i for i in range(len(ours)) if ours[i] != theirs[i]]
    # Only padding may differ, and the codec zeroes padding; a data byte that differed
    # would also break the decoding checks next to every call of this helper.
    assert all(ours[i] == 0 for i in differ), (ours.hex(), theirs.hex())
    assert ours[:4] == codec.ENCAPSULATION


def joint_state(
    sec: int, nanosec: int, frame: str, names: list[str], p: Any, v: Any, e: Any
) -> JointState:
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    msg.header.frame_id = frame
    msg.name = names
    msg.position, msg.velocity, msg.effort = list(p), list(v), list(e)
    return msg


@FAST
@given(
    stamps,
    names_text,
    st.lists(names_text, max_size=5),
    st.lists(floats, max_size=5),
    st.lists(floats, max_size=5),
    st.lists(floats, max_size=5),
)
def test_joint_state_both_ways(
    stamp: tuple[int, int],
    frame: str,
    names: list[str],
    p: list[float],
    v: list[float],
    e: list[float],
) -> None:
    sec, nanosec = stamp
    msg = joint_state(sec, nanosec, frame, names, p, v, e)
    ours = messages.encode_joint_state(sec, nanosec, names, p, v, e, frame_id=frame)
    theirs = serialize_message(msg)
    assert_same_bytes(ours, theirs)
    assert deserialize_message(ours, JointState) == msg
    for raw in (ours, theirs):
        fields = codec.decode_joint_state(raw)
        assert (fields.sec, fields.nanosec, fields.frame_id, fields.name) == (*stamp, frame, names)
        for got, want in ((fields.position, p), (fields.velocity, v), (fields.effort, e)):
            assert got.tolist() == list(want)


@FAST
@given(stamps, st.lists(names_text, min_size=0, max_size=5, unique=True), st.data())
def test_joint_state_encoder_is_the_message(
    stamp: tuple[int, int], names: list[str], data: st.DataObject
) -> None:
    n = len(names)
    sec, nanosec = stamp
    q, dq, tau = (np.array(data.draw(st.lists(floats, min_size=n, max_size=n))) for _ in range(3))
    ours = codec.JointStateEncoder(names).encode(sec, nanosec, q, dq, tau)
    msg = joint_state(sec, nanosec, "", names, q, dq, tau)
    assert ours == messages.encode_joint_state(sec, nanosec, names, q, dq, tau)
    assert_same_bytes(ours, serialize_message(msg))
    assert deserialize_message(ours, JointState) == msg


@FAST
@given(
    st.lists(
        st.tuples(names_text, st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1)), max_size=3
    ),
    st.integers(0, 2**32 - 1),
    st.lists(floats, max_size=6),
)
def test_float64_array_both_ways(
    dims: list[tuple[str, int, int]], data_offset: int, data: list[float]
) -> None:
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=a, size=b, stride=c) for a, b, c in dims]
    msg.layout.data_offset = data_offset
    msg.data = data
    dim = [codec.Dimension(*d) for d in dims]
    ours = messages.encode_float64_array(data, dim, data_offset)
    theirs = serialize_message(msg)
    assert_same_bytes(ours, theirs)
    assert deserialize_message(ours, Float64MultiArray) == msg
    for raw in (ours, theirs):
        fields = codec.decode_float64_array(raw)
        assert fields.dim == dim and fields.data_offset == data_offset
        assert fields.data.tolist() == data


@FAST
@given(st.integers(0, 9), names_text, st.data())
def test_command_encoder_and_decoder(n: int, label: str, data: st.DataObject) -> None:
    finite = st.floats(allow_nan=False, allow_infinity=False)
    tau = np.array(data.draw(st.lists(finite, min_size=n, max_size=n)))
    ours = codec.CommandEncoder(n).encode(tau, label)
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=n, stride=n)]
    msg.data = tau.tolist()
    assert_same_bytes(ours, serialize_message(msg))
    assert deserialize_message(ours, Float64MultiArray) == msg
    got, got_label = codec.CommandDecoder(n).decode(serialize_message(msg))
    assert got.tolist() == tau.tolist() and got_label == label


@FAST
@given(stamps, floats)
def test_clock_and_float64(stamp: tuple[int, int], value: float) -> None:
    clock = Clock(clock=Time(sec=stamp[0], nanosec=stamp[1]))
    assert_same_bytes(codec.encode_clock(*stamp), serialize_message(clock))
    assert deserialize_message(codec.encode_clock(*stamp), Clock) == clock
    assert codec.encode_float64(value) == serialize_message(Float64(data=value))[:12]
    assert codec.decode_float64(serialize_message(Float64(data=value))) == value


@FAST
@given(
    stamps,
    names_text,
    st.lists(names_text, min_size=0, max_size=5, unique=True),
    st.data(),
)
def test_controller_state_encoder_is_the_message(
    stamp: tuple[int, int], frame: str, names: list[str], data: st.DataObject
) -> None:
    n = len(names)
    arrays = [np.array(data.draw(st.lists(floats, min_size=n, max_size=n))) for _ in range(8)]
    encoder = codec.ControllerStateEncoder(names, frame)
    msg = JointTrajectoryControllerState()
    msg.header.stamp = Time(sec=stamp[0], nanosec=stamp[1])
    msg.header.frame_id = frame
    msg.joint_names = names
    ref, fb, err, out = msg.reference, msg.feedback, msg.error, msg.output
    ref.positions, ref.velocities, ref.accelerations = (a.tolist() for a in arrays[:3])
    fb.positions, fb.velocities = arrays[3].tolist(), arrays[4].tolist()
    err.positions, err.velocities = arrays[5].tolist(), arrays[6].tolist()
    out.effort = arrays[7].tolist()
    msg.speed_scaling_factor = 1.0
    # Twice: the second message must not keep anything of the first.
    a7, a6, a5 = arrays[7], arrays[6], arrays[5]
    encoder.encode(1, 2, (a7, a7, a7), (a6, a6), (a5, a5), arrays[4])
    reference = (arrays[0], arrays[1], arrays[2])
    ours = encoder.encode(*stamp, reference, (arrays[3], arrays[4]), (a5, a6), a7)
    assert_same_bytes(ours, serialize_message(msg))
    assert deserialize_message(ours, JointTrajectoryControllerState) == msg


def controller_state(data: st.DataObject, names: list[str], sec: int) -> Any:
    """A JointTrajectoryControllerState with any field filled (multi-DOF ones too)."""
    from geometry_msgs.msg import Transform, Twist

    msg = JointTrajectoryControllerState()
    msg.header.stamp = Time(sec=sec, nanosec=data.draw(st.integers(0, 10**9 - 1)))
    msg.header.frame_id = data.draw(names_text)
    msg.joint_names = names
    for point in (msg.reference, msg.feedback, msg.error, msg.output):
        for field in ("positions", "velocities", "accelerations", "effort"):
            length = data.draw(st.sampled_from([0, len(names)]))
            setattr(point, field, data.draw(st.lists(floats, min_size=length, max_size=length)))
        point.time_from_start.sec = data.draw(st.integers(-(2**31), 2**31 - 1))
    msg.multi_dof_joint_names = data.draw(st.lists(names_text, max_size=2))
    for point in (msg.multi_dof_reference, msg.multi_dof_output):
        point.transforms = [Transform()] * data.draw(st.integers(0, 2))
        point.accelerations = [Twist()] * data.draw(st.integers(0, 2))
    msg.speed_scaling_factor = data.draw(floats)
    return msg


@FAST
@given(st.lists(names_text, min_size=0, max_size=4, unique=True), st.data())
def test_controller_state_decoder_reads_the_message(names: list[str], data: st.DataObject) -> None:
    """Any writer's message decodes to its fields; a second message of the same shape
    (the cached offsets) and one of another shape decode right too."""
    decoder = codec.ControllerStateDecoder()
    first = controller_state(data, names, 1)
    same_shape = deserialize_message(serialize_message(first), JointTrajectoryControllerState)
    same_shape.header.stamp.sec = 2
    for point in (same_shape.reference, same_shape.feedback, same_shape.error, same_shape.output):
        point.positions = [x + 1.0 for x in point.positions]
        point.effort = [x - 1.0 for x in point.effort]
    other = controller_state(data, names, 3)
    for msg in (first, same_shape, other, first):
        got = decoder.decode(serialize_message(msg))
        assert (got.sec, got.nanosec) == (msg.header.stamp.sec, msg.header.stamp.nanosec)
        assert got.joint_names == tuple(names)
        ref, fb, err, out = msg.reference, msg.feedback, msg.error, msg.output
        expected = [
            ref.positions, ref.velocities, ref.accelerations,
            fb.positions, fb.velocities, err.positions, err.velocities, out.effort,
        ]  # fmt: skip
        arrays = [*got.reference, *got.feedback, *got.error, got.effort]
        for have, want in zip(arrays, expected, strict=True):
            assert have.tolist() == list(want)


# ---------------------------------------------------------------------- the decoder's checks
JOINTS = ("j1", "j2", "j3")


def state_bytes(
    names: Sequence[str] = JOINTS,
    p: Sequence[float] = (0.1, 0.2, 0.3),
    v: Sequence[float] = (1.0, 2.0, 3.0),
    sec: int = 1,
    nanosec: int = 5,
) -> bytes:
    return messages.encode_joint_state(sec, nanosec, list(names), list(p), list(v))


def test_decoder_maps_by_name_and_caches_the_block() -> None:
    dec = codec.JointStateDecoder(JOINTS)
    q, dq = dec.decode(state_bytes(("x", "j3", "j1", "j2"), (9, 3, 1, 2), (9, 30, 10, 20)))
    assert q.tolist() == [1, 2, 3] and dq.tolist() == [10, 20, 30]
    assert (dec.sec, dec.nanosec) == (1, 5)
    q, _ = dec.decode(state_bytes(("x", "j3", "j1", "j2"), (9, 6, 4, 5), (0, 0, 0, 0)))
    assert q.tolist() == [4, 5, 6]
    q, _ = dec.decode(state_bytes())  # other names: the index is rebuilt
    assert q.tolist() == [0.1, 0.2, 0.3]


@pytest.mark.parametrize(
    ("raw", "text"),
    [
        (state_bytes(("j1", "j2")), "controlled joint(s) 'j3' missing"),
        (state_bytes(("j1", "j2", "j3", "j1"), (0,) * 4, (0,) * 4), "appears twice"),
        (state_bytes(p=(0, 0)), "position has 2 values for 3 names"),
        (state_bytes(v=()), "velocity has 0 values for 3 names"),
        (state_bytes(v=(0, math.nan, 0)), "velocity of joint 'j2' is not finite (nan)"),
        (state_bytes(p=(math.inf, 0, 0)), "position of joint 'j1' is not finite (inf)"),
        (b"", "not little-endian CDR"),
        (b"\x00\x00\x00\x00" + bytes(40), "not little-endian CDR"),
    ],
)
def test_decoder_refuses_bad_states(raw: bytes, text: str) -> None:
    with pytest.raises(StateError, match=None) as info:
        codec.JointStateDecoder(JOINTS).decode(raw)
    assert text in str(info.value)


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_malformed_bytes_raise_state_error_only(data: st.DataObject) -> None:
    """Truncated, cut or overwritten bytes: a StateError or a valid decoding, nothing else."""
    ones = np.ones(3)
    good = [
        state_bytes(),
        messages.encode_float64_array([1.0, 2.0, 3.0], [codec.Dimension("answers:1.5", 3, 3)]),
        codec.encode_clock(3, 4),
        codec.ControllerStateEncoder(JOINTS).encode(
            1, 2, (ones, ones, ones), (ones, ones), (ones, ones), ones
        ),
    ]
    raw = bytearray(data.draw(st.sampled_from(good)))
    cut = data.draw(st.integers(0, len(raw)))
    raw = raw[:cut] if data.draw(st.booleans()) else raw
    for _ in range(data.draw(st.integers(0, 3))):
        if raw:
            raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    blob = bytes(raw)
    decoders: list[Callable[[bytes], object]] = [
        codec.JointStateDecoder(JOINTS).decode,
        codec.decode_joint_state,
        codec.decode_float64_array,
        codec.CommandDecoder(3).decode,
        codec.decode_float64,
        codec.ControllerStateDecoder().decode,
    ]
    for decode in decoders:
        with contextlib.suppress(StateError):
            decode(blob)


def test_wrong_counts_are_named() -> None:
    raw = bytearray(state_bytes())
    # The name count sits after the stamp and the 1-byte frame_id (padded to 4).
    raw[20:24] = (1000).to_bytes(4, "little")
    with pytest.raises(StateError, match="name claims 1000 strings"):
        codec.JointStateDecoder(JOINTS).decode(bytes(raw))
    command = bytearray(messages.encode_float64_array([1.0, 2.0, 3.0]))
    command[12:16] = (10**6).to_bytes(4, "little")  # data count
    with pytest.raises(StateError, match="data claims 1000000 values"):
        codec.CommandDecoder(3).decode(bytes(command))
    with pytest.raises(StateError, match="2 values, expected 3"):
        codec.CommandDecoder(3, JOINTS).decode(messages.encode_float64_array([1.0, 2.0]))
    with pytest.raises(StateError, match="non-finite value nan for joint j2"):
        codec.CommandDecoder(3, JOINTS).decode(messages.encode_float64_array([1.0, math.nan, 2.0]))


@FAST
@given(st.data())
def test_decoder_fast_path_equals_the_checked_path(data: st.DataObject) -> None:
    """A long-lived decoder (cached names and layout) answers every message of a stream
    exactly as a fresh one does: same values and stamp, or the same error."""
    finite = st.floats(allow_nan=False, allow_infinity=False)
    frames = data.draw(st.lists(names_text, min_size=1, max_size=2))
    orders = data.draw(st.lists(st.permutations(JOINTS), min_size=1, max_size=2))
    dec = codec.JointStateDecoder(JOINTS)
    for k in range(data.draw(st.integers(2, 6))):
        order = data.draw(st.sampled_from(orders))
        p = data.draw(st.lists(st.one_of(finite, st.just(math.nan)), min_size=3, max_size=3))
        v = data.draw(st.lists(finite, min_size=data.draw(st.sampled_from([0, 3, 3])), max_size=3))
        e = data.draw(st.lists(finite, max_size=4))
        raw = messages.encode_joint_state(k, 9, order, p, v, e, data.draw(st.sampled_from(frames)))
        if data.draw(st.integers(0, 5)) == 0:  # now and then a truncated one
            raw = raw[: data.draw(st.integers(0, len(raw) - 1))]
        outcomes: list[Any] = []
        for decoder in (dec, codec.JointStateDecoder(JOINTS)):
            try:
                q, dq = decoder.decode(raw)
                outcomes.append((q.tolist(), dq.tolist(), decoder.sec, decoder.nanosec))
            except StateError as exc:
                outcomes.append(str(exc))
        assert outcomes[0] == outcomes[1]
        if not isinstance(outcomes[0], str):
            assert outcomes[0][0] == [p[order.index(j)] for j in JOINTS]


def test_a_message_cut_inside_its_efforts_is_refused_by_both_paths() -> None:
    """The efforts start 8-aligned after their count: a message cut inside them is refused
    the same way whether the decoder has a cached layout or not."""
    full = messages.encode_joint_state(1, 0, JOINTS, [0.0] * 3, [0.0] * 3, [1.0] * 3, "")
    for cut in range(1, 25):
        raw = full[: len(full) - cut]
        warm = codec.JointStateDecoder(JOINTS)
        warm.decode(full)
        outcomes = []
        for decoder in (warm, codec.JointStateDecoder(JOINTS)):
            with pytest.raises(StateError) as caught:
                decoder.decode(raw)
            outcomes.append(str(caught.value))
        assert outcomes[0] == outcomes[1], cut
