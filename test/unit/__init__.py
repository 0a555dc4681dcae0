"""Unit tests: in-process, no ROS processes (seconds)."""
