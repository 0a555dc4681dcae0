"""Two test "hosts" on one machine: network namespaces joined by one private link."""

# ROS-free; needs root (namespaces, TAP devices, nftables, raw sockets). A :class:`Netlab`
# creates namespaces ``<prefix>a`` and ``<prefix>b`` and joins them by an interface named
# ``link0`` on each side, with the addresses ``10.213.0.1/30`` and ``10.213.0.2/30``.
# Nothing else is configured: no default route, no address outside that /30 except a
# multicast route onto ``link0`` (DDS discovery), so a packet can only go to the other
# namespace. The link is either
#
# * ``"tap"`` (default): a TAP device in each namespace and one forwarding process (``python
#   -m jointctl_ros.harness.netlab forward``) that copies Ethernet frames between them after a
#   configurable one-way delay and jitter. The kernel here has no ``sch_netem``, so this is
#   the delay line; its zero-delay setting is the baseline of the delay rows, which makes
#   its own cost part of the measurement. Frames keep their order: with jitter each frame
#   gets delay + U(−jitter, +jitter), but never leaves before the frame ahead of it (a FIFO,
#   like one switched cable; ``tc netem`` would reorder instead).
# * ``"veth"``: a kernel veth pair, for comparison (no delay line, so no delay).
#
# Loss and partition are nftables rules on the ingress of ``link0`` in both namespaces, so
# each direction loses independently (``numgen random mod 10000 < N drop``; a partition
# drops every IP packet). Dropping on ingress, not egress, keeps the sender unaware, as on a
# wire: an egress drop makes ``sendto`` fail with EPERM. Everything is removed on exit and
# on failure; a run's prefix holds its pid, so a later run removes what a crashed run left
# behind (:func:`remove_leftovers`).

from __future__ import annotations

import argparse
import collections
import contextlib
import ctypes
import fcntl
import json
import os
import random
import secrets
import select
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from array import array
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from jointctl_ros.ros.processes import Started

PREFIX = "jcn"
LINK = "link0"
SUBNET = "10.213.0"
ADDRESS = {"a": f"{SUBNET}.1", "b": f"{SUBNET}.2"}
NETNS_DIR = Path("/run/netns")
NFT_TABLE = "netlab"
#: resolution of the loss rule: percent with two decimals
LOSS_SCALE = 10000

CLONE_NEWNET = 0x40000000
TUNSETIFF = 0x400454CA
IFF_TAP = 0x0002
IFF_NO_PI = 0x1000
ETH_P_ALL = 0x0003


class NetlabError(RuntimeError):
    """A network set-up step failed; the message names the command and its output."""


def missing_requirements() -> list[str]:
    """Why this machine cannot host a netlab (empty when it can)."""
    problems = []
    if os.geteuid() != 0:
        problems.append(f"root is needed for network namespaces (uid {os.geteuid()})")
    for tool in ("ip", "nft"):
        if not any(
            Path(d, tool).is_file()
            for d in [*os.environ.get("PATH", "").split(":"), "/usr/sbin", "/sbin"]
        ):
            problems.append(
                f"the '{tool}' command is missing (Debian: apt-get install iproute2 nftables)"
            )
    if not Path("/dev/net/tun").exists():
        problems.append("/dev/net/tun is missing (no TUN/TAP support)")
    return problems


def run(cmd: Sequence[str], stdin: str | None = None) -> str:
    """Run a set-up command; its stdout, or NetlabError with its output."""
    result = subprocess.run(list(cmd), input=stdin, capture_output=True, text=True, timeout=20)
    if result.returncode != 0:
        raise NetlabError(f"{' '.join(cmd)}: exit {result.returncode}: {result.stderr.strip()}")
    return result.stdout


def in_netns(ns: str, cmd: Sequence[str]) -> list[str]:
    """``cmd`` run inside namespace ``ns``."""
    return ["ip", "netns", "exec", ns, *cmd]


# ---------------------------------------------------------------------- namespaces
_libc = ctypes.CDLL(None, use_errno=True)


