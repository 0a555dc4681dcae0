"""The recorder only records; the commander sends goals, hold and parameter changes and
judges a goal taken by the recorder's status (fake client, no ROS graph)."""

from __future__ import annotations

from collections.abc import Callable
from types import SimpleNamespace
from typing import Any, cast

import pytest
from trajectory_msgs.msg import JointTrajectory

from jointctl_ros.harness.commander import Commander
from jointctl_ros.harness.recorder import TopicRecorder
from jointctl_ros.ros.background_node import BackgroundNode

COMMANDING = ("send", "hold", "set_parameters", "trajectory_pub", "wait_for_subscriber")


class FakeClient:
    """Answers waits at once (or fails them) and services with canned replies."""

    timeout_error = AssertionError

    def __init__(self) -> None:
        self.published: list[tuple[str, Any]] = []
        self.calls: list[tuple[str, Any]] = []
        self.reply: Any = SimpleNamespace(success=True, message="", results=[])
        self.on_publish: Callable[[], None] = lambda: None
        self.node = SimpleNamespace(create_publisher=self._publisher)

    def _publisher(self, _type: Any, topic: str, _depth: int) -> Any:
        def publish(msg: Any) -> None:
            self.published.append((topic, msg))
            self.on_publish()

        return SimpleNamespace(publish=publish, get_subscription_count=lambda: 1)

    def wait_for(self, predicate: Callable[[], Any], _timeout: float, what: str = "") -> Any:
        value = predicate()
        if not value:
            raise self.timeout_error(f"timed out waiting for {what}")
        return value

    def call(self, _type: Any, name: str, request: Any, timeout: float = 10.0) -> Any:
        self.calls.append((name, request))
        return self.reply


def commander() -> tuple[FakeClient, TopicRecorder, Commander]:
    client = FakeClient()
    rec = TopicRecorder(cast(BackgroundNode, client), ("a", "b"), ns="/arm")
    return client, rec, Commander(rec)


def test_the_recorder_has_no_commanding_left() -> None:
    assert [n for n in COMMANDING if hasattr(TopicRecorder, n)] == []
    assert all(hasattr(Commander, n) for n in COMMANDING)


def test_a_goal_is_sent_to_the_controller_and_waited_for_until_its_status_takes_it() -> None:
    client, rec, cmd = commander()
    rec.statuses.append((0.0, {"accepted_trajectories": 2}))
    client.on_publish = lambda: rec.statuses.append(
        (1.0, {"accepted_trajectories": 3, "goal_start": 4.25})
    )
    assert cmd.send(JointTrajectory()) == 4.25
    assert [topic for topic, _ in client.published] == [
        "/arm/joint_space_controller/joint_trajectory"
    ]


def test_a_goal_the_status_never_takes_fails_with_the_clients_error() -> None:
    _client, rec, cmd = commander()
    rec.statuses.append((0.0, {"accepted_trajectories": 2}))
    with pytest.raises(AssertionError, match="accept the goal"):
        cmd.send(JointTrajectory())
    assert cmd.send(JointTrajectory(), accepted=False) == rec.sim_time


def test_a_refused_hold_names_the_controllers_reason() -> None:
    client, _rec, cmd = commander()
    client.reply = SimpleNamespace(success=False, message="not running")
    with pytest.raises(AssertionError, match="hold failed: not running"):
        cmd.hold()
    assert client.calls[-1][0] == "/arm/joint_space_controller/hold"


def test_parameters_go_to_the_controllers_set_parameters_service() -> None:
    client, _rec, cmd = commander()
    client.reply = SimpleNamespace(results=["ok"])
    assert cmd.set_parameters({"law": "impedance"}) == ["ok"]
    name, request = client.calls[-1]
    assert name == "/arm/joint_space_controller/set_parameters"
    assert [p.name for p in request.parameters] == ["law"]
