"""The ROS-free core (no rclpy, no pybullet; a test enforces it): model, laws, gains,
trajectory sampling, safety and the per-cycle controller pipeline with its config."""
