"""PyBullet bridge for jointctl_ros: a simulated arm behind a ros2_control-like contract.

``sim_bridge.simulator`` is plain Python (no ROS); ``sim_bridge.node`` is the rclpy node.
"""

from sim_bridge.simulator import Simulator, SimulatorError

__all__ = ["Simulator", "SimulatorError"]