def _setns(fd: int) -> None:
    if _libc.setns(fd, CLONE_NEWNET) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"setns: {os.strerror(err)}")


@contextlib.contextmanager
def entered(ns: str | None) -> Iterator[None]:
    """Run the block with the calling *thread* in namespace ``ns`` (None: stay).

    Sockets and TAP devices opened inside keep that namespace after the block; other
    threads are not affected (setns acts on the calling thread only).
    """
    if ns is None:
        yield
        return
    home = os.open("/proc/thread-self/ns/net", os.O_RDONLY)
    target = os.open(NETNS_DIR / ns, os.O_RDONLY)
    try:
        _setns(target)
        try:
            yield
        finally:
            _setns(home)
    finally:
        os.close(target)
        os.close(home)


def netns_socket(ns: str | None, family: int, kind: int, proto: int = 0) -> socket.socket:
    """A socket that lives in namespace ``ns``."""
    with entered(ns):
        return socket.socket(family, kind, proto)


def namespaces() -> list[str]:
    return sorted(p.name for p in NETNS_DIR.iterdir()) if NETNS_DIR.is_dir() else []


def interfaces(ns: str | None) -> list[str]:
    """Names of the interfaces of namespace ``ns`` (None: this process's namespace)."""
    cmd = ["ip", "-j", "link", "show"]
    out = run(cmd if ns is None else ["ip", "-n", ns, "-j", "link", "show"])
    return [entry["ifname"] for entry in json.loads(out or "[]")]


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def kill_processes_in(ns: str) -> None:
    """SIGKILL whatever still runs in ``ns`` (only this lab's own processes can be there)."""
    with contextlib.suppress(NetlabError):
        for pid in run(["ip", "netns", "pids", ns]).split():
            with contextlib.suppress(ProcessLookupError):
                os.kill(int(pid), signal.SIGKILL)


def remove_leftovers() -> list[str]:
    """Delete namespaces of earlier runs whose process is gone (a crashed run); their
    interfaces and nft tables go with them. Returns the names removed."""
    removed = []
    for ns in namespaces():
        if not ns.startswith(PREFIX):
            continue
        owner = ns[len(PREFIX) :].split("x", 1)[0]
        if owner.isdigit() and not _pid_alive(int(owner)):
            kill_processes_in(ns)
            with contextlib.suppress(NetlabError):
                run(["ip", "netns", "del", ns])
            removed.append(ns)
    return removed


