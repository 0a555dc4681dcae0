"""The recorder's decoding and its pairing of ``~/lyapunov`` with controller_state,
fed with the bytes and message info a reader thread hands it (no ROS graph)."""

from __future__ import annotations

import random
from types import SimpleNamespace
from typing import cast

import numpy as np
import pytest

from jointctl_ros.core.lockstep import answer_tag
from jointctl_ros.harness.recorder import (
    ControllerSample,
    LyapunovSample,
    TopicRecorder,
    pair_lyapunov,
)
from jointctl_ros.ros.background_node import BackgroundNode
from jointctl_ros.ros.codec import ControllerStateEncoder, Dimension, encode_float64
from jointctl_ros.ros.wait_loop import MessageInfo, message_info
from test.support.messages import encode_float64_array, encode_joint_state

JOINTS = ("a", "b", "c")


def recorder() -> TopicRecorder:
    """A recorder whose client is never asked for anything but its error type."""
    client = cast(BackgroundNode, SimpleNamespace(timeout_error=AssertionError))
    return TopicRecorder(client, JOINTS)


def control(k: int, sent_ns: int, sequence: int | None) -> ControllerSample:
    z = np.zeros(3)
    return ControllerSample(
        z, z, z, z, z, z, z, z, 0.001 * k, 0.0, list(JOINTS), MessageInfo(sent_ns, sequence)
    )


def cycles(n: int) -> tuple[list[ControllerSample], list[LyapunovSample]]:
    """n controller cycles: controller_state k sent at 1 ms·k, its V (= 100 + k) 20 µs
    later; sequence numbers from 1, per writer."""
    controls = [control(k, 1_000_000 * k, k + 1) for k in range(n)]
    values = [
        LyapunovSample(0.0, 100.0 + k, MessageInfo(1_000_000 * k + 20_000, k + 1)) for k in range(n)
    ]
    return controls, values


def as_dict(pairs: list[tuple[ControllerSample, float]]) -> dict[int, float]:
    return {round(c.stamp * 1000): v for c, v in pairs}


def test_each_value_goes_to_its_cycle_whatever_order_the_readers_took_them_in() -> None:
    controls, values = cycles(50)
    rng = random.Random(1)
    for _ in range(20):
        # Readers in two threads: either stream may be ahead, in any interleaving.
        taken_controls = controls[: rng.randrange(40, 51)]
        taken_values = values[: rng.randrange(0, 51)]
        rng.shuffle(taken_values)
        got = as_dict(pair_lyapunov(taken_controls, taken_values))
        # Never a wrong value; every V whose successor controller_state is here is paired.
        assert all(v == 100.0 + k for k, v in got.items())
        expected = {k for k in range(len(taken_controls) - 1) if values[k] in taken_values}
        assert set(got) == expected


def test_a_lost_controller_state_leaves_its_neighbours_unpaired_not_misfiled() -> None:
    controls, values = cycles(20)
    del controls[7]  # its V would otherwise be filed under cycle 6
    got = as_dict(pair_lyapunov(controls, values))
    assert all(v == 100.0 + k for k, v in got.items())
    assert 6 not in got and 7 not in got  # no proof which of V6, V7 is cycle 6's
    assert set(got) == set(range(19)) - {6, 7}


def test_lost_values_and_cycles_without_a_value_leave_gaps_only() -> None:
    controls, values = cycles(20)
    # A law without V for cycles 5-9 (the law switched), V13 lost on the way.
    kept = [v for k, v in enumerate(values) if not 5 <= k <= 9 and k != 13]
    got = as_dict(pair_lyapunov(controls, kept))
    assert got == {k: 100.0 + k for k in range(19) if not 5 <= k <= 9 and k != 13}


def test_without_sequence_numbers_the_source_time_alone_pairs() -> None:
    controls, values = cycles(10)
    bare = [control(k, c.sent.source_ns, None) for k, c in enumerate(controls)]
    assert as_dict(pair_lyapunov(bare, values[::-1])) == {k: 100.0 + k for k in range(9)}


