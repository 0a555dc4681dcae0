"""A read-only dashboard refuses every control on the server, and ``bringup --web
--web-read-only`` starts it so, with the token it prints (docs/dashboard.md, "Access")."""

from __future__ import annotations

import re
import socket
import sys
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from rcl_interfaces.srv import GetParameters
from rclpy.parameter import parameter_value_to_python
from trajectory_msgs.msg import JointTrajectory

from test.support.client import RosClient
from test.support.commands import controller_cmd, node_cmd
from test.support.dashboard_client import http_status, page_address, page_socket
from test.support.names import URDF
from test.support.processes import assert_no_traceback, managed, wait_output

# A page that presses every button over the real WebSocket (also after re-enabling them)
# gets a refusal each time, and the node has no publisher, service client or parameter
# client that reaches the robot.

CTL = "/joint_space_controller"
#: what a dashboard that drives would own: topics it publishes, services it calls
DRIVING_TOPICS = {f"{CTL}/joint_trajectory", "/sim_bridge/apply_wrench"}
DRIVING_SERVICES = {
    f"{CTL}/hold",
    f"{CTL}/set_parameters_atomically",
    "/sim_bridge/reset",
    "/sim_bridge/pause",
}
#: each control and the action its refusal names, in an order where no two refusals in
#: a row read the same ("preset: home" is a go): viser sends no unchanged text again
CONTROLS = (
    ("go", "go"),
    ("hold", "hold"),
    ("preset: home", "go"),
    ("reset", "reset"),
    ("preset: demo motion", "demo"),
    ("push", "push"),
    ("apply pd_gravity gains", "gains"),
)


def law(client: RosClient) -> Any:
    reply = client.call(
        GetParameters, f"{CTL}/get_parameters", GetParameters.Request(names=["law"])
    )
    return parameter_value_to_python(reply.values[0])


def test_a_read_only_dashboard_refuses_every_control_server_side(ros_domain: int) -> None:
    dashboard = node_cmd(
        "dashboard", ros_args=["-p", "port:=0", "-p", "read_only:=true", "-p", f"urdf_path:={URDF}"]
    )
    with (
        managed(controller_cmd(), ros_domain, "controller"),
        managed(dashboard, ros_domain, "dashboard") as dash,
        RosClient(ros_domain, "read_only_test") as client,
    ):
        sent: list[JointTrajectory] = []
        client.node.create_subscription(JointTrajectory, f"{CTL}/joint_trajectory", sent.append, 10)
        url, _port, _path = page_address(dash)
        law_before = law(client)
        with page_socket(url) as page:
            go = page.widget("go", 90.0)  # the controls exist once the robot is known
            built = next(m for m in page.messages if m.get("uuid") == go)
            assert built["props"]["disabled"] is True, built["props"]
            for label, action in CONTROLS:
                # A page may re-enable a button itself: the server must not care.
                page.send("GuiUpdateMessage", uuid=page.widget(label), updates={"disabled": False})
                since = page.count()
                page.click(label)
                page.wait_markdown(
                    rf"refused\*\*: {action}\\: this dashboard is read\\-only", 60.0, since
                )
            since = page.count()
            page.send("GuiUpdateMessage", uuid=page.widget("law"), updates={"value": "pd_gravity"})
            page.wait_markdown(r"refused\*\*: law\\: this dashboard is read\\-only", 60.0, since)
        assert law(client) == law_before

        # The dashboard's subscriptions are discovered with everything it created before
        # them; it created nothing that drives.
        def graph() -> tuple[set[str], set[str]] | None:
            node = client.node
            subs = {t for t, _ in node.get_subscriber_names_and_types_by_node("dashboard", "/")}
            if f"{CTL}/status" not in subs:
                return None
            pubs = {t for t, _ in node.get_publisher_names_and_types_by_node("dashboard", "/")}
            calls = {s for s, _ in node.get_client_names_and_types_by_node("dashboard", "/")}
            return pubs, calls

        pubs, calls = client.wait_for(graph, 30.0, "the dashboard in the ROS graph")
        assert not pubs & DRIVING_TOPICS, pubs
        assert not calls & DRIVING_SERVICES, calls
        assert not sent, sent
        assert_no_traceback(dash)


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def test_bringup_passes_read_only_and_its_token_to_the_dashboard(
    ros_domain: int, tmp_path: Path
) -> None:
    port = free_port()
    cmd = [
        sys.executable,
        "-m",
        "jointctl_ros.apps.bringup",
        *("--web", "--web-read-only", "--web-port", str(port)),
        *("--domain-id", str(ros_domain), "--log-dir", str(tmp_path)),
    ]
    with managed(cmd, ros_domain, "bringup") as run:
        printed = re.compile(
            rf"bringup: dashboard at (http://127\.0\.0\.1:{port}/[\w-]+/) \(read-only\)"
        )
        m = printed.search(wait_output(run, printed.pattern, 60.0))
        assert m is not None
        # The node's own line: the same URL (the token came by environment), read-only.
        own = rf"\[dashboard\] dashboard at {re.escape(m[1])} \(this machine only, read-only\)"
        wait_output(run, own, 120.0)
        status, _body = http_status(port, urlsplit(m[1]).path, {"Host": f"127.0.0.1:{port}"})
        assert status == 200
        assert http_status(port, "/", {"Host": f"127.0.0.1:{port}"})[0] == 403
