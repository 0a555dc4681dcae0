"""The typed rclpy path the codec replaced, kept as bench/pipeline.py's baseline: a
deserialized sensor_msgs/JointState mapped by name to (q, q̇)."""

from __future__ import annotations

from array import array
from collections.abc import Sequence

import numpy as np
from sensor_msgs.msg import JointState

from jointctl_ros.core.exceptions import StateError
from jointctl_ros.core.safety import all_finite
from jointctl_ros.ros.codec import check_finite_state, joint_index


def _as_array(values: Sequence[float]) -> np.ndarray:
    # rclpy hands float64[] fields over as array('d'): view it without copying.
    if isinstance(values, array):
        return np.frombuffer(values, dtype=float) if len(values) else np.zeros(0)
    return np.asarray(values, dtype=float)


class JointStateReader:
    """sensor_msgs/JointState -> q [rad], q̇ [rad/s] in the controller's joint order.

    Args:
        joint_names: the controlled joints, in the controller's order.
    """

    def __init__(self, joint_names: Sequence[str]) -> None:
        self.joint_names = tuple(joint_names)
        self.n = len(self.joint_names)
        self._names: list[str] | None = None  # the incoming name list the index is for
        self._index = np.zeros(self.n, dtype=np.intp)
        self.q = np.zeros(self.n)
        self.dq = np.zeros(self.n)

    def read(self, msg: JointState) -> tuple[np.ndarray, np.ndarray]:
        """Fill and return (q, q̇), shape (n,) each (reused buffers).

        Raises:
            StateError: a controlled joint is missing, a field has the wrong length, or a
                value is NaN/Inf; the message names the joint or the field.
        """
        names = msg.name
        if names != self._names:
            self._rebuild(names)
        m = len(names)
        position, velocity = _as_array(msg.position), _as_array(msg.velocity)
        if position.shape[0] != m:
            raise StateError(f"joint_states: position has {position.shape[0]} values for {m} names")
        if velocity.shape[0] != m:
            raise StateError(
                f"joint_states: velocity has {velocity.shape[0]} values for {m} names "
                "(the controller needs velocities)"
            )
        np.take(position, self._index, out=self.q)
        np.take(velocity, self._index, out=self.dq)
        if not (all_finite(self.q) and all_finite(self.dq)):
            check_finite_state(self.joint_names, self.q, self.dq)
        return self.q, self.dq

    def _rebuild(self, names: Sequence[str]) -> None:
        self._names = None  # until the new names pass the checks
        self._index[:] = joint_index(self.joint_names, names)
        self._names = list(names)
