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
* :class:`LeanTorqueFilter`: TorqueFilter.apply with 7 numpy calls instead of ~17; the
  diagnostic flags are evaluated when read (once per second), not every cycle.
* :func:`fast_check_finite`: safety.check_finite with a one-call fast path.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from jointctl_ros.exceptions import StateError
from jointctl_ros.safety import TorqueFilter

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian


def _align(offset: int, alignment: int) -> int:
    """Offset rounded up to ``alignment``, counted from the end of the encapsulation."""
    return offset + (-(offset - 4)) % alignment


class RawJointStateReader:
    """sensor_msgs/JointState CDR bytes -> (stamp [s], q [rad], q̇ [rad/s]).

    Same checks and buffers as jointctl_ros.messages.JointStateReader; the finiteness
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


class LeanTorqueFilter(TorqueFilter):
    """TorqueFilter with the same outputs, counters and flags, cheaper per cycle.

    One clip against precomputed ±limits, the rate bounds from a step cached per Δt,
    one clip against them; ``clamped`` and ``rate_limited`` are computed from the last
    cycle's buffers when read.
    """

    def __init__(
        self,
        effort_limit: npt.ArrayLike,
        max_torque_rate: npt.ArrayLike = np.inf,
        max_step_dt: float = 0.01,
    ) -> None:
        super().__init__(effort_limit, max_torque_rate, max_step_dt)
        n = self.n
        self._neg_limit = -self.effort_limit
        self._lo, self._hi = np.empty(n), np.empty(n)
        self._pre, self._post = np.empty(n), np.empty(n)  # before/after the rate clip
        self._dt_key: float | None = None
        self._applied = self._rate_applied = False

    @property
    def clamped(self) -> bool:
        return self._applied and bool(np.any(np.abs(self._pre) >= self.effort_limit))

    @clamped.setter
    def clamped(self, value: bool) -> None:
        pass  # derived from the buffers; the base class's assignments are ignored

    @property
    def rate_limited(self) -> bool:
        return self._rate_applied and not np.array_equal(self._pre, self._post)

    @rate_limited.setter
    def rate_limited(self, value: bool) -> None:
        pass

    def apply(self, tau: np.ndarray, dt: float, out: np.ndarray | None = None) -> np.ndarray:
        if out is None:
            out = np.empty(self.n)
        if not math.isfinite(tau @ tau):  # NaN/Inf (or |τ| > 1e154): the exact check
            finite = np.isfinite(tau)
            if not finite.all():
                self.nonfinite_count += 1
                tau = np.where(finite, tau, self._last)
        np.clip(tau, self._neg_limit, self.effort_limit, out=out)
        np.copyto(self._pre, out)
        self._rate_applied = self._has_last
        if self._has_last:
            if dt != self._dt_key:  # Δt is constant in a steady loop: computed once
                self._dt_key = dt
                step_dt = min(dt if np.isfinite(dt) and dt > 0 else 0.0, self.max_step_dt)
                if step_dt > 0:
                    np.multiply(self.max_torque_rate, step_dt, out=self._step)
                else:
                    np.copyto(self._step, np.where(np.isinf(self.max_torque_rate), np.inf, 0.0))
            np.subtract(self._last, self._step, out=self._lo)
            np.add(self._last, self._step, out=self._hi)
            np.clip(out, self._lo, self._hi, out=out)
            np.copyto(self._post, out)
        np.copyto(self._last, out)
        self._has_last = self._applied = True
        return out


def fast_check_finite(field: str, values: np.ndarray, joint_names: Sequence[str]) -> None:
    """safety.check_finite: one dot product decides the common case (all finite)."""
    if math.isfinite(values @ values):
        return
    bad = ~np.isfinite(values)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise StateError(f"{field} of joint {joint_names[i]!r} is not finite ({values[i]})")
