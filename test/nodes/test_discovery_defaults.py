"""Nodes started by hand keep DDS discovery on this machine; a range the user chose wins."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence

from jointctl_ros.paths import SOURCE_ROOT
from jointctl_ros.ros.discovery import RANGE_ENV
from jointctl_ros.ros.processes import NodeProcess, node_command, ros_env
from test.support.commands import bridge_cmd, controller_cmd
from test.support.processes import wait_output
from test.support.sockets import discovery_multicast_port, discovery_unicast_ports, udp_ports

# What each process really used is read from the sockets its DDS participant bound: with
# discovery on the network (``SUBNET``) Fast DDS listens on the domain's multicast discovery
# port, with ``LOCALHOST`` it does not; its unicast discovery port shows the participant
# exists in both. The user's own ``SUBNET`` is tried inside a network namespace that has
# only a loopback interface, so none of its multicast can leave the machine (``unshare
# --net``: root, as the loopback capture test needs).

#: each node's first log line after its node (and so its DDS participant) exists
NODES = {
    "controller": (controller_cmd(), "controlling"),
    "sim_bridge": (bridge_cmd(), "simulating"),
    "dashboard": (node_command("dashboard", params={"port": 0}), "dashboard at"),
}
#: a shell inside a new network namespace whose only interface is loopback
ISOLATED = ["unshare", "--net", "sh", "-c", 'ip link set lo up && exec "$@"', "sh"]


@contextlib.contextmanager
def started(
    cmd: Sequence[str], domain: int, name: str, discovery: str | None
) -> Iterator[NodeProcess]:
    """``cmd`` run as a user would: ``ROS_AUTOMATIC_DISCOVERY_RANGE`` only if given."""
    env = ros_env(domain)
    del env[RANGE_ENV]
    if discovery is not None:
        env[RANGE_ENV] = discovery
    proc = NodeProcess(cmd, env, name, cwd=SOURCE_ROOT)
    try:
        yield proc
    except BaseException:
        proc.stop()
        print(f"----- output of {name} -----\n{proc.output()}")
        raise
    proc.stop()


def discovery_ports(proc: NodeProcess, domain: int) -> tuple[bool, bool]:
    """(listens for unicast discovery, listens for multicast discovery)."""
    ports = udp_ports(proc.pid)
    return bool(ports & discovery_unicast_ports(domain)), discovery_multicast_port(domain) in ports


def test_nodes_started_directly_discover_on_loopback_only(ros_domain: int) -> None:
    with contextlib.ExitStack() as stack:
        procs = {
            name: stack.enter_context(started(cmd, ros_domain, name, None))
            for name, (cmd, _line) in NODES.items()
        }
        for name, proc in procs.items():
            wait_output(proc, NODES[name][1], 90.0)
            unicast, multicast = discovery_ports(proc, ros_domain)
            assert unicast, f"{name}: no DDS participant in domain {ros_domain}: {proc.pid}"
            assert not multicast, (
                f"{name} started without {RANGE_ENV} listens for multicast discovery on "
                f"port {discovery_multicast_port(ros_domain)}: its discovery reaches the network"
            )


def test_a_discovery_range_the_user_set_is_kept(ros_domain: int) -> None:
    cmd, line = NODES["dashboard"]
    with started([*ISOLATED, *cmd], ros_domain, "dashboard", "SUBNET") as proc:
        wait_output(proc, line, 90.0)
        unicast, multicast = discovery_ports(proc, ros_domain)
        assert unicast, proc.output()
        assert multicast, f"the user's {RANGE_ENV}=SUBNET was replaced: no multicast discovery"
