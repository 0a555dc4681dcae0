"""The lean per-step path: one subscription in one rcl wait set, served by its own thread."""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections.abc import Callable
from typing import Any, Generic, NamedTuple, TypeVar

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from rclpy.type_support import check_is_valid_msg_type

from jointctl_ros.core.nanoseconds import NS_PER_S

T = TypeVar("T")


class MessageInfo(NamedTuple):
    """What the middleware says of one taken message.

    ``source_ns`` is when its writer sent it (the writer's system clock [ns]): two writers
    of one process share that clock, so it orders their messages as they were published,
    whatever order two readers take them in. ``sequence`` is the message's number in its
    writer's stream (consecutive unless the reader lost some); None if the middleware
    gives none.
    """

    source_ns: int
    sequence: int | None


#: rmw's RMW_MESSAGE_INFO_SEQUENCE_NUMBER_UNSUPPORTED: the middleware numbers nothing
_SEQUENCE_UNSUPPORTED = 2**64 - 1


def message_info(info: dict[str, Any]) -> MessageInfo:
    """The :class:`MessageInfo` of rclpy's message-info dict."""
    sequence = info.get("publication_sequence_number")
    if sequence == _SEQUENCE_UNSUPPORTED:
        sequence = None
    return MessageInfo(int(info.get("source_timestamp") or 0), sequence)


def raw_publisher(
    node: Node, msg_type: Any, topic: str, qos: QoSProfile | int
) -> Callable[[bytes], None]:
    """A publisher made on ``node``; returns its bare ``publish_raw(bytes)``.

    The publisher stays a normal entity of the node (listed, remappable); only the
    per-message checks of ``Publisher.publish`` are skipped.
    """
    return node.create_publisher(msg_type, topic, qos).handle.publish_raw


def _no_yield() -> None:
    """Where the platform has no sched_yield: the next wait gives the CPU up instead."""


#: Give this CPU to a thread that is ready to run, and continue after it (``sched_yield``).
#: For a loop that has just published its answer and has work left before its next wait:
#: the reader the publish woke (in lockstep, the driver's middleware thread) may have been
#: queued on this CPU, and the scheduler would let it wait until this thread blocks or its
#: time slice ends. Under SCHED_FIFO it yields only to threads of the same priority.
yield_cpu: Callable[[], None] = getattr(os, "sched_yield", _no_yield)


def _deserializer(msg_type: Any) -> Callable[[bytes], Any]:
    """The readers' default decoding: rclpy's deserialization into ``msg_type``."""
    return lambda raw: deserialize_message(raw, msg_type)


