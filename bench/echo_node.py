"""The baseline node: joint_states in, a Float64MultiArray on effort_controller/commands out.

It does what the controller's transport does and nothing else: same topics, same QoS
(reliable depth 10, or best-effort depth 1 with ``qos_best_effort``), same
SingleThreadedExecutor, a prebuilt outgoing message. Its command is zero torque, one value
per position in the incoming state. The controller's extra cost over this node is the
cost of control.

Run: ``python -m bench.echo_node [--executor events] --ros-args [-r __ns:=/echo]
[-p qos_best_effort:=true]``. ``--executor events`` spins rclpy's experimental
EventsExecutor instead, to check whether it works in this build (docs/performance.md).
"""

from __future__ import annotations

import sys
from array import array

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray


class EchoNode(Node):
    def __init__(self) -> None:
        super().__init__("echo")
        best_effort = bool(self.declare_parameter("qos_best_effort", False).value)
        if best_effort:
            qos = QoSProfile(
                depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT
            )
        else:
            qos = QoSProfile(
                depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE
            )
        self._msg = Float64MultiArray()
        self._n = -1
        self._pub = self.create_publisher(Float64MultiArray, "effort_controller/commands", qos)
        self.create_subscription(JointState, "joint_states", self._on_state, qos)

    def _on_state(self, msg: JointState) -> None:
        n = len(msg.position)
        if n != self._n:  # rebuilt only when the state's size changes
            self._n = n
            self._msg.data = array("d", bytes(8 * n))
        self._pub.publish(self._msg)


def _executor(kind: str) -> Executor:
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    return SingleThreadedExecutor()


def main(args: list[str] | None = None) -> int:
    argv = list(sys.argv if args is None else args)
    kind = "single"
    if "--executor" in argv:
        i = argv.index("--executor")
        kind = argv[i + 1]
        del argv[i : i + 2]
    if kind not in ("single", "events"):
        print(f"[echo] --executor must be single or events, got {kind!r}", file=sys.stderr)
        return 2
    rclpy.init(args=argv)
    node: EchoNode | None = None
    try:
        node = EchoNode()
        executor = _executor(kind)
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
