"""The topic-level tests' recorder: a :class:`jointctl_ros.harness.recorder.TopicRecorder`
on the test's client, with the iiwa's names and the tests' history depth."""

from __future__ import annotations

import os
from collections.abc import Sequence

from jointctl_ros.harness.commander import Commander
from jointctl_ros.harness.recorder import (
    ControlArrays,
    ControllerSample,
    LoopTrace,
    StateSample,
    Status,
    TopicRecorder,
)
from jointctl_ros.ros.qos import deep
from test.support.client import RosClient
from test.support.names import CONTROLLER, JOINTS

__all__ = [
    "RECORD_QOS",
    "WALL_PER_SIM",
    "Commander",
    "ControlArrays",
    "ControllerSample",
    "LoopTrace",
    "StateSample",
    "Status",
    "TopicRecorder",
    "record_topics",
]

#: the recorder's history: reliable, deep enough that a test reading at its own pace loses
#: nothing: 2 s at 1 kHz for a recorder starved by a busy machine
DEPTH = 2000
#: the same for the tests' own publishers and readers
RECORD_QOS = deep(DEPTH)
#: lockstep runs at a fraction of real time on this machine; waits on simulated time
#: allow this many wall seconds per simulated second (plus a fixed margin)
WALL_PER_SIM = float(os.environ.get("JOINTCTL_TEST_WALL_PER_SIM", "40"))


def record_topics(
    client: RosClient,
    joints: Sequence[str] = JOINTS,
    controller: str = CONTROLLER,
    ns: str = "",
) -> TopicRecorder:
    """A recorder of what the nodes publish, on a test's client.

    A failed wait or call is an AssertionError; the history depth and the time allowance are
    the tests'.

    Args:
        client: the test's node the readers live on.
        joints: the order joint and controller states are recorded in (mapped by name).
        controller: the controller's node name.
        ns: the namespace of the driver's topics and the controller (``""``: the root).
    """
    return TopicRecorder(client, joints, controller, ns, depth=DEPTH, wall_per_sim=WALL_PER_SIM)
