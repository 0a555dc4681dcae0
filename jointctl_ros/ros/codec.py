"""CDR bytes of the hot-path message types, without building rclpy message objects.

ROS 2 serializes with XCDR1, little endian: a 4-byte encapsulation header
(``00 01 00 00``), then the fields in order, each aligned to its own size counted from
the end of that header. A string is a uint32 length (with the NUL), the UTF-8 bytes and
a NUL; a sequence is a uint32 count and its elements. The types here are
sensor_msgs/JointState, std_msgs/Float64MultiArray (with the answer tag in its layout
label), rosgraph_msgs/Clock and std_msgs/Float64.

Encoders give exactly the bytes ``rclpy.serialization.serialize_message`` gives;
decoders read what any writer sends and refuse malformed bytes with a
:class:`~jointctl_ros.core.exceptions.StateError` naming the problem, never another
exception. No rclpy import: the codec is tested and used without a ROS context.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from jointctl_ros.core.exceptions import StateError
from jointctl_ros.core.nanoseconds import seconds_from

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian, no options
_LE_ENCAPSULATIONS = (b"\x00\x01", b"\x00\x03")  # CDR_LE, PL_CDR_LE (same body layout)
_ORIGIN = 4  # alignment counts from the end of the encapsulation header
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_F64 = struct.Struct("<d")
_DIM_TAIL = struct.Struct("<II")
_ZEROS = bytes(8)
_add = np.add.reduce


def _pad(offset: int, alignment: int) -> int:
    """Padding bytes that bring absolute ``offset`` to ``alignment`` past the header."""
    return -(offset - _ORIGIN) % alignment


def _text(value: str) -> bytes:
    """A CDR string: uint32 length with the NUL, UTF-8 bytes, NUL (caller aligns to 4)."""
    data = value.encode("utf-8") + b"\x00"
    return _U32.pack(len(data)) + data


# ---------------------------------------------------------------------- reading
class _Reader:
    """Bounds-checked sequential reads over one message; every failure is a StateError."""

    __slots__ = ("offset", "raw", "what")

    def __init__(self, raw: bytes, what: str, offset: int = _ORIGIN) -> None:
        self.raw = raw
        self.offset = offset
        self.what = what

    def fail(self, problem: str) -> StateError:
        return StateError(f"{self.what}: malformed CDR ({problem})")

    def _need(self, size: int, field: str) -> int:
        start = self.offset
        if start + size > len(self.raw):
            raise self.fail(f"{field} runs past the end of the {len(self.raw)} bytes")
        self.offset = start + size
        return start

    def align(self, alignment: int) -> None:
        self.offset += _pad(self.offset, alignment)

    def u32(self, field: str) -> int:
        self.align(4)
        return int(_U32.unpack_from(self.raw, self._need(4, field))[0])

    def stamp(self, field: str) -> tuple[int, int]:
        self.align(4)
        sec, nanosec = _STAMP.unpack_from(self.raw, self._need(8, field))
        return int(sec), int(nanosec)

    def f64(self, field: str) -> float:
        self.align(8)
        return float(_F64.unpack_from(self.raw, self._need(8, field))[0])

    def string(self, field: str) -> str:
        length = self.u32(f"{field} length")
        start = self._need(length, field)
        if length == 0:
            return ""  # some writers send an empty string without its NUL
        if self.raw[start + length - 1] != 0:
            raise self.fail(f"{field} is not NUL-terminated")
        try:
            return self.raw[start : start + length - 1].decode("utf-8")
        except UnicodeDecodeError as exc:
            raise self.fail(f"{field} is not UTF-8: {exc.reason}") from None

    def doubles(self, field: str, expected: int | None = None) -> np.ndarray:
        """A float64 sequence as a read-only view of the bytes (no copy)."""
        count = self.u32(f"{field} count")
        if expected is not None and count != expected:
            raise StateError(f"{self.what}: {field} has {count} values for {expected} names")
        if count == 0:
            return np.zeros(0)
        self.align(8)
        if count > (len(self.raw) - self.offset) // 8:
            raise self.fail(f"{field} claims {count} values, more than the bytes hold")
        start = self._need(8 * count, field)
        return np.frombuffer(self.raw, "<f8", count, start)


def _open(raw: bytes, what: str) -> _Reader:
    if not isinstance(raw, (bytes, bytearray, memoryview)):
        raise StateError(f"{what}: expected serialized bytes, got {type(raw).__name__}")
    raw = bytes(raw) if not isinstance(raw, bytes) else raw
    if len(raw) < _ORIGIN or raw[:2] not in _LE_ENCAPSULATIONS:
        head = raw[:4].hex() or "nothing"
        raise StateError(f"{what}: not little-endian CDR (header {head})")
    return _Reader(raw, what)


# ---------------------------------------------------------------------- JointState
class JointStateFields(NamedTuple):
    """A decoded sensor_msgs/JointState (arrays are read-only views of the bytes)."""

    sec: int
    nanosec: int
    frame_id: str
    name: list[str]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


def decode_joint_state(raw: bytes) -> JointStateFields:
    """Every field of a sensor_msgs/JointState in CDR. Raises StateError if malformed."""
    r = _open(raw, "joint_states")
    sec, nanosec = r.stamp("header.stamp")
    frame_id = r.string("header.frame_id")
    count = r.u32("name count")
    if count > len(r.raw) // 4:
        raise r.fail(f"name claims {count} strings, more than the bytes hold")
    names = [r.string(f"name[{i}]") for i in range(count)]
    position = r.doubles("position")
    velocity = r.doubles("velocity")
    effort = r.doubles("effort")
    return JointStateFields(sec, nanosec, frame_id, names, position, velocity, effort)


def encode_joint_state(
    sec: int,
    nanosec: int,
    name: Sequence[str],
    position: Sequence[float] | np.ndarray,
    velocity: Sequence[float] | np.ndarray = (),
    effort: Sequence[float] | np.ndarray = (),
    frame_id: str = "",
) -> bytes:
    """sensor_msgs/JointState CDR bytes (any field lengths; see :class:`JointStateEncoder`)."""
    out = bytearray(ENCAPSULATION)
    out += _STAMP.pack(sec, nanosec)
    out += _text(frame_id)
    out += b"\x00" * _pad(len(out), 4) + _U32.pack(len(name))
    for item in name:
        out += b"\x00" * _pad(len(out), 4) + _text(item)
    for values in (position, velocity, effort):
        _append_doubles(out, values)
    return bytes(out)


def _append_doubles(out: bytearray, values: Sequence[float] | np.ndarray) -> None:
    data = np.ascontiguousarray(values, dtype="<f8")
    out += b"\x00" * _pad(len(out), 4) + _U32.pack(data.shape[0])
    if data.shape[0]:
        out += b"\x00" * _pad(len(out), 8) + data.tobytes()


class JointStateEncoder:
    """JointState bytes for fixed joint names: the bytes between the fields are built once.

    Args:
        joint_names: the joints of every message, in order.
        frame_id: header.frame_id.
    """

    def __init__(self, joint_names: Sequence[str], frame_id: str = "") -> None:
        self.n = len(joint_names)
        block = bytearray(ENCAPSULATION + bytes(8))  # the stamp goes in the 8 zero bytes
        block += _text(frame_id)
        block += b"\x00" * _pad(len(block), 4) + _U32.pack(self.n)
        for item in joint_names:
            block += b"\x00" * _pad(len(block), 4) + _text(item)
        self._names = bytes(block[12:])
        # With n fixed, every later offset is fixed too: one separator before each array.
        self._seps: list[bytes] = []
        offset = len(block)
        for _ in range(3):
            sep = b"\x00" * _pad(offset, 4) + _U32.pack(self.n)
            offset += len(sep)
            if self.n:
                pad = _pad(offset, 8)
                sep += b"\x00" * pad
                offset += pad + 8 * self.n
            self._seps.append(sep)

    def encode(
        self, sec: int, nanosec: int, q: np.ndarray, dq: np.ndarray, tau: np.ndarray
    ) -> bytes:
        """The message with stamp (sec, nanosec), position q, velocity dq, effort tau."""
        s0, s1, s2 = self._seps
        return b"".join(
            (
                ENCAPSULATION,
                _STAMP.pack(sec, nanosec),
                self._names,
                s0,
                q.tobytes(),
                s1,
                dq.tobytes(),
                s2,
                tau.tobytes(),
            )
        )


def joint_index(joint_names: Sequence[str], names: Sequence[str]) -> list[int]:
    """Where each of ``joint_names`` is in a message's ``names``.

    Raises:
        StateError: a controlled joint is missing, or a name appears twice.
    """
    lookup = {name: i for i, name in enumerate(names)}
    missing = [name for name in joint_names if name not in lookup]
    if missing:
        raise StateError(
            f"joint_states: controlled joint(s) {', '.join(map(repr, missing))} missing "
            f"(message names: {', '.join(names) or 'none'})"
        )
    if len(lookup) != len(names):
        raise StateError("joint_states: a joint name appears twice")
    return [lookup[name] for name in joint_names]


def check_finite_state(joint_names: Sequence[str], q: np.ndarray, dq: np.ndarray) -> None:
    """Raise a StateError naming the first NaN/Inf of q, then of q̇ (in joint order)."""
    for field, values in (("position", q), ("velocity", dq)):
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            i = int(bad[0])
            raise StateError(
                f"joint_states: {field} of joint {joint_names[i]!r} is not finite ({values[i]})"
            )


class JointStateDecoder:
    """JointState bytes -> stamp, q [rad], q̇ [rad/s] in the controller's joint order.

    The same checks as jointctl_ros.ros.messages.JointStateReader (missing or repeated
    names, field lengths, NaN/Inf), plus malformed bytes. The joint-name block is kept
    as bytes: the index is rebuilt only when a message's names differ from the last.

    Args:
        joint_names: the controlled joints, in the controller's order.
    """

    def __init__(self, joint_names: Sequence[str]) -> None:
        self.joint_names = tuple(joint_names)
        self.n = len(self.joint_names)
        self._block = b""  # the name sequence (count and strings) the index was built for
        self._count = 0
        self._index = np.zeros(self.n, dtype=np.intp)
        self.q = np.zeros(self.n)
        self.dq = np.zeros(self.n)
        self.sec = 0
        self.nanosec = 0

    def decode(self, raw: bytes) -> tuple[np.ndarray, np.ndarray]:
        """Fill and return (q, q̇), shape (n,) each (reused buffers); stamp in sec/nanosec.

        Raises:
            StateError: malformed bytes, a controlled joint missing, a name twice, a field
                of the wrong length or a value NaN/Inf; the message says which.
        """
        fast = self._fast(raw)
        if fast is not None:
            return fast
        r = _open(raw, "joint_states")
        self.sec, self.nanosec = r.stamp("header.stamp")
        r.string("header.frame_id")
        r.align(4)
        start = r.offset
        block = self._block
        if block and raw.startswith(block, start):
            r.offset = start + len(block)
        else:
            self._rebuild(r)
        count = self._count
        position = r.doubles("position", count)
        velocity = r.doubles("velocity", count)
        if count:
            effort = r.u32("effort count")  # not used; only its bounds are checked
            if effort:
                r.align(8)
                if effort > (len(raw) - r.offset) // 8:
                    raise r.fail(f"effort claims {effort} values, more than the bytes hold")
        if velocity.shape[0] == 0 and count:
            raise StateError(
                f"joint_states: velocity has 0 values for {count} names "
                "(the controller needs velocities)"
            )
        np.take(position, self._index, out=self.q)
        np.take(velocity, self._index, out=self.dq)
        if not math.isfinite(_add(self.q) + _add(self.dq)):
            check_finite_state(self.joint_names, self.q, self.dq)
        return self.q, self.dq

    def _fast(self, raw: bytes) -> tuple[np.ndarray, np.ndarray] | None:
        """The steady case in a few calls: known names, lengths right, all finite.

        None for anything else (or any doubt); :meth:`decode`'s checked path then gives
        the answer or the precise error.
        """
        block = self._block
        count = self._count
        if not (block and count) or raw[:2] not in _LE_ENCAPSULATIONS:
            return None
        try:
            sec, nanosec = _STAMP.unpack_from(raw, 4)
            start = 16 + _U32.unpack_from(raw, 12)[0]
            start += _pad(start, 4)
            if not raw.startswith(block, start):
                return None
            offset = start + len(block)
            fields = []
            for _ in range(2):  # position, velocity: count, then the doubles
                offset += _pad(offset, 4)
                if _U32.unpack_from(raw, offset)[0] != count:
                    return None
                offset += 4
                offset += _pad(offset, 8)
                fields.append(np.frombuffer(raw, "<f8", count, offset))
                offset += 8 * count
            position, velocity = fields
            offset += _pad(offset, 4)
            effort = _U32.unpack_from(raw, offset)[0]
            if effort and effort > (len(raw) - offset - 4) // 8:
                return None
        except (struct.error, ValueError):
            return None
        q, dq = self.q, self.dq
        np.take(position, self._index, out=q)
        np.take(velocity, self._index, out=dq)
        if not math.isfinite(_add(q) + _add(dq)):
            return None
        self.sec, self.nanosec = sec, nanosec
        return q, dq

    @property
    def stamp(self) -> float:
        """The last decoded header.stamp [s]."""
        return seconds_from(self.sec, self.nanosec)

    def _rebuild(self, r: _Reader) -> None:
        self._block = b""  # until the new names pass every check
        start = r.offset
        count = r.u32("name count")
        if count > len(r.raw) // 4:
            raise r.fail(f"name claims {count} strings, more than the bytes hold")
        names = [r.string(f"name[{i}]") for i in range(count)]
        self._index[:] = joint_index(self.joint_names, names)
        self._count = count
        self._block = r.raw[start : r.offset]


# ---------------------------------------------------------------------- Float64MultiArray
class Dimension(NamedTuple):
    """std_msgs/MultiArrayDimension."""

    label: str
    size: int
    stride: int


class Float64ArrayFields(NamedTuple):
    """A decoded std_msgs/Float64MultiArray (data is a read-only view of the bytes)."""

    dim: list[Dimension]
    data_offset: int
    data: np.ndarray


def decode_float64_array(
    raw: bytes, what: str = "effort_controller/commands"
) -> Float64ArrayFields:
    """Every field of a std_msgs/Float64MultiArray in CDR. Raises StateError if malformed."""
    r = _open(raw, what)
    count = r.u32("layout.dim count")
    if count > len(r.raw) // 12:
        raise r.fail(f"layout.dim claims {count} dimensions, more than the bytes hold")
    dims = []
    for i in range(count):
        label = r.string(f"layout.dim[{i}].label")
        dims.append(Dimension(label, r.u32(f"layout.dim[{i}].size"), r.u32(f"dim[{i}].stride")))
    data_offset = r.u32("layout.data_offset")
    return Float64ArrayFields(dims, data_offset, r.doubles("data"))


def encode_float64_array(
    data: Sequence[float] | np.ndarray, dim: Sequence[Dimension] = (), data_offset: int = 0
) -> bytes:
    """std_msgs/Float64MultiArray CDR bytes (see :class:`CommandEncoder` for the hot path)."""
    out = bytearray(ENCAPSULATION)
    out += _U32.pack(len(dim))
    for d in dim:
        out += b"\x00" * _pad(len(out), 4) + _text(d.label)
        out += b"\x00" * _pad(len(out), 4) + _DIM_TAIL.pack(d.size, d.stride)
    out += b"\x00" * _pad(len(out), 4) + _U32.pack(data_offset)
    _append_doubles(out, data)
    return bytes(out)


class CommandEncoder:
    """The command as Float64MultiArray bytes: one dimension (label, size n, stride n),
    data_offset 0, n doubles; what the node built as a typed message before.

    The bytes before the data depend only on the label's length and text: they are
    rebuilt per label, which changes every cycle (the answer tag), but cheaply.
    """

    def __init__(self, n: int) -> None:
        self.n = n
        self._tail = _DIM_TAIL.pack(n, n) + _U32.pack(0) + _U32.pack(n)

    def encode(self, tau: np.ndarray, label: str) -> bytes:
        text = label.encode("utf-8") + b"\x00"
        head = ENCAPSULATION + b"\x01\x00\x00\x00" + _U32.pack(len(text)) + text
        pad4 = _pad(len(head), 4)
        offset = len(head) + pad4 + len(self._tail)
        pad8 = _pad(offset, 8) if self.n else 0
        return b"".join(
            (head, _ZEROS[:pad4], self._tail, _ZEROS[:pad8], tau.tobytes() if self.n else b"")
        )


class CommandDecoder:
    """Command bytes -> (data, the first dimension's label or ""), checked for the bridge.

    Args:
        n: the number of joints a command must carry.
        joints: their names, for the error text.
    """

    def __init__(self, n: int, joints: Sequence[str] = ()) -> None:
        self.n = n
        self.joints = tuple(joints)
        self.data = np.zeros(n)

    def decode(self, raw: bytes) -> tuple[np.ndarray, str]:
        """Raises StateError for malformed bytes, a wrong length or a NaN/Inf value."""
        r = _open(raw, "effort_controller/commands")
        count = r.u32("layout.dim count")
        label = ""
        for i in range(count):
            text = r.string(f"layout.dim[{i}].label")
            if i == 0:
                label = text
            r.u32(f"layout.dim[{i}].size")
            r.u32(f"layout.dim[{i}].stride")
        r.u32("layout.data_offset")
        data = r.doubles("data")
        if data.shape[0] != self.n:
            names = f" (one per joint: {', '.join(self.joints)})" if self.joints else ""
            raise StateError(
                f"effort_controller/commands: {data.shape[0]} values, expected {self.n}{names}"
            )
        finite = np.isfinite(data)
        if not finite.all():
            i = int(np.flatnonzero(~finite)[0])
            joint = self.joints[i] if i < len(self.joints) else f"#{i}"
            raise StateError(
                f"effort_controller/commands: non-finite value {data[i]} for joint {joint}"
            )
        self.data[:] = data
        return self.data, label


# ---------------------------------------------------------------------- Clock, Float64
def encode_clock(sec: int, nanosec: int) -> bytes:
    """rosgraph_msgs/Clock CDR bytes."""
    return ENCAPSULATION + _STAMP.pack(sec, nanosec)


def decode_clock(raw: bytes) -> tuple[int, int]:
    """(sec, nanosec) of a rosgraph_msgs/Clock. Raises StateError if malformed."""
    return _open(raw, "/clock").stamp("clock")


def encode_float64(value: float) -> bytes:
    """std_msgs/Float64 CDR bytes."""
    return ENCAPSULATION + _F64.pack(value)


def decode_float64(raw: bytes) -> float:
    """The value of a std_msgs/Float64. Raises StateError if malformed."""
    return _open(raw, "Float64").f64("data")
