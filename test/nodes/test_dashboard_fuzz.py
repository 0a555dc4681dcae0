"""Malformed, oversized and unexpected messages on every topic a real dashboard process
reads: it stays up, logs each topic's first bad message once and shows valid ones after."""

from __future__ import annotations

import json
import math
import random
import re
from typing import Any

from control_msgs.msg import JointTrajectoryControllerState
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import Float64, String

from jointctl_ros.dashboard.inputs import MAX_DESCRIPTION_CHARS
from jointctl_ros.ros.qos import LATCHED
from test.support.client import RosClient
from test.support.commands import controller_cmd, node_cmd
from test.support.dashboard_client import markdown_texts, page_address, page_socket
from test.support.names import JOINTS, URDF
from test.support.processes import assert_no_traceback, managed

# The topics: ``~/status`` (wrong types, not JSON, huge), ``/diagnostics`` (huge values,
# many entries), ``~/controller_state`` (another joint list, wrong lengths, NaN, garbage
# bytes), ``~/lyapunov`` (NaN, garbage) and ``robot_description`` (garbage, oversized),
# published by the test on the real topics (docs/dashboard.md, "Robustness"). Valid messages
# afterwards are shown with robot-side text escaped and clipped, over the page's real
# WebSocket.

CTL = "/joint_space_controller"
BRIDGE_STATUS = "/sim_bridge: simulation"
HUGE = 1_000_000  # characters of the huge strings
CASES = 40  # random messages per topic, beside the fixed nasty ones
MARK = 4321.25  # [s] the stamp of the valid controller_state sent last
XSS = "<img src=x onerror=window.pwned=1>**bold** [link](javascript:alert(1)) {1+1}"


def status_cases(rng: random.Random) -> list[str]:
    fixed = [
        json.dumps({"law": ["pd_gravity"], "state": "running"}),  # the review's TypeError
        json.dumps({"state": {"nested": [1, 2]}}),
        json.dumps({"commands": "many"}),
        json.dumps([1, 2, 3]),
        "not json at all",
        "[" * 100_000,
        json.dumps({"last_rejection": "x" * HUGE}),  # over MAX_STATUS_CHARS
        "\x00\xff" * 1000,
    ]
    junk: list[Any] = [None, True, -1, 1.5, math.pi, "", "s" * 5000, [], {}, [["deep"]], 2**70]
    fields = ["law", "state", "fault_reason", "last_rejection", "commands", "rejected_states"]
    out = []
    for _ in range(CASES):
        obj = {f: rng.choice(junk) for f in rng.sample(fields, rng.randint(0, len(fields)))}
        out.append(json.dumps(obj))
    return fixed + out


def diagnostics_cases(rng: random.Random) -> list[DiagnosticArray]:
    out = []
    for i in range(CASES):
        msg = DiagnosticArray()
        n = rng.choice([0, 1, 3, 1000])
        for k in range(n):
            status = DiagnosticStatus(name=BRIDGE_STATUS if k == 0 else f"other {k}")
            status.values = [
                KeyValue(
                    key=rng.choice(["paused", "steps", "x" * 300, ""]),
                    value="v" * rng.choice([0, 10, HUGE if i % 10 == 0 else 100]),
                )
                for _ in range(rng.randint(0, 5))
            ]
            msg.status.append(status)
        out.append(msg)
    return out


def state(names: list[str], n: int | None = None, value: float = 0.0, t: float = 1.0) -> Any:
    msg = JointTrajectoryControllerState()
    msg.header.stamp.sec = int(t)
    msg.header.stamp.nanosec = round((t - int(t)) * 1e9)
    msg.joint_names = names
    k = len(names) if n is None else n
    for point in (msg.reference, msg.feedback, msg.error):
        point.positions = [value] * k
        point.velocities = [value] * k
    msg.output.effort = [value] * k
    return msg


def state_cases(rng: random.Random) -> list[Any]:
    other = [f"other_joint_{i}" for i in range(7)]
    fixed: list[Any] = [
        state(other),  # another joint list, same length: stale indices before
        state(list(reversed(JOINTS))),
        state([*JOINTS, "gripper"]),
        state(list(JOINTS[:3])),
        state(list(JOINTS), n=3),  # arrays shorter than the names
        state(list(JOINTS), value=math.nan),  # valid: drawn as gaps
        state(["j" * 10_000] * 2),
        state([]),
        b"\x00\x01\x00\x00" + b"\xff" * 64,  # CDR header, then garbage
        b"",
    ]
    out = []
    for _ in range(CASES):
        names = rng.choice([list(JOINTS), other, list(JOINTS[: rng.randint(0, 7)])])
        out.append(
            state(names, n=rng.choice([None, 0, 6, 8]), value=rng.choice([0.1, 1e308, -math.inf]))
        )
        out.append(bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 300))))
    return fixed + out


