"""A torque-controlled "robot driver" without PyBullet, for the driver-swap test."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from jointctl_ros.core import robots
from jointctl_ros.core.model import RobotModel
from jointctl_ros.ros.discovery import keep_dds_local
from jointctl_ros.ros.stamps import to_time

EXTRA_JOINT = "fake_tool_joint"


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="integrator_driver", description=__doc__.split("\n")[0])
    parser.add_argument("--robot", default="iiwa", choices=robots.robot_names())
    parser.add_argument("--joints", nargs="+", help="command order (default: robot's joints)")
    parser.add_argument("--initial-positions", nargs="+", type=float, help="[rad], one per joint")
    parser.add_argument("--time-step", type=float, default=0.001, help="[s]")
    parser.add_argument("--lockstep-timeout", type=float, default=0.5, help="wall [s]")
    parser.add_argument("--add-gravity", action="store_true", help="driver adds g(q) itself")
    return parser.parse_args(argv)


class RK4Arm:
    """The rigid-body arm: state (q, q̇), shape (n,) each, stepped with a held torque."""

    def __init__(self, model: RobotModel, q0: np.ndarray, dt: float, add_gravity: bool) -> None:
        self.model, self.dt, self.add_gravity = model, dt, add_gravity
        self.q = np.array(q0, dtype=float)
        self.dq = np.zeros(model.n)
        self.applied = np.zeros(model.n)  # last torque the "motors" produced [Nm]
        self.steps = 0

    def hold_step(self) -> None:
        """A braked step: time advances, the arm does not move."""
        self.dq[:] = 0.0
        self.applied[:] = 0.0
        self.steps += 1

    def step(self, command: np.ndarray) -> None:
        tau = command + self.model.g(self.q) if self.add_gravity else command.copy()
        fd, h = self.model.forward_dynamics, self.dt
        q, dq = self.q, self.dq
        a1 = fd(q, dq, tau)
        a2 = fd(q + h / 2 * dq, dq + h / 2 * a1, tau)
        a3 = fd(q + h / 2 * (dq + h / 2 * a1), dq + h / 2 * a2, tau)
        a4 = fd(q + h * (dq + h / 2 * a2), dq + h * a3, tau)
        self.q = q + h * dq + h * h / 6 * (a1 + a2 + a3)
        self.dq = dq + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        self.applied = tau
        self.steps += 1


class IntegratorDriver(Node):
    """The driver process: publishes the arm's state, steps it on each answer.

    ``python -m test.support.integrator_driver [options] [--ros-args ...]`` integrates the
    pinocchio model (RK4 on ``RobotModel.forward_dynamics``, torque held over each step as a
    real drive's zero-order hold) and speaks the same topics a ros2_control robot with a
    joint_state_broadcaster and an effort forward controller would:

    * publishes ``joint_states`` with the joints in a DIFFERENT order than the command and
      an EXTRA joint that is not controlled, so a controller that maps by index would fail;
    * subscribes ``effort_controller/commands`` (data[i] = torque of ``--joints`` entry i).

    Lockstep like the bridge, so runs are reproducible: state k is published, the first
    valid command after it is applied for step k, then state k+1 is published. Until the
    first command the arm is held still (a brake); after that a missing answer within
    ``--lockstep-timeout`` steps with the previous command. ``--add-gravity`` adds g(q) to
    every command, as the Franka and KUKA FRI drivers do in torque mode.
    """

    def __init__(self, args: argparse.Namespace) -> None:
        super().__init__("integrator_driver")
        joints = tuple(args.joints or robots.default_joints(args.robot))
        record = robots.robot(args.robot)
        locked = {name: x for name, x in record.locked if name not in joints}
        model = RobotModel.from_urdf(record.urdf_path, joints, locked_positions=locked)
        q0 = (
            np.zeros(model.n)
            if args.initial_positions is None
            else np.array(args.initial_positions)
        )
        if q0.shape != (model.n,):
            raise SystemExit(f"integrator_driver: --initial-positions needs {model.n} values")
        self.arm = RK4Arm(model, q0, args.time_step, args.add_gravity)
        self.n = model.n
        # Published order: reversed, with the extra joint in the middle.
        order = list(reversed(range(self.n)))
        self._order = np.array(order)
        names = [joints[i] for i in order]
        names.insert(self.n // 2, EXTRA_JOINT)
        self._extra_at = self.n // 2
        self._msg = JointState(name=names)
        self._command = np.zeros(self.n)
        self._commanded = False
        # States published but not yet answered. After a timeout step the late answer to
        # the older state must not trigger a step of its own, or every miss would add one
        # step of delay to the loop for good.
        self._unanswered = 0
        self.misses = 0
        self._pub = self.create_publisher(JointState, "joint_states", 10)
        self.create_subscription(
            Float64MultiArray, "effort_controller/commands", self._on_command, 10
        )
        self._timer = self.create_timer(args.lockstep_timeout, self._on_timeout)
        self.get_logger().info(
            f"integrator driver for {args.robot}: command order {', '.join(joints)}; "
            f"state order {', '.join(names)}; add_gravity={args.add_gravity}"
        )
        self._publish()

    def _publish(self) -> None:
        self._msg.header.stamp = to_time(self.arm.steps * self.arm.dt)

        def arranged(values: np.ndarray) -> list[float]:
            out = values[self._order].tolist()
            out.insert(self._extra_at, 0.0)
            return out

        self._msg.position = arranged(self.arm.q)
        self._msg.velocity = arranged(self.arm.dq)
        self._msg.effort = arranged(self.arm.applied)
        self._pub.publish(self._msg)
        self._unanswered += 1

    def _on_command(self, msg: Float64MultiArray) -> None:
        data = np.asarray(msg.data, dtype=float)
        if data.shape != (self.n,) or not np.all(np.isfinite(data)):
            self.get_logger().warning(
                f"rejected command: {data.size} values, finite={bool(np.all(np.isfinite(data)))}",
                throttle_duration_sec=1.0,
            )
            return
        self._command = data
        self._commanded = True
        self._unanswered = max(self._unanswered - 1, 0)
        if self._unanswered > 0:
            return  # a late answer to an older state: keep it, wait for the latest's
        self.arm.step(self._command)
        self._publish()
        self._timer.reset()

    def _on_timeout(self) -> None:
        if self._commanded:
            self.misses += 1
            self.arm.step(self._command)
            # Expect at most the one late answer; more would mean lost states.
            self._unanswered = min(self._unanswered, 1)
        else:
            self.arm.hold_step()
            self._unanswered = 0  # nobody was listening yet
        self._publish()


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv if argv is None else argv)
    args = parse_args(remove_ros_args(argv)[1:])
    keep_dds_local()
    rclpy.init(args=argv)
    node = IntegratorDriver(args)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.get_logger().info(f"stopping after {node.arm.steps} steps, {node.misses} misses")
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