class WaitLoop:
    """One raw subscription of ``node`` and a stop guard, waited on by one thread.

    rclpy's executor rebuilds a wait set over every entity of the node, and converts every
    message to and from Python objects, on each message; that, not the control law, set the
    loop rate (docs/performance.md). A :class:`WaitLoop` holds exactly one raw subscription
    and one guard condition (to stop it); the thread that owns it blocks in ``rcl_wait``
    with the GIL released, takes the serialized bytes and hands them to the caller, who
    decodes them with :mod:`jointctl_ros.ros.codec` and publishes bytes with
    :func:`raw_publisher`. The subscription is made below the node's Python layer, so the
    node's executor never sees it; services, parameters and timers stay on the executor.

    :class:`TopicReader` is the same loop for tools that must see every sample of a topic at
    full rate (demo monitor, bench probe, recorders): it appends the received messages in
    its own thread.

    Args:
        node: the node the subscription belongs to (name resolution, remapping).
        msg_type: the message class of the topic.
        topic: topic name, relative names resolved like ``create_subscription``'s.
        qos: the subscription's QoS.

    Only the thread that calls :meth:`wait` may call :meth:`take` / :meth:`take_newest`;
    :meth:`stop` may be called from any thread.
    """

    def __init__(self, node: Node, msg_type: Any, topic: str, qos: QoSProfile) -> None:
        check_is_valid_msg_type(msg_type)  # loads the type support the rcl layer needs
        self._msg_type = msg_type
        self._context = node.context
        context = node.context.handle
        with node.handle:
            self._sub = _rclpy.Subscription(node.handle, msg_type, topic, qos.get_c_qos_profile())
        self._guard = _rclpy.GuardCondition(context)
        self._wait_set = _rclpy.WaitSet(1, 1, 0, 0, 0, 0, context)
        self.topic_name: str = self._sub.get_topic_name()
        self.stopped = False

    def wait(self, timeout: float | None) -> bool:
        """Block (GIL released) until a message is waiting, ``timeout`` [s] or :meth:`stop`.

        Returns True if the subscription has data; False on a timeout or once stopped.
        """
        if self.stopped:
            return False
        if not self._context.ok():
            self.stopped = True  # shut down (a signal): nothing more will arrive
            return False
        ws = self._wait_set
        ws.clear_entities()
        ws.add_subscription(self._sub)
        ws.add_guard_condition(self._guard)
        ws.wait(-1 if timeout is None else max(0, int(timeout * NS_PER_S)))
        if self.stopped:
            return False
        return bool(ws.get_ready_entities("subscription"))

    def take(self) -> bytes | None:
        """The oldest waiting message's bytes, or None if none is waiting."""
        taken = self._sub.take_message(self._msg_type, True)
        return None if taken is None else taken[0]

    def take_with_info(self) -> tuple[bytes, MessageInfo] | None:
        """The oldest waiting message's bytes and :class:`MessageInfo`, or None."""
        taken = self._sub.take_message(self._msg_type, True)
        return None if taken is None else (taken[0], message_info(taken[1]))

    def take_newest(self) -> tuple[bytes | None, int]:
        """Take everything waiting; return the newest message and how many were skipped."""
        take = self._sub.take_message
        newest = None
        skipped = -1
        while (taken := take(self._msg_type, True)) is not None:
            newest = taken[0]
            skipped += 1
        return newest, max(skipped, 0)

    def publisher_count(self) -> int:
        """How many publishers the subscription is matched with."""
        return int(self._sub.get_publisher_count())

    def wake(self) -> None:
        """Make the current (or next) :meth:`wait` return early, without stopping."""
        self._guard.trigger_guard_condition()

    def stop(self) -> None:
        """Make :meth:`wait` return False now and from now on."""
        self.stopped = True
        # The context may be shut down already (a signal): then the wait ends by itself
        # (stopped is checked after every wait, at the latest after its timeout).
        with contextlib.suppress(Exception):
            self._guard.trigger_guard_condition()

    def destroy(self) -> None:
        """Free the rcl entities; the waiting thread must have left :meth:`wait`."""
        self.stopped = True
        for entity in (self._sub, self._guard, self._wait_set):
            with contextlib.suppress(Exception):
                entity.destroy_when_not_in_use()


class LoopThread:
    """Runs ``step(loop)`` in a thread until ``loop`` is stopped; stops and joins on close.

    ``on_start`` runs first in the thread (thread settings such as its priority).

    ``step`` returns normally for each turn; an exception in it is passed to ``on_error``
    and the loop goes on (a loop that dies silently would look like a stalled arm).
    """

    def __init__(
        self,
        loop: WaitLoop,
        step: Callable[[WaitLoop], None],
        on_error: Callable[[BaseException], None],
        name: str,
        on_start: Callable[[], None] | None = None,
    ) -> None:
        self.loop = loop
        self._on_start = on_start
        self._step = step
        self._on_error = on_error
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        loop, step = self.loop, self._step
        if self._on_start is not None:
            self._on_start()
        while not loop.stopped:
            try:
                step(loop)
            except Exception as exc:
                if loop.stopped:
                    return
                self._on_error(exc)

    @property
    def ident(self) -> int | None:
        return self._thread.native_id

    def close(self, timeout: float = 5.0) -> None:
        """Stop the loop and join its thread; the thread must not outlive the node (a
        daemon thread still inside rcl at interpreter exit aborts the process)."""
        self.loop.stop()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)
        if not self._thread.is_alive():
            self.loop.destroy()


