"""The ROS-free core: robot model, control laws, gains, trajectory sampling, safety and
the per-cycle controller pipeline with its validated configuration.

Nothing under this package imports rclpy or pybullet (a test enforces it), so every
piece runs and is tested in-process.
"""
