"""The dashboard's one check per input and per request, and its markdown escaping (no ROS
process; docs/dashboard.md, "Robustness")."""

from __future__ import annotations

import json
import math
import string
from typing import Any

import numpy as np
import pytest

from jointctl_ros.core.exceptions import StateError
from jointctl_ros.dashboard.access import Access
from jointctl_ros.dashboard.commands import CommandError, CommandLimits, check_law
from jointctl_ros.dashboard.inputs import (
    MAX_STATUS_CHARS,
    InputError,
    Intake,
    Status,
    check_lyapunov,
    check_state,
    parse_status,
)
from jointctl_ros.dashboard.markup import MAX_TEXT, clip, escape, md
from jointctl_ros.ros.codec import ControllerStateFields

JOINTS = ("j1", "j2")


def fields(names: tuple[str, ...] = JOINTS, n: int | None = None) -> ControllerStateFields:
    k = len(names) if n is None else n
    z = np.zeros(k)
    return ControllerStateFields(1, 2, names, (z, z, z), (z, z), (z, z), np.zeros(0))


# ---------------------------------------------------------------------- markup
def test_escaped_text_has_no_markup_left() -> None:
    text = "<img src=x onerror=alert(1)> **b** [l](javascript:x) {x} `c` # h\n- i &amp;"
    out = escape(text)
    # every ASCII punctuation character is escaped, so none can start a construct
    unescaped = [
        c
        for i, c in enumerate(out)
        if c in string.punctuation and (i == 0 or out[i - 1] != "\\") and c != "\\"
    ]
    assert not unescaped, out
    assert "\n" not in out
    assert out.replace("\\", "") == clip(text).replace("\\", "")


def test_values_are_clipped_to_a_bounded_length() -> None:
    assert len(clip("x" * 10**6)) == MAX_TEXT
    assert clip("x" * 10**6).endswith("…")
    assert clip("a\x00b\x1bc\u202ed") == "a b c d"
    assert len(md("**state**: {} · n = {:d}", "y" * 10**5, 3)) < 3 * MAX_TEXT


def test_numbers_keep_their_format() -> None:
    assert md("t = {:.2f} s", 1.2345) == "t = 1.23 s"
    assert md("{}", "1.5") == "1\\.5"


# ---------------------------------------------------------------------- inputs
def test_a_status_with_wrong_types_is_refused_naming_the_field() -> None:
    good = {"law": "pd_gravity", "state": "running", "commands": 3, "fault_reason": ""}
    assert parse_status(json.dumps(good)) == Status(law="pd_gravity", state="running", commands=3)
    for field, value in (
        ("law", ["pd_gravity"]),
        ("state", 5),
        ("last_rejection", {"a": 1}),
        ("commands", "3"),
        ("commands", -1),
        ("rejected_states", True),
        ("accepted_trajectories", 1.5),
    ):
        with pytest.raises(InputError, match=f"'{field}'"):
            parse_status(json.dumps({**good, field: value}))
    for data in ("[1]", "not json", "[" * 100_000, " " * (MAX_STATUS_CHARS + 1)):
        with pytest.raises(InputError):
            parse_status(data)


def test_a_status_keeps_long_texts_clipped() -> None:
    status = parse_status(json.dumps({"last_rejection": "r" * 50_000}))
    assert len(status.last_rejection) == MAX_TEXT


def test_a_controller_state_must_match_its_joints_and_the_controllers() -> None:
    assert check_state(fields(), JOINTS).joint_names == JOINTS
    assert np.isnan(check_state(fields(), None).effort).all()  # no effort sent: NaN
    for bad, match in (
        (fields(("j2", "j1")), "differ"),
        (fields(("j1", "j1")), "unique"),
        (fields(JOINTS, n=3), "3 values for 2 joints"),
        (fields(()), "0 joints"),
        (fields(tuple(f"j{i}" for i in range(100))), "100 joints"),
    ):
        with pytest.raises(InputError, match=match):
            check_state(bad, JOINTS if match in ("differ", "3 values for 2 joints") else None)


