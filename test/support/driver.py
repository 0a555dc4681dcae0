"""The test plays the robot driver: :class:`FakeDriver` publishes the joint states a
test scripts (chosen stamps, names, values) and waits for the controller's answers."""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np
from sensor_msgs.msg import JointState

from jointctl_ros.ros.processes import NodeProcess
from jointctl_ros.ros.stamps import to_time
from test.support.client import RosClient
from test.support.commands import controller_cmd
from test.support.names import HOME, JOINTS
from test.support.processes import managed
from test.support.recorder import RECORD_QOS, TopicRecorder, record_topics


class FakeDriver:
    """Publishes joint states with chosen stamps; reads the answers from ``recorder``
    (which must listen to the commands, in the same namespace).

    Args:
        order: the joints in the order the driver publishes them (a permutation of JOINTS:
            a controller that maps by index would fail on another one).
        extra: joints the controller does not know, published after ``order``, with their
            positions [rad].
    """

    def __init__(
        self,
        client: RosClient,
        recorder: TopicRecorder,
        order: Sequence[str] = JOINTS,
        extra: Mapping[str, float] | None = None,
    ) -> None:
        self.client = client
        self.recorder = recorder
        self.order = tuple(order)
        self.extra = dict(extra or {})
        self._columns = [JOINTS.index(name) for name in self.order]
        self.pub = client.node.create_publisher(JointState, recorder.states_topic, RECORD_QOS)
        self.t = 1.0  # [s] stamp of the next good state
        self.dt = 0.001

    def message(
        self,
        names: Sequence[str] | None = None,
        position: Iterable[float] = HOME,
        velocity: Iterable[float] | None = None,
        effort: Iterable[float] = (),
        stamp: float | None = None,
    ) -> JointState:
        """One state stamped ``stamp`` (default: the next good stamp).

        Without ``names``: the driver's own order and extra joints, ``position`` and
        ``velocity`` given in JOINTS order. With ``names``: the arrays as they are.
        """
        msg = JointState()
        msg.header.stamp = to_time(self.t if stamp is None else stamp)
        q = [float(x) for x in position]
        dq = [0.0] * len(q) if velocity is None else [float(x) for x in velocity]
        if names is None:
            msg.name = [*self.order, *self.extra]
            msg.position = [*(q[i] for i in self._columns), *self.extra.values()]
            msg.velocity = [*(dq[i] for i in self._columns), *([0.0] * len(self.extra))]
        else:
            msg.name, msg.position, msg.velocity = list(names), q, dq
        msg.effort = [float(x) for x in effort]
        return msg

    def publish(self, msg: JointState) -> None:
        self.pub.publish(msg)

    def connect(self, timeout: float = 20.0) -> None:
        """Wait until the controller listens to us and we listen to its commands."""
        node, commands = self.client.node, self.recorder.commands_topic
        self.client.wait_for(
            lambda: self.pub.get_subscription_count() > 0 and node.count_publishers(commands) > 0,
            timeout,
            "the controller to match joint_states and commands",
        )

    def step(
        self,
        q: Iterable[float] = HOME,
        dq: Iterable[float] | None = None,
        timeout: float = 5.0,
        stamp: float | None = None,
    ) -> np.ndarray:
        """Publish one good state (next stamp unless ``stamp``) and return the command it
        produced."""
        before = len(self.recorder.commands)
        self.publish(self.message(position=q, velocity=dq, stamp=stamp))
        self.t += self.dt
        self.recorder.wait_commands(before + 1, timeout)
        return self.recorder.commands[before][1]

    def drain(self, timeout: float = 20.0) -> None:
        """Wait until the answer to the last state published here has arrived.

        ``prime`` may publish a second state while the answer to the first is still on its
        way; that answer must not be counted later as one for another state. The
        controller answers every state it gets, one writer delivers in order, and each
        command names the state it answers: once the last state's answer is here, so is
        every earlier one that will ever come. (The controller's own command count would
        include answers sent before our reader was matched.)
        """
        last = self.t - self.dt

        def arrived() -> bool:
            answered = self.recorder.answered
            return bool(answered) and abs(answered[-1] - last) < 1e-7

        self.client.wait_for(arrived, timeout, f"the answer to the state of t = {last:.3f} s")

    def prime(self, timeout: float = 20.0) -> None:
        """Publish good states until one is answered (early ones may precede matching)."""
        deadline = time.monotonic() + timeout
        while True:
            before = len(self.recorder.commands)
            self.publish(self.message())
            self.t += self.dt

            def answered(before: int = before) -> bool:
                return len(self.recorder.commands) > before

            try:
                self.client.wait_for(answered, 0.5)
                return
            except AssertionError:
                if time.monotonic() > deadline:
                    raise AssertionError(f"no command within {timeout} s of joint states") from None


@contextmanager
def driven_controller(
    domain: int, **params: Any
) -> Iterator[tuple[NodeProcess, TopicRecorder, FakeDriver]]:
    """The controller on the iiwa (``params`` override) with the test as its driver:
    matched both ways, its commands and status recorded."""
    with (
        managed(controller_cmd(**params), domain, "controller") as ctl,
        RosClient(domain) as client,
    ):
        rec = record_topics(client).listen_commands().listen_status()
        driver = FakeDriver(client, rec)
        driver.connect()
        yield ctl, rec, driver
