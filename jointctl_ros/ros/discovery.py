"""Where DDS discovery may reach: loopback unless the user chose otherwise."""

from __future__ import annotations

import os
from collections.abc import MutableMapping

#: the environment variable rcl reads at ``rclpy.init`` to pick the discovery range
RANGE_ENV = "ROS_AUTOMATIC_DISCOVERY_RANGE"
#: the value this package uses when the user has not chosen one
LOCAL_RANGE = "LOCALHOST"


def confine_discovery(env: MutableMapping[str, str]) -> str:
    """Put ``LOCALHOST`` into ``env`` unless it already names a range; return the range.

    An empty value counts as unset (rcl would read it as its default, the subnet).
    """
    if not env.get(RANGE_ENV):
        env[RANGE_ENV] = LOCAL_RANGE
    return env[RANGE_ENV]


def keep_dds_local() -> str:
    """:func:`confine_discovery` for this process itself, before it initialises rclpy:
    ``os.environ`` writes through to the C environment rcl reads.

    The middleware's own default (``SUBNET``) announces every participant by multicast to
    the local network, so a node started by hand would be reachable from, and send to, every
    host on it. Every process of this package therefore confines discovery to this machine
    unless ``ROS_AUTOMATIC_DISCOVERY_RANGE`` is set (non-empty) in its environment.
    ``ROS_STATIC_PEERS`` keeps working alongside ``LOCALHOST``: listing a host there is how
    to reach one other machine without opening the whole subnet. No rclpy import, so process
    starters and the test harness can use it too.
    """
    return confine_discovery(os.environ)
