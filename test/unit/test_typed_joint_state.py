"""The benchmark's typed JointState reader maps by name and refuses what the codec refuses."""

from __future__ import annotations

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from bench.typed_joint_state import JointStateReader
from jointctl_ros.core.exceptions import StateError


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
