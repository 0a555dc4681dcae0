"""jointctl_ros.ros.wait_loop in one process: the lean loop and the lean reader."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import pytest
from rclpy.context import Context
from rclpy.node import Node
from std_msgs.msg import Float64

from jointctl_ros.ros.codec import decode_float64, encode_float64
from jointctl_ros.ros.qos import deep
from jointctl_ros.ros.wait_loop import TopicReader, WaitLoop, raw_publisher


@pytest.fixture
def node(context: Context) -> Iterator[Node]:
    n = Node("wait_loop_test", context=context)
    try:
        yield n
    finally:
        n.destroy_node()


def test_wait_releases_the_gil_and_stop_wakes_it(node: Node) -> None:
    loop = WaitLoop(node, Float64, "idle", deep(10))
    counted = [0]
    done = threading.Event()

    def count() -> None:
        while not done.is_set():
            counted[0] += 1

    counter = threading.Thread(target=count)
    counter.start()
    try:
        t0 = time.monotonic()
        assert loop.wait(0.3) is False  # nothing published: a timeout
        assert time.monotonic() - t0 >= 0.25
        assert counted[0] > 1000, "the other thread did not run while the loop waited"
        threading.Timer(0.2, loop.stop).start()
        t0 = time.monotonic()
        assert loop.wait(30.0) is False
        assert time.monotonic() - t0 < 20.0  # woken by stop, not by the timeout
        assert loop.stopped
    finally:
        done.set()
        counter.join()
        loop.destroy()


def test_reader_gets_every_message_and_take_newest_counts_skips(node: Node) -> None:
    publish = raw_publisher(node, Float64, "numbers", deep(100))
    reader = TopicReader(node, Float64, "numbers", deep(100), decode_float64)
    typed: TopicReader[Float64] = TopicReader(
        node, Float64, "numbers", deep(100)
    )  # rclpy deserialisation
    loop = WaitLoop(node, Float64, "numbers", deep(100))
    try:
        # Until discovery matched them, messages are lost: send a sentinel until both
        # readers got one (waiting on their events, with timeouts).
        deadline = time.monotonic() + 20.0
        while not (reader.wait_for(1, 0.05) and typed.wait_for(1, 0.05)):
            assert time.monotonic() < deadline, "the readers never matched the publisher"
            publish(encode_float64(-1.0))
        assert loop.wait(5.0)
        for r in (reader, typed):
            r.samples.clear()
        while loop.take() is not None:
            pass
        start = reader.count(), typed.count()
        for i in range(50):
            publish(encode_float64(float(i)))
        assert reader.wait_for(start[0] + 50, 20.0) and typed.wait_for(start[1] + 50, 20.0)
        got = [v for _, v in reader.samples if v >= 0]
        assert got == [float(i) for i in range(50)]
        assert [m.data for _, m in typed.samples if m.data >= 0] == got
        assert loop.wait(5.0)
        newest, skipped = loop.take_newest()
        assert newest is not None and skipped > 0
        assert reader.errors == 0
    finally:
        reader.close()
        typed.close()
        loop.destroy()
