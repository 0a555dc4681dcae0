"""Helpers shared by the tests (and, through jointctl_ros, by bench and experiments)."""
