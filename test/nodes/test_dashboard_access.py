"""Who the dashboard's server answers: HTTP and WebSocket requests with foreign Host and
Origin headers and with and without the token, to a real dashboard process."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest

from jointctl_ros.ros.processes import NodeProcess
from test.support.commands import node_cmd
from test.support.dashboard_client import (
    http_status,
    page_address,
    page_socket,
    ws_handshake_status,
)
from test.support.processes import managed

# The requests go to 127.0.0.1 only (docs/dashboard.md, "Access"): nothing leaves this
# machine, the foreign names are only written into the headers.

EXTRA_NAME = "robot-pc.example"


@pytest.fixture
def dashboard(ros_domain: int) -> Iterator[tuple[NodeProcess, str, int, str]]:
    cmd = node_cmd(
        "dashboard", ros_args=["-p", "port:=0", "-p", f"allowed_hosts:=['{EXTRA_NAME}']"]
    )
    with managed(cmd, ros_domain, "dashboard") as proc:
        url, port, path = page_address(proc)
        yield proc, url, port, path


def cases(port: int, path: str) -> list[tuple[str, str, dict[str, str], bool]]:
    """(what, path, headers, accepted) for the page and its WebSocket alike."""
    own = f"127.0.0.1:{port}"
    token = path.strip("/")
    wrong = ("A" if token[:1] != "A" else "B") + token[1:]
    return [
        ("the printed URL", path, {"Host": own}, True),
        ("with the page's own Origin", path, {"Host": own, "Origin": f"http://{own}"}, True),
        ("as localhost", path, {"Host": f"localhost:{port}"}, True),
        ("as [::1]", path, {"Host": f"[::1]:{port}", "Origin": f"http://[::1]:{port}"}, True),
        ("under an allowed name", path, {"Host": f"{EXTRA_NAME}:{port}"}, True),
        ("a rebinding name", path, {"Host": f"attacker.example:{port}"}, False),
        ("the right name, another port", path, {"Host": f"127.0.0.1:{port + 1}"}, False),
        ("no Host", path, {}, False),
        ("two Hosts", path, {"Host": own, "host": f"attacker.example:{port}"}, False),
        ("another site's page", path, {"Host": own, "Origin": "http://attacker.example"}, False),
        ("a sandboxed page", path, {"Host": own, "Origin": "null"}, False),
        ("an Origin on another port", path, {"Host": own, "Origin": "http://127.0.0.1:1"}, False),
        ("no token", "/", {"Host": own}, False),
        ("a wrong token", f"/{wrong}/", {"Host": own}, False),
        ("the token as a prefix", f"/{token}x/", {"Host": own}, False),
        ("a token in the query", f"/?token={token}", {"Host": own}, False),
    ]


def refused_wrongly(port: int, path: str, answer: Callable[[str, dict[str, str]], str]) -> str:
    """The cases whose ``answer(path, headers)`` ("accepted", "refused" or what else came)
    is not the expected one, one per line."""
    wrong = []
    for what, request_path, headers, accepted in cases(port, path):
        got = answer(request_path, headers)
        if got != ("accepted" if accepted else "refused"):
            wrong.append(f"{what}: {got}")
    return "\n".join(wrong)


def test_http_requests_need_the_host_the_origin_and_the_token(
    dashboard: tuple[NodeProcess, str, int, str],
) -> None:
    _proc, _url, port, path = dashboard

    def answer(request_path: str, headers: dict[str, str]) -> str:
        status, body = http_status(port, request_path, headers)
        if status == 200 and "<html" in body.lower():
            return "accepted"
        return "refused" if status == 403 else f"{status} {body[:60]!r}"

    assert not (wrong := refused_wrongly(port, path, answer)), wrong


def test_websocket_handshakes_need_the_host_the_origin_and_the_token(
    dashboard: tuple[NodeProcess, str, int, str],
) -> None:
    _proc, _url, port, path = dashboard

    def answer(request_path: str, headers: dict[str, str]) -> str:
        # the page's client opens the WebSocket at its own URL without the last slash
        status = ws_handshake_status(port, request_path.rstrip("/") or "/", headers)
        return {101: "accepted", 403: "refused"}.get(status, str(status))

    assert not (wrong := refused_wrongly(port, path, answer)), wrong


def test_the_page_socket_with_the_token_gets_the_page(
    dashboard: tuple[NodeProcess, str, int, str],
) -> None:
    proc, url, _port, _path = dashboard
    with page_socket(url) as page:
        page.wait_markdown(r"controller\*\*: no status yet", 30.0)
    assert proc.alive()


def test_the_token_reaches_neither_rosout_nor_the_ros_log(ros_domain: int) -> None:
    """The URL is printed on the node's standard output only: /rosout is readable by
    anyone on the domain, ~/.ros/log files by other users of the machine."""
    from rcl_interfaces.msg import Log
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from test.support.client import RosClient

    # /rosout keeps its latest lines for late readers (transient local): none is missed
    kept = QoSProfile(
        depth=1000,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
        reliability=ReliabilityPolicy.RELIABLE,
    )
    logged: list[str] = []
    with RosClient(ros_domain, "rosout_reader") as client:

        def keep(msg: Any) -> None:
            logged.append(str(msg.msg))

        client.node.create_subscription(Log, "/rosout", keep, kept)
        cmd = node_cmd("dashboard", ros_args=["-p", "port:=0"])
        with managed(cmd, ros_domain, "dashboard") as proc:
            _url, port, path = page_address(proc)
            client.wait_for(
                lambda: any(f"port {port}" in line for line in logged), 30.0, "its /rosout line"
            )
    token = path.strip("/")
    assert token and not [line for line in logged if token in line], logged
