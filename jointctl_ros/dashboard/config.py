"""The dashboard's parameters: the declaration table and the check of the declared values."""

from __future__ import annotations

import math
import socket
from typing import Any

from jointctl_ros.core.exceptions import ConfigError
from jointctl_ros.core.param_types import ParamSpec, typed

MAX_UPDATE_RATE = 30.0  # [Hz] browsers gain nothing from more; each update costs CPU

PARAMETERS: dict[str, ParamSpec] = {
    "host": ParamSpec(
        "127.0.0.1",
        "str",
        "Address the page is served on, not empty. Anything but loopback opens it to "
        "other machines: whoever reaches the page can move the arm.",
    ),
    "port": ParamSpec(
        8080,
        "int",
        "TCP port of the page, in 0..65535 (0: any free port); a port in use on host is "
        "refused at start rather than silently moved.",
    ),
    "allowed_hosts": ParamSpec(
        [],
        "str_list",
        "Further names (or addresses) the page may be reached under, without the port: "
        "requests whose Host header names neither these, loopback nor host are refused.",
    ),
    "read_only": ParamSpec(
        False,
        "bool",
        "Show everything, drive nothing: no publisher, service client or parameter "
        "request to the robot is made, and every control is refused.",
    ),
    "min_goal_duration": ParamSpec(
        0.1, "float", "Shortest duration of a goal sent from the page [s], finite, > 0."
    ),
    "max_goal_duration": ParamSpec(
        60.0,
        "float",
        "Longest duration of a goal sent from the page [s], finite, >= min_goal_duration.",
    ),
    "max_push_force": ParamSpec(100.0, "float", "Largest |force| of a push [N], finite, > 0."),
    "max_push_duration": ParamSpec(
        10.0, "float", "Longest push [s of simulated time], finite, > 0."
    ),
    "controller": ParamSpec(
        "/joint_space_controller", "str", "The controller node's name ('/' added in front)."
    ),
    "bridge": ParamSpec(
        "/sim_bridge", "str", "The bridge (or driver) node's name ('/' added in front)."
    ),
    "urdf_path": ParamSpec(
        "",
        "str",
        "URDF file or robot name, for the meshes when robot_description is not published; "
        "its folder is also searched for relative mesh names.",
    ),
    "update_rate": ParamSpec(
        30.0, "float", f"Page updates per second [Hz], in (0, {MAX_UPDATE_RATE:g}]."
    ),
    "plot_window": ParamSpec(
        10.0, "float", "Plotted history [s of the robot's time], finite, > 0."
    ),
    "plot_points": ParamSpec(400, "int", "Points per plotted history after decimation, >= 10."),
}


def validate(values: dict[str, Any]) -> dict[str, Any]:
    """The declared values, checked; ConfigError naming the parameter otherwise."""
    out = {name: typed(name, values[name], spec.kind) for name, spec in PARAMETERS.items()}
    if not out["host"].strip():
        raise ConfigError("host", out["host"], "must be an address to listen on")
    if not 0 <= out["port"] <= 65535:
        raise ConfigError("port", out["port"], "must be in 0..65535")
    if not (0 < out["update_rate"] <= MAX_UPDATE_RATE):
        raise ConfigError("update_rate", out["update_rate"], f"must be in (0, {MAX_UPDATE_RATE:g}]")
    if not (math.isfinite(out["plot_window"]) and out["plot_window"] > 0):
        raise ConfigError("plot_window", out["plot_window"], "must be > 0 s")
    if out["plot_points"] < 10:
        raise ConfigError("plot_points", out["plot_points"], "must be >= 10")
    for name in ("min_goal_duration", "max_push_force", "max_push_duration"):
        if not (math.isfinite(out[name]) and out[name] > 0):
            raise ConfigError(name, out[name], "must be a finite number > 0")
    if not (
        math.isfinite(out["max_goal_duration"])
        and out["max_goal_duration"] >= out["min_goal_duration"]
    ):
        raise ConfigError(
            "max_goal_duration", out["max_goal_duration"], "must be finite and >= min_goal_duration"
        )
    if out["port"] and not port_free(out["host"], out["port"]):
        # viser would silently take the next free port; the URL printed would be wrong.
        raise ConfigError("port", out["port"], f"must be free on {out['host']} (it is in use)")
    for name in ("controller", "bridge"):
        if not out[name].startswith("/"):
            out[name] = "/" + out[name]
    return out


def port_free(host: str, port: int) -> bool:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError:
            return False
    return True
