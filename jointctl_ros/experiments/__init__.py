"""Experiments that reproduce the seed's claims through the real topics.

``jointctl-experiment`` (see :mod:`jointctl_ros.experiments.cli`) runs the scenarios in
:mod:`jointctl_ros.experiments.scenarios` against the PyBullet bridge and the controller;
:mod:`~jointctl_ros.experiments.metrics` holds the pure analysis functions.
"""
