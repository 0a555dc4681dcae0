"""The bringup demo's rclpy node: it prints a tracking summary a second and sends the demo swing."""

from __future__ import annotations

import json
import math
import threading
import time
from collections import deque
from typing import Any

from jointctl_ros.core.demo_motion import demo_waypoints
from jointctl_ros.core.nanoseconds import seconds_from
from jointctl_ros.ros.codec import ControllerStateDecoder, ControllerStateFields

CONTROLLER = "/joint_space_controller"
SUMMARY_PREFIX = "[demo]"


class Demo:
    """The demo's rclpy node, spun in a background thread of this process.

    It reads every ``~/controller_state``, prints a summary line a second and, with
    ``send_goals``, sends the demo motion whenever the previous one has ended.
    """

    def __init__(self, domain_id: int, time_step: float, send_goals: bool = True) -> None:
        import rclpy
        from control_msgs.msg import JointTrajectoryControllerState
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import String
        from trajectory_msgs.msg import JointTrajectory

        self._rclpy = rclpy
        self.context = Context()
        # This script owns SIGINT/SIGTERM (to stop the children); rclpy must not take them.
        rclpy.init(
            context=self.context,
            domain_id=domain_id,
            signal_handler_options=SignalHandlerOptions.NO,
        )
        self.node = rclpy.create_node("bringup_demo", context=self.context)
        self.time_step = time_step
        self.send_goals = send_goals
        self.status: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._samples: deque[tuple[float, float, float, float]] = deque()
        self._joints: list[str] = []
        self._q_ref: list[float] | None = None
        self._limits: tuple[list[float], list[float]] | None = None
        self._description: str | None = None
        self._goal_end: float | None = None  # sim time the current demo goal ends [s]
        self._last_line: tuple[float, float | None] = (time.monotonic(), None)  # (wall, sim)
        self.sent = 0

        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.node.create_subscription(String, f"{CONTROLLER}/status", self._on_status, latched)
        self.node.create_subscription(String, "robot_description", self._on_description, latched)
        # The monitor reads every controller_state in a thread of its own (lean reader:
        # one wait set, the bytes decoded there by the codec), not through the executor.
        from jointctl_ros.ros.qos import deep
        from jointctl_ros.ros.wait_loop import callback_reader

        def failed(topic: str, exc: BaseException) -> None:
            self.node.get_logger().error(
                f"reading {topic}: {type(exc).__name__}: {exc}", throttle_duration_sec=5.0
            )

        self._state_reader = callback_reader(
            self.node,
            JointTrajectoryControllerState,
            f"{CONTROLLER}/controller_state",
            deep(50),
            self._on_state,
            failed,
            ControllerStateDecoder().decode,
        )
        self._goal_pub = self.node.create_publisher(
            JointTrajectory, f"{CONTROLLER}/joint_trajectory", 10
        )
        self.node.create_timer(1.0, self._summary)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name="demo", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # the context was shut down under the executor
            if self.context.ok():
                raise

    # ------------------------------------------------------------------ callbacks
    def _on_status(self, msg: Any) -> None:
        try:
            self.status = json.loads(msg.data)
        except ValueError:
            self.node.get_logger().warning("status is not JSON", throttle_duration_sec=5.0)

    def _on_description(self, msg: Any) -> None:
        self._description = msg.data

    def _on_state(self, msg: ControllerStateFields) -> None:
        t = seconds_from(msg.sec, msg.nanosec)
        e = msg.error[0].tolist()
        sq = sum(x * x for x in e) / max(len(e), 1)
        with self._lock:
            self._joints = list(msg.joint_names)
            self._q_ref = msg.reference[0].tolist()
            self._samples.append(
                (t, sq, max(map(abs, e), default=0.0), max(map(abs, msg.effort), default=0.0))
            )
            while self._samples and self._samples[0][0] < t - 1.0:
                self._samples.popleft()
        if (
            self.send_goals
            and self.status.get("state") == "running"
            and (self._goal_end is None or t >= self._goal_end)
        ):
            self._send_goal(t)

    # ------------------------------------------------------------------ demo goal
    def _joint_limits(self) -> tuple[list[float], list[float]]:
        """Position limits of the controlled joints, from the bridge's robot_description."""
        if self._limits is None:
            lower = [-math.inf] * len(self._joints)
            upper = [math.inf] * len(self._joints)
            if self._description:
                from jointctl_ros.core.model import RobotModel

                try:
                    model = RobotModel.from_urdf(self._description, self._joints)
                    lower, upper = list(model.position_lower), list(model.position_upper)
                except Exception as exc:  # the controller will still refuse a bad goal
                    self.node.get_logger().warning(f"no joint limits for the demo: {exc}")
            self._limits = (lower, upper)
        return self._limits

    def _send_goal(self, now: float) -> None:
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        if self._q_ref is None:
            return
        times, positions, velocities, accels = demo_waypoints(self._q_ref, *self._joint_limits())
        msg = JointTrajectory()
        msg.joint_names = self._joints
        for t, p, v, a in zip(times, positions, velocities, accels, strict=True):
            point = JointTrajectoryPoint(positions=p, velocities=v, accelerations=a)
            point.time_from_start.sec = int(t)
            point.time_from_start.nanosec = round((t - int(t)) * 1e9)
            msg.points.append(point)
        self._goal_pub.publish(msg)
        # Half a second at rest between repetitions shows the hold, too.
        self._goal_end = now + times[-1] + 0.5
        self.sent += 1

    # ------------------------------------------------------------------ summary
    def _summary(self) -> None:
        with self._lock:
            samples = list(self._samples)
        wall = time.monotonic()
        wall0, sim0 = self._last_line
        state = self.status.get("state", "no status yet")
        law = self.status.get("law", "?")
        if not samples:
            print(f"{SUMMARY_PREFIX} waiting for the controller: state={state}", flush=True)
            return
        t = samples[-1][0]
        rms = math.sqrt(sum(s[1] for s in samples) / len(samples))
        e_max = max(s[2] for s in samples)
        tau_max = max(s[3] for s in samples)
        if sim0 is not None and wall > wall0:
            rtf = (t - sim0) / (wall - wall0)
            speed = f"steps/s={rtf / self.time_step:5.0f}  rtf={rtf:4.2f}"
        else:  # the first line has no previous one to measure the speed against
            speed = "steps/s=  n/a  rtf= n/a"
        self._last_line = (wall, t)
        print(
            f"{SUMMARY_PREFIX} t_sim={t:7.2f} s  law={law}  rms_e={rms:.2e} rad  "
            f"max_e={e_max:.2e} rad  max_tau={tau_max:6.1f} Nm  {speed}  state={state}  "
            f"goals={self.sent}",
            flush=True,
        )

    def close(self) -> None:
        self._state_reader.close()
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)
        self._thread.join(2.0)
