"""Proposed hot-path replacements for the controller node, measured by bench/proposals_ab.py.

They live here, not in the node, because the node files belong to another engineer:
each class is a drop-in for the part named in its docstring, with the same results
(test/test_bench_smoke.py checks that against the current part).

* :class:`RawJointStateReader`: reads q, q̇ and the stamp straight from the CDR bytes of
  a raw subscription (``create_subscription(..., raw=True)``), instead of rclpy building
  a Python JointState (7 name strings, 3 arrays) that the reader then converts again.
  The name block is compared as bytes: the index is rebuilt only when it changes.
* :class:`RawCommandEncoder`: the Float64MultiArray command (with its answer-tag label)
  as CDR bytes for ``Publisher.publish(bytes)``, skipping the Python message conversion.

(The former LeanTorqueFilter and fast_check_finite proposals are now the implementation
of jointctl_ros.core.safety.TorqueFilter and check_finite.)
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np

from jointctl_ros.core.exceptions import StateError

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian


def _align(offset: int, alignment: int) -> int:
    """Offset rounded up to ``alignment``, counted from the end of the encapsulation."""
    return offset + (-(offset - 4)) % alignment


class RawJointStateReader:
    """sensor_msgs/JointState CDR bytes -> (stamp [s], q [rad], q̇ [rad/s]).

    Same checks and buffers as jointctl_ros.ros.messages.JointStateReader; the finiteness
    check is left to the Controller, which does it anyway.
    """

    def __init__(self, joint_names: Sequence[str]) -> None:
        self.joint_names = tuple(joint_names)
        self.n = len(self.joint_names)
        self._block: bytes | None = None  # the name sequence the index was built for
        self._count = 0
        self._index = np.zeros(self.n, dtype=np.intp)
        self.q = np.zeros(self.n)
        self.dq = np.zeros(self.n)
        self.sec = 0
        self.nanosec = 0

    def _rebuild(self, raw: bytes, start: int) -> None:
        offset = _align(start, 4)
        (count,) = _U32.unpack_from(raw, offset)
        offset += 4
        names = []
        for _ in range(count):
            offset = _align(offset, 4)
            (length,) = _U32.unpack_from(raw, offset)
            names.append(raw[offset + 4 : offset + 3 + length].decode())
            offset += 4 + length
        lookup = {name: i for i, name in enumerate(names)}
        missing = [name for name in self.joint_names if name not in lookup]
        if missing:
            raise StateError(
                f"joint_states: controlled joint(s) {', '.join(map(repr, missing))} missing "
                f"(message names: {', '.join(names) or 'none'})"
            )
        if len(lookup) != len(names):
            raise StateError("joint_states: a joint name appears twice")
        self._index[:] = [lookup[name] for name in self.joint_names]
        self._block, self._count = raw[start:offset], count

    def _doubles(self, raw: bytes, offset: int, field: str) -> tuple[np.ndarray, int]:
        offset = _align(offset, 4)
        (count,) = _U32.unpack_from(raw, offset)
        if count != self._count:
            raise StateError(f"joint_states: {field} has {count} values for {self._count} names")
        offset = _align(offset + 4, 8)
        return np.frombuffer(raw, "<f8", count, offset), offset + 8 * count

    def read(self, raw: bytes) -> tuple[float, np.ndarray, np.ndarray]:
        self.sec, self.nanosec = _STAMP.unpack_from(raw, 4)
        (frame_len,) = _U32.unpack_from(raw, 12)
        start = 16 + frame_len  # the name sequence follows header.frame_id
        block = self._block
        if block is None or raw[start : start + len(block)] != block:
            self._rebuild(raw, start)
            block = self._block
            assert block is not None
        position, offset = self._doubles(raw, start + len(block), "position")
        velocity, _ = self._doubles(raw, offset, "velocity")
        np.take(position, self._index, out=self.q)
        np.take(velocity, self._index, out=self.dq)
        return self.sec + self.nanosec * 1e-9, self.q, self.dq


class RawCommandEncoder:
    """std_msgs/Float64MultiArray CDR bytes: one layout dimension (label, size n,
    stride n), data_offset 0, n doubles. The prefix is rebuilt only when the label's
    length changes."""

    def __init__(self, n: int) -> None:
        self.n = n
        self._label = ""
        self._prefix = b""
        self._dims_tail = struct.pack("<IIII", n, n, 0, n)  # size, stride, offset, count

    def encode(self, tau: np.ndarray, label: str) -> bytes:
        if label != self._label:
            text = label.encode() + b"\x00"
            head = _ENCAPSULATION + struct.pack("<II", 1, len(text)) + text
            head += b"\x00" * ((-(len(head) - 4)) % 4) + self._dims_tail
            self._prefix = head + b"\x00" * ((-(len(head) - 4)) % 8)
            self._label = label
        return self._prefix + np.ascontiguousarray(tau, dtype="<f8").tobytes()