def test_lyapunov_must_be_finite() -> None:
    assert check_lyapunov(1.5) == 1.5
    with pytest.raises(InputError):
        check_lyapunov(math.nan)


def test_the_intake_logs_the_first_bad_message_of_each_topic_only() -> None:
    logged: list[str] = []
    intake = Intake(logged.append)

    def bad() -> None:
        raise InputError("~/status field 'law' must be a string")

    def broken() -> None:
        raise StateError("truncated")

    for _ in range(5):
        assert intake.take("/c/status", bad) is None
        assert intake.take("/c/controller_state", broken) is None
    assert intake.take("/c/status", lambda: 7) == 7
    assert len(logged) == 2 and "'law'" in logged[0] and "truncated" in logged[1]
    assert intake.skipped == {"/c/status": 5, "/c/controller_state": 5}
    with pytest.raises(ZeroDivisionError):  # a bug is not bad input: not swallowed
        intake.take("/c/status", lambda: 1 / 0)


# ---------------------------------------------------------------------- commands
LIMITS = CommandLimits(
    joints=JOINTS,
    lower=(-1.0, -math.inf),
    upper=(1.0, math.inf),
    links=("link2", "link1"),
    min_goal_duration=0.1,
    max_goal_duration=60.0,
    max_push_force=100.0,
    max_push_duration=10.0,
)


def test_goals_stay_inside_the_joint_limits_and_the_duration_bounds() -> None:
    assert LIMITS.go([0.5, -3.0], 2) == ([0.5, -3.0], 2.0)
    for positions, duration, match in (
        ([1.01, 0.0], 1.0, r"target of j1 1.01 rad is outside \[-1, 1\]"),
        ([0.0, 3.2], 1.0, "target of j2 3.2 rad is outside"),  # no URDF limit: ±π
        ([math.nan, 0.0], 1.0, "not a finite number"),
        (["0.1", 0.0], 1.0, "is not a number"),
        ([0.0], 1.0, "1 targets for 2 joints"),
        ([0.0, 0.0], 0.0, "duration 0 s is outside"),
        ([0.0, 0.0], 1e9, "duration 1e\\+09 s is outside"),
        ([0.0, 0.0], math.inf, "not a finite number"),
    ):
        with pytest.raises(CommandError, match=match):
            LIMITS.go(positions, duration)


def test_pushes_are_bounded_in_force_duration_and_link() -> None:
    assert LIMITS.push("link1", (0, 60, 80), 0.5) == ("link1", (0.0, 60.0, 80.0), 0.5)
    for link, force, duration, match in (
        ("link1", (0, 60, 81), 0.5, "above max_push_force 100 N"),
        ("world", (0, 1, 0), 0.5, "not a link"),
        ("link1", (0, 1), 0.5, "needs 3 values"),
        ("link1", (0, math.inf, 0), 0.5, "not a finite number"),
        ("link1", (0, 1, 0), 0.0, r"outside \(0, 10\]"),
        ("link1", (0, 1, 0), 11.0, r"outside \(0, 10\]"),
    ):
        with pytest.raises(CommandError, match=match):
            LIMITS.push(link, force, duration)


def test_gains_and_laws_must_be_known_and_positive() -> None:
    assert LIMITS.gains({"pd_gravity.kp": [1, 2]}) == {"pd_gravity.kp": [1.0, 2.0]}
    for gains, match in (
        ({"pd_gravity.kp": [1.0, -2.0]}, "of j2: -2 must be > 0"),
        ({"pd_gravity.kp": [1.0, math.nan]}, "not a finite number"),
        ({"pd_gravity.kp": [1.0]}, "1 values for 2 joints"),
        ({"max_torque_rate": [1.0, 1.0]}, "not a gain of any law"),
    ):
        with pytest.raises(CommandError, match=match):
            LIMITS.gains(gains)
    assert check_law("pd_gravity") == "pd_gravity"
    with pytest.raises(CommandError, match="not one of"):
        check_law(["pd_gravity"])