# ---------------------------------------------------------------------- the lab
@dataclass
class Netlab(Started):
    """Two namespaces and the link between them; use as a context manager."""

    link: str = "tap"
    delay: float = 0.0  # [s] one way
    jitter: float = 0.0  # [s]
    prefix: str = field(default_factory=lambda: f"{PREFIX}{os.getpid()}x{secrets.token_hex(2)}")
    forwarder: subprocess.Popen[str] | None = None
    workdir: Path | None = None
    #: the delay line's figures at exit (see :meth:`DelayLine.stats`)
    final_stats: dict[str, Any] = field(default_factory=dict)

    @property
    def ns_a(self) -> str:
        return f"{self.prefix}a"

    @property
    def ns_b(self) -> str:
        return f"{self.prefix}b"

    @property
    def control_file(self) -> Path:
        assert self.workdir is not None
        return self.workdir / "delay.json"

    @property
    def stats_file(self) -> Path:
        assert self.workdir is not None
        return self.workdir / "forwarder.json"

    def start(self) -> None:
        if self.link not in ("tap", "veth"):
            raise ValueError(f"link must be 'tap' or 'veth' (got {self.link!r})")
        remove_leftovers()
        self.workdir = Path(tempfile.mkdtemp(prefix=f"{self.prefix}-"))
        for ns in (self.ns_a, self.ns_b):
            run(["ip", "netns", "add", ns])
            run(["ip", "-n", ns, "link", "set", "lo", "up"])
        if self.link == "veth":
            run(
                [
                    *("ip", "link", "add", LINK, "netns", self.ns_a, "type", "veth"),
                    *("peer", "name", LINK, "netns", self.ns_b),
                ]
            )
        else:
            self._start_forwarder()
        for side, ns in (("a", self.ns_a), ("b", self.ns_b)):
            run(["ip", "-n", ns, "addr", "add", f"{ADDRESS[side]}/30", "dev", LINK])
            run(["ip", "-n", ns, "link", "set", LINK, "up"])
            # Multicast (DDS discovery) has no route without one; this one only reaches
            # the link, like the connected /30 route.
            run(["ip", "-n", ns, "route", "add", "224.0.0.0/4", "dev", LINK])
            run(in_netns(ns, ["nft", "-f", "-"]), stdin=_NFT_TABLE)

    def _start_forwarder(self) -> None:
        self.control_file.write_text(json.dumps({"delay": self.delay, "jitter": self.jitter}))
        cmd = [sys.executable, "-m", "jointctl_ros.harness.netlab", "forward"]
        cmd += ["--ns", self.ns_a, self.ns_b, "--control", str(self.control_file)]
        cmd += ["--stats", str(self.stats_file)]
        with open(self.workdir / "forwarder.log", "w") as log:  # type: ignore[operator]
            self.forwarder = subprocess.Popen(
                cmd, stdout=subprocess.PIPE, stderr=log, text=True, start_new_session=True
            )
        assert self.forwarder.stdout is not None
        line = self.forwarder.stdout.readline()  # "ready" once both TAP devices exist
        if line.strip() != "ready":
            self.forwarder.wait(5)
            output = (self.workdir / "forwarder.log").read_text()  # type: ignore[operator]
            raise NetlabError(f"the delay line did not start: {line}{output}".strip())

    # ------------------------------------------------------------ impairments
    def set_delay(self, delay: float, jitter: float = 0.0) -> None:
        """One-way delay and jitter [s] of the delay line, from now on (both directions)."""
        set_delay(self.describe(), delay, jitter)

    def set_loss(self, percent: float) -> None:
        set_loss(self.describe(), percent)

    def partition(self) -> None:
        partition(self.describe())

    def heal(self) -> None:
        heal(self.describe())

    def describe(self) -> dict[str, Any]:
        """What a process in one of the namespaces needs to change the link."""
        return {
            "ns_a": self.ns_a,
            "ns_b": self.ns_b,
            "link": self.link,
            "forwarder_pid": self.forwarder.pid if self.forwarder else None,
            "control_file": str(self.control_file) if self.workdir else None,
        }

    def check(self) -> None:
        """NetlabError if the delay line has died (the link is gone with it)."""
        if self.forwarder is not None and self.forwarder.poll() is not None:
            log = (self.workdir / "forwarder.log").read_text()  # type: ignore[operator]
            raise NetlabError(f"the delay line exited ({self.forwarder.returncode}): {log}")

    def forwarder_stats(self) -> dict[str, Any]:
        """The delay line's own figures (asks the running forwarder for a fresh copy)."""
        if self.forwarder is None or self.forwarder.poll() is not None:
            return _read_json(self.stats_file) if self.workdir else {}
        before = self.stats_file.stat().st_mtime_ns if self.stats_file.exists() else 0
        os.kill(self.forwarder.pid, signal.SIGUSR1)
        deadline = time.monotonic() + 5.0
        pause = threading.Event()
        while time.monotonic() < deadline:
            if self.stats_file.exists() and self.stats_file.stat().st_mtime_ns != before:
                return _read_json(self.stats_file)
            pause.wait(0.02)
        return {}

    def close(self) -> None:
        """Stop the forwarder and anything left in the namespaces; delete them."""
        for ns in (self.ns_a, self.ns_b):
            if ns in namespaces():
                kill_processes_in(ns)
        if self.forwarder is not None and self.forwarder.poll() is None:
            self.forwarder.send_signal(signal.SIGTERM)
            try:
                self.forwarder.wait(5)
            except subprocess.TimeoutExpired:
                self.forwarder.kill()
                self.forwarder.wait(5)
        if self.forwarder is not None and self.forwarder.stdout is not None:
            self.forwarder.stdout.close()
        for ns in (self.ns_a, self.ns_b):
            if ns in namespaces():
                with contextlib.suppress(NetlabError):
                    run(["ip", "netns", "del", ns])
        if self.workdir is not None and self.workdir.is_dir():
            self.final_stats = _read_json(self.stats_file)
            shutil.rmtree(self.workdir, ignore_errors=True)


