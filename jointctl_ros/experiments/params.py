"""Parameters of the two nodes an experiment starts, from a config file plus overrides."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from jointctl_ros.core import robot_params, robots
from jointctl_ros.core.exceptions import ConfigError, ModelError
from jointctl_ros.core.laws import LAWS

BRIDGE = "sim_bridge"
CONTROLLER = "joint_space_controller"

#: controller settings every experiment needs, whatever the config file says:
#: the safety layer must not shape the responses under test (the effort clamp stays).
MEASUREMENT_CONTROLLER_PARAMS: dict[str, Any] = {
    "max_torque_rate": 1.0e9,  # [Nm/s] a step response must not be rate-limited
    "max_tracking_error": 100.0,  # [rad] steps of 0.3 rad must not trip a fault
    "state_timeout": 30.0,  # [s] wall; a slow, loaded machine must not go stale
    "state_decimation": 1,  # one controller_state per command: full-rate records
    "qos_best_effort": False,
}
MEASUREMENT_BRIDGE_PARAMS: dict[str, Any] = {
    "mode": "lockstep",
    "time_step": 0.001,
    "gui": False,
    "qos_best_effort": False,
    # A loaded 2-core machine may need longer than the default for one answer; a miss
    # would step with a stale command and spoil the determinism.
    "lockstep_timeout": 1.0,
    "command_timeout": 5.0,
    # The recorder takes every state, controller_state and Lyapunov sample in Python on
    # one executor; at half real time it keeps up on a loaded 2-core machine, while an
    # unlimited loop (~1.5x real time) outruns it and samples are lost.
    "max_real_time_factor": 0.5,
}


@dataclass(frozen=True)
class NodeParams:
    """Parameters of the bridge and of the controller, as plain dicts.

    The robot's YAML (``config/iiwa.yaml``, ``config/panda.yaml`` or ``--config PATH``)
    holds a ``sim_bridge:`` and a ``joint_space_controller:`` section; an experiment takes
    both, forces what determinism and clean measurements need (lockstep, no rate limit, no
    tracking-fault trip, one controller_state per command) and writes one merged params file
    per session.
    """

    bridge: dict[str, Any] = field(default_factory=dict)
    controller: dict[str, Any] = field(default_factory=dict)

    def with_bridge(self, **values: Any) -> NodeParams:
        return NodeParams({**self.bridge, **values}, dict(self.controller))

    def with_controller(self, **values: Any) -> NodeParams:
        return NodeParams(dict(self.bridge), {**self.controller, **values})

    def write(self, path: str | Path) -> Path:
        """A ROS 2 params file with both nodes' sections."""
        doc = {
            BRIDGE: {"ros__parameters": _plain(self.bridge)},
            CONTROLLER: {"ros__parameters": _plain(self.controller)},
        }
        out = Path(path)
        out.write_text(yaml.safe_dump(doc, sort_keys=True))
        return out


def _plain(values: Mapping[str, Any]) -> dict[str, Any]:
    """numpy scalars/arrays -> Python floats and lists (yaml.safe_dump needs them)."""
    out: dict[str, Any] = {}
    for key, value in values.items():
        if hasattr(value, "tolist"):
            value = value.tolist()
        if isinstance(value, tuple):
            value = list(value)
        if isinstance(value, list):
            value = [
                float(v) if isinstance(v, int | float) and not isinstance(v, bool) else v
                for v in value
            ]
        out[key] = value
    return out


def load_params(robot: str, config: str | Path | None = None) -> NodeParams:
    """Both nodes' parameters for ``robot``, measurement settings applied.

    Without a config file the robot record's params file is read; a record that names
    none gives the parameters derived from it (:func:`robot_params.node_params`).
    """
    try:
        record = robots.robot(robot)
    except ModelError as exc:
        raise ConfigError("--robot", robot, str(exc)) from None
    path: Path | None = record.params
    if config is not None:
        path = Path(config)
        if not path.is_file():
            raise ConfigError("--config", str(config), "must be an existing params YAML file")
    if path is not None:
        try:
            doc = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as exc:
            raise ConfigError("--config", str(path), f"must be valid YAML ({exc})") from None
        if not isinstance(doc, dict):
            raise ConfigError("--config", str(path), "must map node names to sections")
        bridge = dict((doc.get(BRIDGE) or {}).get("ros__parameters") or {})
        controller = dict((doc.get(CONTROLLER) or {}).get("ros__parameters") or {})
    else:
        bridge, controller = robot_params.node_params(record)
    bridge.setdefault("urdf_path", record.name)
    bridge.setdefault("joints", list(record.joints))
    controller.setdefault("urdf_path", record.name)
    controller.setdefault("joints", list(bridge["joints"]))
    bridge.update(MEASUREMENT_BRIDGE_PARAMS)
    controller.update(MEASUREMENT_CONTROLLER_PARAMS)
    return NodeParams(bridge, controller)


def gain_parameter_names() -> set[str]:
    """Every ``<law>.<gain>`` parameter the controller declares."""
    return {f"{law}.{gain}" for law, cls in LAWS.items() for gain in cls.parameters}


def parse_overrides(items: Iterable[str]) -> dict[str, Any]:
    """``["inverse_dynamics.omega=15", ...]`` -> {"inverse_dynamics.omega": 15.0, ...}.

    Values are YAML (a number or a list). Only gain parameters can be overridden: the
    scenarios choose the rest.
    """
    known = gain_parameter_names()
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or not text.strip():
            raise ConfigError("--set", item, "must look like law.gain=value")
        if name not in known:
            raise ConfigError(
                "--set", item, f"names an unknown gain; known: {', '.join(sorted(known))}"
            )
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            raise ConfigError(
                "--set", item, "value must be a number or a list of numbers"
            ) from None
        values = value if isinstance(value, list) else [value]
        if not values or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0
            for v in values
        ):
            raise ConfigError("--set", item, "value must be a positive number or a list of them")
        out[name] = [float(v) for v in value] if isinstance(value, list) else float(value)
    return out


def law_gains(params: Mapping[str, Any], law: str) -> dict[str, Any]:
    """The ``<law>.<gain>`` entries of a flat parameter dict, keyed by gain."""
    prefix = f"{law}."
    return {k[len(prefix) :]: v for k, v in params.items() if k.startswith(prefix)}