# ---------------------------------------------------------------------- access
class Headers(dict[str, list[str]]):
    def get_all(self, name: str) -> list[str]:
        return self.get(name, [])


def test_access_accepts_the_served_names_with_the_port_only() -> None:
    token = "t" * 32
    access = Access.for_server("192.168.1.5", 8080, token, ["robot-pc"])
    ok = [
        "127.0.0.1:8080",
        "LOCALHOST:8080",
        "[::1]:8080",
        "192.168.1.5:8080",
        "robot-pc:8080",
    ]
    for host in ok:
        assert access.refusal(f"/{token}/", Headers(Host=[host])) is None, host
    for host in ("127.0.0.1", "127.0.0.1:8081", "evil:8080", "192.168.1.5.evil:8080"):
        assert access.refusal(f"/{token}/", Headers(Host=[host])) is not None, host
    wildcard = Access.for_server("0.0.0.0", 8080, token)
    assert "0.0.0.0:8080" not in wildcard.hosts and "127.0.0.1:8080" in wildcard.hosts
    assert "[::1]:9000" in Access.for_server("::1", 9000, token).hosts
    assert access.strip(f"/{token}/x") == "/x" and access.strip(f"/{token}") == "/"
    with pytest.raises(ValueError, match="token"):
        Access.for_server("127.0.0.1", 8080, "short")


def test_parameter_replies_are_checked_like_messages() -> None:
    from jointctl_ros.dashboard.inputs import check_joint_names, check_numbers

    assert check_joint_names(["a", "b"], "joints") == ("a", "b")
    bad_names: list[Any] = ["abc", ["a", "a"], ["a", ""], [1, 2], [], ["j"] * 65]
    for names in bad_names:
        with pytest.raises(InputError, match="joints"):
            check_joint_names(names, "joints")
    assert check_numbers([1, 2.5], 2, "torque_limits", positive=True) == [1.0, 2.5]
    bad_numbers: list[Any] = [[1.0], [1.0, math.inf], [1.0, -2.0], "12", [1.0, True]]
    for values in bad_numbers:
        with pytest.raises(InputError, match="torque_limits"):
            check_numbers(values, 2, "torque_limits", positive=True)


def test_a_page_may_change_widget_values_and_nothing_else() -> None:
    """On a real viser server on 127.0.0.1: the handlers that act on a page's messages.
    Checked on the handler table, not by sending: viser's own ShareUrlRequest handler
    would open a connection to its public share server."""
    import asyncio

    from viser import _messages

    from jointctl_ros.dashboard.access import serve

    refused: list[Exception] = []
    server, _access = serve("127.0.0.1", 0, "t" * 32, reject=refused.append)
    try:
        handlers = server._websock_server._incoming_handlers
        assert len(handlers[_messages.ShareUrlRequest]) == 1
        assert "request_share_url" not in repr(handlers[_messages.ShareUrlRequest][0].__code__)
        slider = server.gui.add_slider("s", min=0.0, max=1.0, step=0.1, initial_value=0.5)
        (values,) = handlers[_messages.GuiUpdateMessage]

        def send(updates: dict[str, Any]) -> None:
            asyncio.run(values(0, _messages.GuiUpdateMessage(slider._impl.uuid, updates)))

        send({"removed": True})
        send({"value": "not a number"})
        assert len(refused) == 2 and not slider._impl.removed and slider.value == 0.5
        send({"value": 0.7})
        assert slider.value == 0.7
        for cls, (handler,) in handlers.items():
            if cls is not _messages.GuiUpdateMessage:
                handler(0, None)
        assert len(refused) == 2 + len(handlers) - 1
    finally:
        server.stop()