_NFT_TABLE = f"""
table inet {NFT_TABLE} {{
  chain input {{ type filter hook input priority 0; policy accept; }}
}}
"""
_FLUSH = f"flush chain inet {NFT_TABLE} input\n"


def _ingress_rules(lab: dict[str, Any], rule: str) -> None:
    """Replace the ingress rule of ``link0`` in both namespaces ("" removes it)."""
    for ns in (lab["ns_a"], lab["ns_b"]):
        rules = _FLUSH + (
            f'add rule inet {NFT_TABLE} input iifname "{LINK}" {rule}\n' if rule else ""
        )
        run(in_netns(ns, ["nft", "-f", "-"]), stdin=rules)


def set_loss(lab: dict[str, Any], percent: float) -> None:
    """Drop ``percent`` % of the IP packets arriving over ``link0``, on each side, so
    each direction loses ``percent`` % independently (replaces a partition)."""
    if not 0.0 <= percent <= 100.0:
        raise ValueError(f"loss must be in [0, 100] % (got {percent})")
    threshold = round(percent * LOSS_SCALE / 100)
    _ingress_rules(lab, f"numgen random mod {LOSS_SCALE} < {threshold} drop" if threshold else "")


def partition(lab: dict[str, Any]) -> None:
    """Drop every IP packet arriving over ``link0``, both sides."""
    _ingress_rules(lab, "drop")


def heal(lab: dict[str, Any]) -> None:
    """Remove the loss or partition rules."""
    _ingress_rules(lab, "")


def set_delay(lab: dict[str, Any], delay: float, jitter: float = 0.0) -> None:
    """Change the delay line of a lab given by :meth:`Netlab.describe` (any process)."""
    if delay < 0 or jitter < 0:
        raise ValueError(f"delay and jitter must be >= 0 (got {delay}, {jitter})")
    if lab.get("forwarder_pid") is None:
        if delay or jitter:
            raise NetlabError(f"a {lab.get('link')} link has no delay line")
        return
    path = Path(lab["control_file"])
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"delay": delay, "jitter": jitter}))
    tmp.replace(path)
    os.kill(int(lab["forwarder_pid"]), signal.SIGHUP)


def _read_json(path: Path) -> dict[str, Any]:
    with contextlib.suppress(OSError, ValueError):
        return dict(json.loads(path.read_text()))
    return {}


# ---------------------------------------------------------------------- DDS on the link
def fastdds_profile(address: str) -> str:
    """A Fast DDS (2.14) profile: UDPv4 on the interface holding ``address`` only, no
    shared memory (two hosts share none; the builtin transports would add it)."""
    return f"""<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>link_only</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList><address>{address}</address></interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="link_only" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>link_only</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
"""


def dds_env(lab: Netlab, side: str) -> dict[str, str]:
    """Environment of a DDS process on host ``side`` ("a" or "b"): discovery on the
    subnet (multicast on the link, the only interface besides lo), the profile above."""
    assert lab.workdir is not None
    path = lab.workdir / f"fastdds_{side}.xml"
    if not path.exists():
        path.write_text(fastdds_profile(ADDRESS[side]))
    return {
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
        "ROS_STATIC_PEERS": "",
        "FASTRTPS_DEFAULT_PROFILES_FILE": str(path),
        "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
    }


