"""The UDP sockets a process holds, read from /proc (as the process's own network
namespace sees them), and the ports Fast DDS binds for a domain."""

from __future__ import annotations

import contextlib
import os
import socket
import struct
from pathlib import Path

#: Fast DDS's default port mapping: port base PB, domain gain DG, participant gain PG,
#: offsets d0 (discovery multicast) and d1 (discovery unicast)
_PB, _DG, _PG, _D0, _D1 = 7400, 250, 2, 0, 10
#: participant ids Fast DDS hands out with the default mapping
_PARTICIPANTS = range(120)


def discovery_multicast_port(domain: int) -> int:
    """The port a participant listens on for multicast discovery: bound only when its
    discovery reaches the network (``SUBNET``), not on ``LOCALHOST``."""
    return _PB + _DG * domain + _D0


def discovery_unicast_ports(domain: int) -> set[int]:
    """The ports a participant of ``domain`` listens on for unicast discovery (one per
    participant id): bound in every range but ``OFF``."""
    return {_PB + _DG * domain + _D1 + _PG * i for i in _PARTICIPANTS}


def socket_inodes(pid: int) -> set[str]:
    inodes = set()
    with contextlib.suppress(OSError):
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            with contextlib.suppress(OSError):
                target = os.readlink(fd)
                if target.startswith("socket:["):
                    inodes.add(target[8:-1])
    return inodes


def udp_sockets(pid: int) -> list[str]:
    """Local ``address:port`` of the UDP (IPv4) sockets ``pid`` holds."""
    inodes = socket_inodes(pid)
    found = []
    for line in Path(f"/proc/{pid}/net/udp").read_text().splitlines()[1:]:
        fields = line.split()
        if fields[9] in inodes:
            host, port = fields[1].split(":")
            addr = socket.inet_ntoa(struct.pack("<I", int(host, 16)))
            found.append(f"{addr}:{int(port, 16)}")
    return sorted(found)


def udp_ports(pid: int) -> set[int]:
    return {int(s.rsplit(":", 1)[1]) for s in udp_sockets(pid)}
