"""Test messages as CDR bytes with any field lengths: inputs of the nodes' decoders."""

# The product encodes only what it publishes, with fixed lengths (codec.JointStateEncoder,
# codec.CommandEncoder); a test also needs short, long and mismatched fields, which these
# write, checked against rclpy's serialize_message in test/unit/test_codec.py.

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np

from jointctl_ros.ros.codec import ENCAPSULATION, Dimension

_ORIGIN = len(ENCAPSULATION)  # CDR alignment counts from the end of the header


class _Writer:
    def __init__(self) -> None:
        self.out = bytearray(ENCAPSULATION)

    def align(self, alignment: int) -> None:
        self.out += b"\x00" * (-(len(self.out) - _ORIGIN) % alignment)

    def u32(self, value: int) -> None:
        self.align(4)
        self.out += struct.pack("<I", value)

    def string(self, value: str) -> None:
        data = value.encode("utf-8") + b"\x00"
        self.u32(len(data))
        self.out += data

    def doubles(self, values: Sequence[float] | np.ndarray) -> None:
        data = np.ascontiguousarray(values, dtype="<f8")
        self.u32(data.shape[0])
        if data.shape[0]:
            self.align(8)
            self.out += data.tobytes()


def encode_joint_state(
    sec: int,
    nanosec: int,
    name: Sequence[str],
    position: Sequence[float] | np.ndarray,
    velocity: Sequence[float] | np.ndarray = (),
    effort: Sequence[float] | np.ndarray = (),
    frame_id: str = "",
) -> bytes:
    """sensor_msgs/JointState CDR bytes, every field of any length."""
    w = _Writer()
    w.out += struct.pack("<iI", sec, nanosec)
    w.string(frame_id)
    w.u32(len(name))
    for item in name:
        w.string(item)
    for values in (position, velocity, effort):
        w.doubles(values)
    return bytes(w.out)


def encode_float64_array(
    data: Sequence[float] | np.ndarray, dim: Sequence[Dimension] = (), data_offset: int = 0
) -> bytes:
    """std_msgs/Float64MultiArray CDR bytes, any layout and length."""
    w = _Writer()
    w.u32(len(dim))
    for d in dim:
        w.string(d.label)
        w.u32(d.size)
        w.u32(d.stride)
    w.u32(data_offset)
    w.doubles(data)
    return bytes(w.out)