# ---------------------------------------------------------------------- the delay line
def open_tap(ns: str, name: str = LINK) -> int:
    """A TAP device ``name`` in namespace ``ns``; it exists while the fd is open."""
    with entered(ns):
        fd = os.open("/dev/net/tun", os.O_RDWR | os.O_NONBLOCK)
    fcntl.ioctl(fd, TUNSETIFF, struct.pack("16sH", name.encode(), IFF_TAP | IFF_NO_PI))
    return fd


class DelayLine:
    """Copies frames between two TAP fds after ``delay`` ± ``jitter`` [s], in order.

    Single-threaded: one ``select`` with a microsecond timeout waits for the next frame
    or the next due time. ``lateness`` holds how much later than due each frame left
    (the forwarder's own cost at zero delay).
    """

    def __init__(self, fd_a: int, fd_b: int, delay: float = 0.0, jitter: float = 0.0) -> None:
        self.fds = (fd_a, fd_b)
        self.delay = delay
        self.jitter = jitter
        self.queues: tuple[collections.deque[tuple[float, bytes]], ...] = (
            collections.deque(),
            collections.deque(),
        )
        self.last_due = [0.0, 0.0]
        self.frames = [0, 0]
        self.dropped = 0  # a full TAP queue on the far side
        self.lateness = array("d")
        self.rng = random.Random()
        self.running = True
        self.realtime = False

    def _due(self, side: int, now: float) -> float:
        due = now + self.delay
        if self.jitter > 0:
            due += self.rng.uniform(-self.jitter, self.jitter)
        due = max(due, now, self.last_due[side])  # never before the frame ahead
        self.last_due[side] = due
        return due

    def _send(self, side: int, frame: bytes, due: float) -> None:
        try:
            os.write(self.fds[1 - side], frame)
        except OSError:  # the far TAP's queue is full (EAGAIN) or it is down (EIO)
            self.dropped += 1
            return
        self.frames[side] += 1
        if len(self.lateness) < 2_000_000:
            self.lateness.append(time.monotonic() - due)

    def run(self) -> None:
        fds = list(self.fds)
        while self.running:
            now = time.monotonic()
            for side, queue in enumerate(self.queues):
                while queue and queue[0][0] <= now:
                    due, frame = queue.popleft()
                    self._send(side, frame, due)
            heads = [q[0][0] for q in self.queues if q]
            timeout = max(min(heads) - time.monotonic(), 0.0) if heads else 0.5
            try:
                ready, _, _ = select.select(fds, [], [], timeout)
            except InterruptedError:
                continue
            for fd in ready:
                side = fds.index(fd)
                while True:
                    try:
                        frame = os.read(fd, 65536)
                    except (BlockingIOError, InterruptedError):
                        break
                    now = time.monotonic()
                    if self.delay == 0 and self.jitter == 0 and not self.queues[side]:
                        self.last_due[side] = now
                        self._send(side, frame, now)
                    else:
                        self.queues[side].append((self._due(side, now), frame))

    def stats(self) -> dict[str, Any]:
        late = sorted(self.lateness)

        def pct(p: float) -> float:
            return late[min(int(p * len(late)), len(late) - 1)] if late else 0.0

        return {
            "delay": self.delay,
            "jitter": self.jitter,
            "frames_a_to_b": self.frames[0],
            "frames_b_to_a": self.frames[1],
            "dropped": self.dropped,
            "realtime_priority": self.realtime,
            "lateness_median": pct(0.5),
            "lateness_p99": pct(0.99),
            "lateness_max": late[-1] if late else 0.0,
        }


