"""The controller's refusals of bad joint states stay bounded: the reason kept for the
status and the throttled log lines, on the node built in process and on RejectionLog."""

from __future__ import annotations

from rclpy.context import Context
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from jointctl_ros.controller_node import LOG_BURST, LOG_KINDS, LOG_THROTTLE, RejectionLog
from jointctl_ros.core.exceptions import REASON_LIMIT
from jointctl_ros.ros.stamps import to_time
from test.support.in_process import controller_node


def _letters(k: int) -> str:
    """A name of letters only for ``k`` (numbers would make every name one kind)."""
    return "".join(chr(ord("a") + (k // 26**i) % 26) for i in range(3))


def test_rejection_reasons_and_their_log_are_bounded(context: Context) -> None:
    """States naming ever new, long joints (none of the controlled ones), each through the
    node's cycle (in process, so none is skipped): the reason kept for ~/status is cut to
    REASON_LIMIT, the throttle remembers at most LOG_KINDS kinds, and at most LOG_BURST
    lines reach the log per LOG_THROTTLE window instead of one per new name."""
    node = controller_node(context)
    logged: list[str] = []

    class Logger:
        def error(self, text: str) -> None:
            logged.append(text)

        warning = error

    node.get_logger = Logger  # type: ignore[method-assign]
    try:
        count = 300
        for k in range(count):
            msg = JointState()
            msg.header.stamp = to_time(1.0 + k * 1e-3)
            msg.name = [f"joint_{_letters(k)}_{'x' * 2000}_{_letters(i)}" for i in range(7)]
            msg.position = msg.velocity = [0.0] * 7
            assert not node.handle_state(serialize_message(msg))
        status = node.controller.status()
        assert status["rejected_states"] == count
        assert 0 < len(status["last_rejection"]) <= REASON_LIMIT
        assert status["last_rejection"].endswith("more characters)")
        assert logged and all(len(text) <= REASON_LIMIT + 80 for text in logged)
        print(
            f"\n{count} rejections: {len(logged)} log lines, {len(node._rejection_log.kinds)} kinds"
        )
        assert len(logged) <= 2 * LOG_BURST, f"{len(logged)} log lines for {count} rejections"
        assert len(node._rejection_log.kinds) <= LOG_KINDS
    finally:
        node.destroy_node()


def test_the_rejection_log_is_bounded_in_kinds_and_in_lines() -> None:
    """Lines of ever new kinds (a sender cycling through names): at most LOG_BURST pass
    per LOG_THROTTLE window, at most LOG_KINDS kinds are remembered, and the next line
    that passes counts the held-back ones; a kind seen before passes again after
    LOG_THROTTLE."""
    now = [0.0]
    log = RejectionLog(clock=lambda: now[0])
    passed = []
    for k in range(300):
        now[0] = k * 1e-3  # 300 lines within 0.3 s: one window
        text = log.admit(f"joint state rejected: problem {_letters(k)} x")
        if text is not None:
            passed.append(text)
    assert len(passed) == LOG_BURST
    assert len(log.kinds) <= LOG_KINDS and log.held_back == 300 - LOG_BURST
    now[0] = LOG_THROTTLE + 0.5
    text = log.admit("joint state rejected: problem aaa x")
    assert text is not None
    assert text.endswith(f"({300 - LOG_BURST} rejection line(s) held back before this one)")
    assert log.admit("joint state rejected: problem aaa x") is None  # throttled again
