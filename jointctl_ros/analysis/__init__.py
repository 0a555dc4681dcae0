"""Offline analysis: a numeric closed-loop simulation and closed-form second-order responses."""
