"""The benchmarks' small pure parts: the synthetic chain, the interleaved timing and its
summary, and the typed JointState reader (it maps by name, refuses what the codec does)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from bench.stats import interleaved, summary
from bench.synthetic_chain import chain_urdf, joint_names
from bench.typed_joint_state import JointStateReader
from jointctl_ros.core.exceptions import StateError
from jointctl_ros.core.model import RobotModel


def _joint_state(names: list[str], q: list[float], dq: list[float]) -> JointState:
    msg = JointState()
    msg.name, msg.position, msg.velocity = names, q, dq
    return msg


def test_joint_state_reader_maps_by_name_and_ignores_extra_joints() -> None:
    names = [f"j{i}" for i in range(3)]
    reader = JointStateReader(names)
    q, dq = reader.read(
        _joint_state(["extra", "j2", "j0", "j1"], [9.0, 2.0, 0.0, 1.0], [0.0, 0.2, 0.0, 0.1])
    )
    np.testing.assert_array_equal(q, [0.0, 1.0, 2.0])
    np.testing.assert_array_equal(dq, [0.0, 0.1, 0.2])
    with pytest.raises(StateError, match="'j1' missing"):
        reader.read(_joint_state(["j0", "j2"], [0.0, 0.0], [0.0, 0.0]))
    with pytest.raises(StateError, match="velocity has 2 values for 3 names"):
        reader.read(_joint_state(["j0", "j1", "j2"], [0.0] * 3, [0.0] * 2))
    with pytest.raises(StateError, match="position of joint 'j2' is not finite"):
        reader.read(_joint_state(["j2", "j1", "j0"], [np.nan, 0.0, 0.0], [0.0] * 3))


def test_synthetic_chain_is_a_30_dof_model_with_coupled_dynamics() -> None:
    model = RobotModel.from_urdf(chain_urdf(30))
    assert model.n == 30
    assert model.joint_names == tuple(joint_names(30))
    B = model.B(np.full(30, 0.3))
    assert np.all(np.linalg.eigvalsh(B) > 0)
    assert abs(B[0, 1]) > 1e-6  # neighbouring joints are coupled


def test_interleaved_rotates_the_order_and_summary_reports_the_tail() -> None:
    calls: list[str] = []

    def timed(name: str) -> Callable[[], float]:
        def run() -> float:
            calls.append(name)
            return 1.0

        return run

    samples = interleaved({n: timed(n) for n in "abc"}, 3)
    assert calls == ["a", "b", "c", "b", "c", "a", "c", "a", "b"]
    assert samples == {"a": [1.0] * 3, "b": [1.0] * 3, "c": [1.0] * 3}
    s = summary(list(range(1, 101)))
    assert (s["median"], s["max"]) == (50.5, 100.0)
    assert 99.0 < s["p99"] < 100.0