def test_malformed_messages_are_skipped_once_logged_and_the_page_keeps_working(
    ros_domain: int,
) -> None:
    rng = random.Random(22)
    dashboard = node_cmd("dashboard", ros_args=["-p", "port:=0", "-p", f"urdf_path:={URDF}"])
    # The controller only answers the dashboard's parameter requests (its joints); its
    # own status goes elsewhere, so that every ~/status the dashboard reads is the test's.
    controller = [*controller_cmd(), "-r", f"{CTL}/status:=/unread_status"]
    with (
        managed(controller, ros_domain, "controller"),
        managed(dashboard, ros_domain, "dashboard") as dash,
        RosClient(ros_domain, "dashboard_fuzz") as client,
    ):
        node = client.node
        pubs = {
            "status": node.create_publisher(String, f"{CTL}/status", LATCHED),
            "diagnostics": node.create_publisher(DiagnosticArray, "/diagnostics", 10),
            "state": node.create_publisher(
                JointTrajectoryControllerState, f"{CTL}/controller_state", 10
            ),
            "lyapunov": node.create_publisher(Float64, f"{CTL}/lyapunov", 10),
            "description": node.create_publisher(String, "robot_description", LATCHED),
        }
        url, _port, _path = page_address(dash)
        bad = {  # one sure-to-be-refused message per topic
            "status": String(data=json.dumps({"law": ["pd_gravity"]})),
            "state": state([f"other_joint_{i}" for i in range(7)]),
            "lyapunov": Float64(data=math.nan),
            "description": String(data="<robot"),
        }
        topics = {
            "status": f"{CTL}/status",
            "state": f"{CTL}/controller_state",
            "lyapunov": f"{CTL}/lyapunov",
            "description": "robot_description",
        }
        with page_socket(url) as page:
            page.widget("go", 90.0)  # built: the controller's joints are known
            for text in status_cases(rng):
                pubs["status"].publish(String(data=text))
            for msg in diagnostics_cases(rng):
                pubs["diagnostics"].publish(msg)
            for msg in state_cases(rng):
                pubs["state"].publish(msg)
            for value in (math.nan, math.inf, -math.inf, 1.0):
                pubs["lyapunov"].publish(Float64(data=value))
            pubs["lyapunov"].publish(b"\x00\x01\x00\x00\x01")
            pubs["description"].publish(String(data="x" * (MAX_DESCRIPTION_CHARS + 1)))
            # A burst may be thinned by the readers' queues: each topic's sure-to-be-bad
            # message is sent until its (one) log line is there.
            for kind, topic in topics.items():

                def logged(kind: str = kind, topic: str = topic) -> bool:
                    pubs[kind].publish(bad[kind])
                    return f"skipped a message on {topic}:" in dash.output()

                client.wait_for(logged, 60.0, f"the log line of a bad message on {topic}")

            # Afterwards: a valid status with hostile text, and a valid state; the page
            # must show both, the text as text. Sent until seen (a best-effort reader
            # may drop a message).
            status = {
                "state": "running",
                "law": "pd_gravity",
                "fault_reason": XSS,
                # long, but within MAX_STATUS_CHARS: shown clipped
                "last_rejection": "trajectory rejected: unknown joint " + XSS + "y" * 50_000,
                "commands": 12345,
            }
            shown = re.compile(rf"t = {MARK:.2f} s")

            def seen() -> str | None:
                pubs["status"].publish(String(data=json.dumps(status)))
                pubs["state"].publish(state(list(JOINTS), value=0.25, t=MARK))
                return next((t for t in markdown_texts(page.messages) if shown.search(t)), None)

            try:
                text = client.wait_for(seen, 60.0, "the valid status and state on the page")
            except AssertionError as exc:
                shown_last = "\n".join(t[:300] for t in markdown_texts(page.messages)[-8:])
                raise AssertionError(f"{exc}; the page shows last:\n{shown_last}") from None
        assert "running" in text and "commands 12345" in text, text
        assert re.search(r"(?<!\\)[<>{}\[\]]", text) is None, text  # no markup left unescaped
        assert "\\<img src\\=x onerror\\=window\\.pwned\\=1\\>" in text, text
        assert "\\*\\*bold\\*\\*" in text and "\\[link\\]\\(javascript\\:alert\\(1\\)\\)" in text
        assert len(text) < 3000, f"{len(text)} characters shown"

        assert dash.alive()
        assert_no_traceback(dash)
        out = dash.output()
        assert "]: reading /" not in out, out[-3000:]  # no bug reported by a reader
        assert "Warning" not in out, out[-3000:]
        for topic in topics.values():
            count = out.count(f"skipped a message on {topic}:")
            assert count == 1, f"{topic}: {count} log lines\n{out[-3000:]}"
