"""jointctl_ros: model-based joint-space torque control for ROS 2 arms.

The core (``model``, ``laws``, ``gains``, ``trajectory``, ``safety``) imports neither rclpy
nor pybullet; the nodes are thin shells on top of it.
"""

__version__ = "0.1.0"