def _forward(args: argparse.Namespace) -> int:
    fd_a = open_tap(args.ns[0])
    fd_b = open_tap(args.ns[1])
    line = DelayLine(fd_a, fd_b)
    # The delay line stands for a cable and a switch, which no CPU load delays: a
    # real-time priority keeps a busy machine's scheduling out of the link's figures. It
    # needs ~3 % of a core at 1 kHz and sleeps in select otherwise; the kernel's RT
    # throttling bounds it anyway.
    with contextlib.suppress(OSError):
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        line.realtime = True
    control = Path(args.control)

    def reload(*_: object) -> None:
        cfg = _read_json(control)
        line.delay = float(cfg.get("delay", 0.0))
        line.jitter = float(cfg.get("jitter", 0.0))
        line.lateness = array("d")  # figures per setting

    def dump(*_: object) -> None:
        tmp = Path(args.stats).with_suffix(".tmp")
        tmp.write_text(json.dumps(line.stats()))
        tmp.replace(args.stats)

    def stop(*_: object) -> None:
        line.running = False

    reload()
    signal.signal(signal.SIGHUP, reload)
    signal.signal(signal.SIGUSR1, dump)
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    print("ready", flush=True)
    line.run()
    dump()
    return 0


# ---------------------------------------------------------------------- capture
#: (source, source port, destination, destination port, payload) of a UDP datagram
Datagram = tuple[str, int, str, int, bytes]


def udp_of(frame: bytes) -> Datagram | None:
    """(source, source port, destination, destination port, payload) of an IPv4 or IPv6
    UDP datagram in an Ethernet frame (VLAN tags skipped); None for anything else."""
    if len(frame) < 14:
        return None
    offset = 12
    ethertype = struct.unpack_from("!H", frame, offset)[0]
    while ethertype in (0x8100, 0x88A8) and len(frame) >= offset + 6:
        offset += 4
        ethertype = struct.unpack_from("!H", frame, offset)[0]
    ip = offset + 2
    if ethertype == 0x0800 and len(frame) >= ip + 28 and frame[ip + 9] == 17:
        udp = ip + (frame[ip] & 0x0F) * 4
        src = socket.inet_ntop(socket.AF_INET, frame[ip + 12 : ip + 16])
        dst = socket.inet_ntop(socket.AF_INET, frame[ip + 16 : ip + 20])
    elif ethertype == 0x86DD and len(frame) >= ip + 48 and frame[ip + 6] == 17:
        udp = ip + 40
        src = socket.inet_ntop(socket.AF_INET6, frame[ip + 8 : ip + 24])
        dst = socket.inet_ntop(socket.AF_INET6, frame[ip + 24 : ip + 40])
    else:
        return None
    sport, dport = struct.unpack_from("!HH", frame, udp)
    return src, sport, dst, dport, frame[udp + 8 :]


def rtps_domain(port: int) -> int | None:
    """The DDS domain of an RTPS port under the default port mapping, or None."""
    return (port - 7400) // 250 if port >= 7400 else None


@dataclass
class Capture:
    """Every frame on one interface (in namespace ``ns``), RTPS datagrams counted by
    (source, destination, domain). Raw AF_PACKET socket, in a thread.

    ``on_rtps``, if given, takes every RTPS datagram (and whether it was outgoing)
    instead of the counting here.
    """

    ifname: str
    ns: str | None = None
    #: payload bytes of a known test datagram: counted in ``marker_seen``, not in ``rtps``
    marker: bytes = b""
    on_rtps: Callable[[Datagram, bool], None] | None = None
    marker_seen: int = 0
    frames: int = 0
    rtps: collections.Counter[tuple[str, str, int | None]] = field(
        default_factory=collections.Counter
    )
    _stop: threading.Event = field(default_factory=threading.Event)

    def __post_init__(self) -> None:
        self.sock = netns_socket(
            self.ns, socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL)
        )
        self.sock.bind((self.ifname, 0))
        self.sock.settimeout(0.1)
        self.thread = threading.Thread(target=self._run, name=f"capture-{self.ifname}", daemon=True)
        self.thread.start()

    @property
    def where(self) -> str:
        return f"{self.ns or 'root'}:{self.ifname}"

    def _run(self) -> None:
        on_rtps = self.on_rtps or self._count
        while not self._stop.is_set():
            try:
                frame, address = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            self.frames += 1
            datagram = udp_of(frame)
            if datagram is not None and datagram[4].startswith(b"RTPS"):
                on_rtps(datagram, address[2] == socket.PACKET_OUTGOING)

    def _count(self, datagram: Datagram, outgoing: bool) -> None:
        # A frame to a local address is seen twice on lo (out and in): count it once.
        if outgoing and self.ifname == "lo":
            return
        src, _sport, dst, dport, payload = datagram
        if self.marker and self.marker in payload:
            self.marker_seen += 1
            return
        self.rtps[(src, dst, rtps_domain(dport))] += 1

    def count(self, domain: int | None = None) -> int:
        return sum(n for (_s, _d, dom), n in self.rtps.items() if domain is None or dom == domain)

    def close(self) -> None:
        self._stop.set()
        self.thread.join(2.0)
        self.sock.close()


