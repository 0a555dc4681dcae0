"""QoS profiles shared by the nodes, the tools and the tests (ROS layer, not core)."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: like robot_state_publisher's robot_description: a late subscriber gets the last one
LATCHED = QoSProfile(
    depth=1,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


def io_qos(best_effort: bool) -> QoSProfile:
    """The joint_states / commands profile: reliable depth 10, or best effort keep last 1.

    Best effort drops what a slow reader cannot take instead of queueing old states, so
    a command is never computed from a state several periods old; both ends must match.
    """
    if best_effort:
        return QoSProfile(
            depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT
        )
    return QoSProfile(
        depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE
    )


def deep(depth: int) -> QoSProfile:
    """Reliable keep-last ``depth``: for recorders that read at their own pace."""
    return QoSProfile(
        depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE
    )


#: writer history of the monitoring streams (~/controller_state, ~/lyapunov): a reliable
#: reader that falls behind loses what the writer no longer holds, and recorders on a
#: busy machine read in bursts. 100 samples = 0.1 s at 1 kHz of slack (was 10). 1000 was
#: measured to slow a lockstep test 12x (probably the held samples then outgrow Fast
#: DDS's 512 KB shared-memory segment); recorders detect and repeat what is still lost.
MONITOR_HISTORY = 100