class TopicReader(Generic[T]):
    """Every message of one topic, received in a thread of its own at full rate.

    Args:
        node: a node of the tool (its context must stay up while reading).
        msg_type: the topic's message class.
        topic: the topic name.
        qos: the reader's QoS (deep enough for bursts; see jointctl_ros.ros.qos.deep).
        decode: bytes -> sample; default: rclpy's deserialization into ``msg_type``.
        keep: if given, only the last ``keep`` samples are held (a monitor); else all.
        decode_info: instead of ``decode``, (bytes, :class:`MessageInfo`) -> sample, for a
            reader that needs when and in which order the writer sent each message.

    ``samples`` is a list of ``(receive time [s, monotonic], sample)`` appended by the
    thread; read it (or :meth:`latest`, :meth:`count`, :meth:`wait_for`) from any thread.
    """

    def __init__(
        self,
        node: Node,
        msg_type: Any,
        topic: str,
        qos: QoSProfile,
        decode: Callable[[bytes], T] | None = None,
        keep: int | None = None,
        decode_info: Callable[[bytes, MessageInfo], T] | None = None,
    ) -> None:
        self._decode: Callable[[bytes], T] = decode or _deserializer(msg_type)
        self._decode_info = decode_info
        self._keep = keep
        self.samples: list[tuple[float, T]] = []
        self.received = 0
        self.errors = 0
        self.last_error = ""
        self._cond = threading.Condition()
        self._loop = WaitLoop(node, msg_type, topic, qos)
        self._thread = LoopThread(self._loop, self._turn, self._failed, f"reader:{topic}")
        self._thread.start()

    @property
    def topic_name(self) -> str:
        return self._loop.topic_name

    def _turn(self, loop: WaitLoop) -> None:
        if not loop.wait(0.5):
            return
        got = []
        if self._decode_info is None:
            while (raw := loop.take()) is not None:
                got.append((time.monotonic(), self._decode(raw)))
        else:
            while (taken := loop.take_with_info()) is not None:
                got.append((time.monotonic(), self._decode_info(*taken)))
        if not got:
            return
        with self._cond:
            self.samples.extend(got)
            self.received += len(got)
            if self._keep is not None and len(self.samples) > self._keep:
                del self.samples[: len(self.samples) - self._keep]
            self._cond.notify_all()

    def _failed(self, exc: BaseException) -> None:
        self.errors += 1
        self.last_error = f"{type(exc).__name__}: {exc}"

    def count(self) -> int:
        """Messages received so far (also those no longer held with ``keep``)."""
        return self.received

    def latest(self) -> T | None:
        with self._cond:
            return self.samples[-1][1] if self.samples else None

    def wait_for(self, count: int, timeout: float) -> bool:
        """Wait until ``count`` messages were received in all; False on timeout."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self.received < count:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
            return True

    def publisher_count(self) -> int:
        return self._loop.publisher_count()

    def close(self) -> None:
        """Stop the thread and free the subscription (before the node is destroyed)."""
        self._thread.close()


def callback_reader(
    node: Node,
    msg_type: Any,
    topic: str,
    qos: QoSProfile,
    callback: Callable[[Any], None],
    on_error: Callable[[str, BaseException], None],
    decode: Callable[[bytes], Any] | None = None,
) -> TopicReader[None]:
    """A :class:`TopicReader` that hands each message to ``callback`` in its own thread
    and keeps none: a subscription callback without the executor's wake-up per message.
    The message is ``decode(bytes)`` (default: rclpy's deserialization into
    ``msg_type``). An exception in ``decode`` or ``callback`` goes to
    ``on_error(topic, exc)`` and the next message is read as usual."""
    read = decode or _deserializer(msg_type)

    def deliver(raw: bytes) -> None:
        try:
            callback(read(raw))
        except Exception as exc:
            on_error(topic, exc)

    return TopicReader(node, msg_type, topic, qos, deliver, keep=0)