def capture_everywhere(lab: Netlab, marker: bytes = b"") -> list[Capture]:
    """A capture on every interface of both namespaces and of this process's namespace."""
    captures = []
    try:
        for ns in (None, lab.ns_a, lab.ns_b):
            captures += [Capture(name, ns, marker) for name in interfaces(ns)]
    except BaseException:
        for cap in captures:
            cap.close()
        raise
    return captures


def send_marker(marker: bytes, domain: int) -> None:
    """One RTPS-looking datagram to 127.0.0.1 on a port of ``domain`` that no participant
    uses (the last of the domain's 250): a capture on lo must see it."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(b"RTPS" + marker, ("127.0.0.1", 7400 + 250 * domain + 249))


# ---------------------------------------------------------------------- link round trip
def round_trip(lab: Netlab, count: int = 200, size: int = 200) -> dict[str, float]:
    """UDP echo from namespace b to a over the link: median / p99 / max round trip [s].

    The echo runs in a thread of this process with its socket in namespace a, so the
    figure includes one Python wake-up on each side, as a node's would.
    """
    server = netns_socket(lab.ns_a, socket.AF_INET, socket.SOCK_DGRAM)
    client = netns_socket(lab.ns_b, socket.AF_INET, socket.SOCK_DGRAM)
    server.bind((ADDRESS["a"], 0))
    server.settimeout(0.5)
    client.settimeout(0.2)
    port = server.getsockname()[1]
    stop = threading.Event()

    def echo() -> None:
        while not stop.is_set():
            try:
                data, peer = server.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            server.sendto(data, peer)

    thread = threading.Thread(target=echo, daemon=True)
    thread.start()
    times = []
    try:
        for seq in range(count):
            # Numbered, so that a reply that outlived its timeout is not taken for the
            # next request's (which would report a near-zero round trip).
            payload = seq.to_bytes(4, "big") + bytes(max(size - 4, 0))
            t0 = time.monotonic()
            client.sendto(payload, (ADDRESS["a"], port))
            while time.monotonic() - t0 < 0.2:
                try:
                    data, _ = client.recvfrom(65535)
                except TimeoutError:
                    break
                if data[:4] == payload[:4]:
                    times.append(time.monotonic() - t0)
                    break
    finally:
        stop.set()
        thread.join(2.0)
        server.close()
        client.close()
    times.sort()
    if not times:
        return {"median": float("nan"), "p99": float("nan"), "max": float("nan"), "lost": count}
    return {
        "median": times[len(times) // 2],
        "p99": times[min(int(0.99 * len(times)), len(times) - 1)],
        "max": times[-1],
        "lost": count - len(times),
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m jointctl_ros.harness.netlab")
    sub = parser.add_subparsers(dest="command", required=True)
    fwd = sub.add_parser("forward", help="the delay line between two TAP devices")
    fwd.add_argument("--ns", nargs=2, required=True, metavar=("NS_A", "NS_B"))
    fwd.add_argument("--control", required=True, help="JSON {delay, jitter} [s], re-read on SIGHUP")
    fwd.add_argument("--stats", required=True, help="JSON figures written on SIGUSR1 and at exit")
    sub.add_parser("cleanup", help="remove namespaces left by crashed runs")
    args = parser.parse_args(argv)
    if args.command == "forward":
        return _forward(args)
    for ns in remove_leftovers():
        print(f"removed {ns}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
