"""Experiments that reproduce the seed's claims through the real topics
(``jointctl-experiment``, :mod:`jointctl_ros.experiments.cli`)."""
