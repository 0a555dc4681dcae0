"""The commander: goals, hold and parameter changes sent to the controller beside a recorder."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import SetParameters
from rclpy.publisher import Publisher
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from jointctl_ros.harness.recorder import TopicRecorder
from jointctl_ros.ros.parameter_msgs import set_parameters_request


class Commander:
    """Sends what a user asks the controller for, on the client of ``recorder``.

    A goal counts as taken when the controller's status says so: ``recorder`` must listen
    to ``~/status`` for :meth:`send` to wait for the acceptance.
    """

    def __init__(self, recorder: TopicRecorder) -> None:
        self.recorder = recorder
        self.client = recorder.client
        #: the controller's full node name, the prefix of its topics and services
        self.controller = recorder.controller
        self._trajectory_pub: Publisher | None = None

    @property
    def error(self) -> type[Exception]:
        """What a failed wait or call raises (the client's choice)."""
        return self.client.timeout_error

    @property
    def trajectory_pub(self) -> Publisher:
        """The publisher of goals (created on first use: most users send none)."""
        if self._trajectory_pub is None:
            self._trajectory_pub = self.client.node.create_publisher(
                JointTrajectory, f"{self.controller}/joint_trajectory", 10
            )
        return self._trajectory_pub

    def wait_for_subscriber(self, timeout: float = 10.0) -> None:
        pub = self.trajectory_pub
        self.client.wait_for(
            lambda: pub.get_subscription_count() > 0,
            timeout,
            "the controller's joint_trajectory subscription",
        )

    def send(self, msg: JointTrajectory, accepted: bool = True) -> float:
        """Publish a goal; returns when it started [s, simulated].

        For a goal the controller is expected to accept, that is the ``goal_start`` its
        status reports: on a busy machine a reliable message can be lost on the way and
        repaired seconds later, and a stamp-0 goal then starts long after it was sent.
        For a goal meant to be refused: the simulated time at which it was sent.
        """
        rec = self.recorder
        self.wait_for_subscriber()
        before = rec.accepted()
        now = rec.sim_time
        self.trajectory_pub.publish(msg)
        if not accepted:
            return now
        status = rec.wait_for(
            lambda: rec.status if rec.accepted() > before else None,
            30.0,
            f"the controller to accept the goal (status {rec.status})",
        )
        return float(status["goal_start"])

    def hold(self) -> None:
        reply = self.client.call(Trigger, f"{self.controller}/hold", Trigger.Request())
        if not reply.success:
            raise self.error(f"the controller's hold failed: {reply.message}")

    def set_parameters(self, values: Mapping[str, Any]) -> list[SetParametersResult]:
        """SetParameters on the controller; returns the per-parameter results."""
        request = set_parameters_request(values)
        reply = self.client.call(SetParameters, f"{self.controller}/set_parameters", request)
        return list(reply.results)