def test_arrival_order_would_misfile_what_the_source_times_pair() -> None:
    # The lyapunov reader ran ahead: V0..V9 arrived before controller_states 1..9. Filing
    # each V under the last controller_state received (arrival order) puts them all on
    # cycle 0; the recorder pairs each with its own cycle.
    controls, values = cycles(10)
    rec = recorder()
    rec.controller_states.append(controls[0])
    rec.lyapunov_samples.extend(values)
    rec.controller_states.extend(controls[1:])
    t_v, v = rec.lyapunov_series()
    np.testing.assert_allclose(t_v, 0.001 * np.arange(9))
    np.testing.assert_allclose(v, 100.0 + np.arange(9))


def test_streams_are_decoded_and_mapped_into_the_recorders_joint_order() -> None:
    rec = recorder()
    order = ["c", "x", "a", "b"]  # the writer's order, with a joint the recorder ignores
    rec._on_state(
        encode_joint_state(2, 500_000_000, order, [3.0, 9.0, 1.0, 2.0], [30, 90, 10, 20]),
        MessageInfo(1, 1),
    )
    (state,) = rec.states
    assert state.stamp == 2.5 and rec.state_names == order
    np.testing.assert_array_equal(state.q, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(state.dq, [10.0, 20.0, 30.0])
    assert np.isnan(state.effort).all()  # the driver sent none

    encoder = ControllerStateEncoder(["b", "c", "a"])
    a = [np.array([2.0, 3.0, 1.0]) * (i + 1) for i in range(8)]
    raw = encoder.encode(1, 0, (a[0], a[1], a[2]), (a[3], a[4]), (a[5], a[6]), a[7])
    rec._on_controller_state(raw, MessageInfo(10, 1))
    rec._on_lyapunov(encode_float64(7.5), MessageInfo(11, 1))
    rec._on_controller_state(raw, MessageInfo(20, 2))
    (c, _) = rec.controller_states
    assert c.joint_names == ["b", "c", "a"] and c.stamp == 1.0
    for i, name in enumerate(("q_d", "dq_d", "ddq_d", "q", "dq", "e", "de", "tau")):
        np.testing.assert_array_equal(getattr(c, name), np.array([1.0, 2.0, 3.0]) * (i + 1))
    assert rec.lyapunov == [7.5]
    t_v, v = rec.lyapunov_series()
    assert (t_v.tolist(), v.tolist()) == ([1.0], [7.5])

    dim = [Dimension(answer_tag(3, 0), 3, 3)]
    rec._on_command(encode_float64_array([1.0, 2.0, 3.0], dim), MessageInfo(0, 1))
    rec._on_command(encode_float64_array([4.0, 5.0, 6.0]), MessageInfo(0, 2))
    assert [c.answers for c in rec.commands] == [3.0, None] and rec.answered == [3.0]
    np.testing.assert_array_equal(rec.command_array(), [[1, 2, 3], [4, 5, 6]])


def test_a_message_without_a_recorded_joint_is_refused_and_not_recorded() -> None:
    rec = recorder()
    with pytest.raises(Exception, match="'b'"):
        rec._on_state(encode_joint_state(0, 0, ["a", "c"], [0.0, 0.0]), MessageInfo(1, 1))
    assert not rec.states


def test_nothing_is_kept_while_not_recording_but_the_latest_samples() -> None:
    rec = recorder()
    rec.recording = False
    rec._on_state(encode_joint_state(1, 0, JOINTS, [1.0, 2.0, 3.0], [0, 0, 0]), MessageInfo(1, 1))
    assert rec.states == [] and rec.state_time == 1.0 and rec.states_seen == 1
    assert rec.trace(allow_empty=True).q.shape == (0, 3)
    with pytest.raises(AssertionError, match="no controller_state"):
        rec.trace()


def test_a_middleware_without_sequence_numbers_gives_none() -> None:
    """rmw reports "unsupported" as UINT64_MAX; the pairing then falls back to times."""
    unsupported = {"source_timestamp": 5, "publication_sequence_number": 2**64 - 1}
    assert message_info(unsupported) == MessageInfo(5, None)
    assert message_info({"source_timestamp": 5, "publication_sequence_number": 7}).sequence == 7
