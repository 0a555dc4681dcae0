"""DDS traffic stays on this machine: while a bridge + controller pair runs, no RTPS
packet leaves or arrives on any non-loopback interface."""

from __future__ import annotations

import contextlib
import fcntl
import os
import secrets
import socket
import struct
import threading
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from jointctl_ros.harness.netlab import Capture, Datagram, rtps_domain
from test.support.client import RosClient
from test.support.commands import bridge_cmd, controller_cmd
from test.support.processes import managed
from test.support.recorder import record_topics
from test.support.sockets import socket_inodes, udp_sockets

SIOCGIFADDR = 0x8915
PROBE_GROUP, PROBE_PORT = "239.255.77.77", 9  # organisation-local multicast, discard port


def interfaces_up() -> list[str]:
    """Non-loopback interfaces whose link is up."""
    names = []
    for path in sorted(Path("/sys/class/net").iterdir()):
        if path.name == "lo":
            continue
        flags = int((path / "flags").read_text(), 16)
        if flags & 0x1:  # IFF_UP
            names.append(path.name)
    return names


def ipv4_address(ifname: str) -> str | None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            packed = fcntl.ioctl(s.fileno(), SIOCGIFADDR, struct.pack("256s", ifname.encode()))
        except OSError:
            return None
    return socket.inet_ntoa(packed[20:24])


@dataclass
class Sniffer:
    """Every RTPS datagram on one interface (netlab's capture), judged for this test."""

    ifname: str
    probe: bytes
    rtps: list[str] = field(default_factory=list)  # "in|out dst:port domain d"
    foreign: list[str] = field(default_factory=list)
    probe_seen: bool = False

    def __post_init__(self) -> None:
        try:
            self.capture = Capture(self.ifname, on_rtps=self._on_rtps)
        except PermissionError:
            pytest.fail(
                "test_loopback needs raw sockets (root or CAP_NET_RAW) to watch the network "
                f"interfaces; run it with those privileges (uid {os.getuid()})"
            )

    @property
    def frames(self) -> int:
        return self.capture.frames

    def _on_rtps(self, datagram: Datagram, outgoing: bool) -> None:
        _src, sport, dst, port, payload = datagram
        if self.probe in payload:
            self.probe_seen = True
            return
        what = f"{'out' if outgoing else 'in'} {dst}:{port} (domain {rtps_domain(port)})"
        owner = port_owner(sport) if outgoing else None
        if owner is not None and not in_session(owner):
            # Sent by a process outside this test session (another user of a shared
            # machine): not ours to judge, but shown.
            self.foreign.append(f"{what} from pid {owner} {command_line(owner)}")
        else:
            self.rtps.append(f"{what} from pid {owner}")

    def close(self) -> None:
        self.capture.close()


def send_probe(ifname: str, address: str, probe: bytes) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
        s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 0)
        s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(address))
        with contextlib.suppress(OSError):  # SO_BINDTODEVICE: also root only
            s.setsockopt(socket.SOL_SOCKET, socket.SO_BINDTODEVICE, ifname.encode())
        s.sendto(b"RTPS" + probe, (PROBE_GROUP, PROBE_PORT))


def port_owner(port: int) -> int | None:
    """The pid holding the UDP socket bound to local ``port`` (IPv4 or IPv6), if any."""
    inodes = set()
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            if int(fields[1].rsplit(":", 1)[1], 16) == port:
                inodes.add(fields[9])
    if not inodes:
        return None
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit() and socket_inodes(int(proc.name)) & inodes:
            return int(proc.name)
    return None


def in_session(pid: int) -> bool:
    """True if ``pid`` descends from this pytest session (the xdist controller when run
    with -n, else this process): then its traffic is the tests' own."""
    root = os.getppid() if os.environ.get("PYTEST_XDIST_WORKER") else os.getpid()
    while pid > 1:
        if pid == root:
            return True
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            return False
        pid = int(stat.rsplit(")", 1)[1].split()[1])
    return False


def command_line(pid: int) -> str:
    with contextlib.suppress(OSError):
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()[:120]
    return "?"


def test_dds_traffic_stays_on_loopback(ros_domain: int) -> None:
    """Raw ``AF_PACKET`` sockets (pure Python, needs root or CAP_NET_RAW: the test FAILS, it
    does not skip, without them) capture every frame on every interface that is up except
    ``lo``. A positive control proves the capture works: the test sends one UDP datagram
    whose payload starts with b"RTPS" out of each such interface (to a multicast group, TTL
    1, on the discard port 9, so no DDS participant receives it) and requires the sniffer to
    see it, while it must see no other RTPS datagram. An outgoing datagram whose socket
    belongs to a process outside this pytest session (someone else's ROS program on a shared
    machine) is printed but not held against the test.
    """
    assert os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST"
    names = interfaces_up()
    probe = secrets.token_bytes(12)
    sniffers = [Sniffer(name, probe) for name in names]
    try:
        with (
            managed(bridge_cmd(), ros_domain, "bridge") as bridge,
            managed(controller_cmd(), ros_domain, "controller") as ctl,
            RosClient(ros_domain) as client,
        ):
            rec = record_topics(client).listen_commands().listen_status()
            rec.wait_status(lambda s: s["state"] == "running", 60.0, "running")
            rec.wait_commands(len(rec.commands) + 500, 60.0)  # seconds of DDS traffic
            sockets = {"bridge": udp_sockets(bridge.pid), "controller": udp_sockets(ctl.pid)}
        probed = []
        for sniffer in sniffers:
            address = ipv4_address(sniffer.ifname)
            if address is not None:
                send_probe(sniffer.ifname, address, probe)
                probed.append(sniffer)
        for sniffer in probed:
            pause = threading.Event()
            for _ in range(50):  # the probe is on the wire within ms
                if sniffer.probe_seen:
                    break
                pause.wait(0.02)
    finally:
        for sniffer in sniffers:
            sniffer.close()
    print(f"\ninterfaces watched: {names}; UDP sockets: {sockets}")
    for sniffer in sniffers:
        print(
            f"  {sniffer.ifname}: {sniffer.frames} frames, {len(sniffer.rtps)} RTPS, "
            f"probe {'seen' if sniffer.probe_seen else 'not sent/seen'}"
        )
        for line in sorted(set(sniffer.foreign)):
            print(f"    NOT FROM THIS TEST SESSION: {line}")
    for sniffer in probed:
        assert sniffer.probe_seen, f"the capture on {sniffer.ifname} missed its own probe"
    leaks = {s.ifname: s.rtps[:3] for s in sniffers if s.rtps}
    assert not leaks, f"RTPS traffic on non-loopback interfaces: {leaks}"
