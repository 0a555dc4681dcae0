"""The command lines tests start the nodes with, all built by
:func:`jointctl_ros.ros.processes.node_command` (the one the product tools use)."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from jointctl_ros.paths import SOURCE_ROOT
from jointctl_ros.ros.processes import node_command
from test.support.names import HOME, JOINTS, Q0, URDF

# Two set-ups: the iiwa from explicit parameters (:func:`controller_cmd`,
# :func:`bridge_cmd`: a test that plays one side of the loop states what it relies on), and
# the whole lockstep loop from the shipped ``config/iiwa.yaml``
# (:func:`loop_controller_cmd`, :func:`loop_bridge_cmd`: the shipped numbers are what gets
# tested).

SHIPPED_PARAMS = SOURCE_ROOT / "config" / "iiwa.yaml"

#: a lockstep loop on a busy machine can stall for more than the shipped 0.5 s; the
#: restart after a stale spell resets the torque filter, which would blur what the
#: tests measure, so only a test about staleness sets a short one
STATE_TIMEOUT = 30.0

#: wall time the lockstep bridge waits for an answer before stepping anyway [s]. Long on
#: purpose: a miss steps with the previous command (one step of delay), which repeated
#: destabilises the stiff PD gains. On a loaded test machine answers can take well over
#: the shipped 0.1 s; with 2 s the tests see no misses, so runs repeat.
LOCKSTEP_TIMEOUT = 2.0

#: the whole-loop tests' speed limit (the bridge's max_real_time_factor): their recorders
#: read every state and controller_state in Python, and their pushes, cancels and second
#: goals are timed on the wall clock; beyond real time a busy machine starves the
#: readers and stretches those wall-clock spans in simulated time
LOOP_MAX_RTF = 1.0


def node_cmd(
    executable: str,
    params_file: str | Path | None = None,
    ros_args: Sequence[str] = (),
    **params: Any,
) -> list[str]:
    """``node_command`` with ``ros_args`` appended (remaps, log levels, raw ``-p``)."""
    return node_command(executable, params_file=params_file, params=params) + list(ros_args)


def controller_cmd(params_file: str | Path | None = None, **params: Any) -> list[str]:
    """The controller on the iiwa; ``params`` override (``state_timeout`` is 30 s)."""
    base: dict[str, Any] = {} if params_file else {"urdf_path": URDF, "joints": list(JOINTS)}
    base["state_timeout"] = STATE_TIMEOUT
    return node_cmd("controller", params_file, **{**base, **params})


def bridge_cmd(params_file: str | Path | None = None, **params: Any) -> list[str]:
    """The bridge on the iiwa starting at HOME; ``params`` override."""
    base: dict[str, Any] = {}
    if not params_file:
        base = {"urdf_path": URDF, "joints": list(JOINTS), "initial_positions": list(HOME)}
    return node_cmd("sim_bridge", params_file, **{**base, **params})


def loop_controller_cmd(law: str, **params: Any) -> list[str]:
    """The controller from the shipped file running ``law``, every cycle on
    ``~/controller_state`` (the whole-loop tests read each one)."""
    return controller_cmd(SHIPPED_PARAMS, law=law, state_decimation=1, **params)


def loop_bridge_cmd(**params: Any) -> list[str]:
    """The bridge from the shipped file starting at Q0, lockstep with long answer waits
    unless ``params`` say otherwise."""
    base: dict[str, Any] = {
        "mode": "lockstep",
        "initial_positions": list(Q0),
        "lockstep_timeout": LOCKSTEP_TIMEOUT,
        "command_timeout": 2 * LOCKSTEP_TIMEOUT,
        "max_real_time_factor": LOOP_MAX_RTF,
    }
    return bridge_cmd(SHIPPED_PARAMS, **{**base, **params})


def python_module_cmd(module: str, *args: str) -> list[str]:
    """``python -m module args`` with this interpreter (processes that are no node of
    this package, such as the integrator driver)."""
    return [sys.executable, "-m", module, *args]
