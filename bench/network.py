"""Controller and robot on two hosts: the loop over a network link, measured."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import re
import secrets
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from jointctl_ros import doc_blocks
from jointctl_ros.core import robots
from jointctl_ros.core.model import RobotModel
from jointctl_ros.harness import netlab
from jointctl_ros.paths import SOURCE_ROOT as REPO
from jointctl_ros.ros.processes import NodeProcess, node_command, ros_env

# ``python -m bench.network --output bench/network.json`` (``make network``; root needed)
# runs the bridge (real time) in one network namespace and the controller in another, joined
# by the link of :mod:`jointctl_ros.harness.netlab`, and drives the same inverse-dynamics
# motion under each condition of the table: no impairment (the delay line at zero delay),
# one-way delay, delay with jitter, loss with reliable and with best-effort QoS, a 1 s
# partition. Each session (one rate, one QoS) starts its three processes once; its phases
# change the link in turn (bench/network_probe.py, which runs next to the controller and
# reads the bridge's ``/diagnostics`` through the link).
#
# Per phase: tracking RMS and maximum of e = q_d − q from ``~/controller_state``; the
# bridge's late fraction (``late_commands`` / ``steps`` over the phase, from
# ``/diagnostics``), ``stale_commands`` and ``timeouts``; the controller's states. The
# partition phase also yields the checks of :func:`partition_report`.

JOINTS = robots.default_joints("iiwa")
Q0 = (0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0)  # config/iiwa.yaml's initial pose [rad]
#: the motion: from q0 to q0 + A and back, two rest-to-rest quintics [rad]. Zero
#: acceleration at both ends, so the torque rate limit never binds (a 1 − cos motion
#: starts with a step in q̈_d, i.e. in τ).
AMPLITUDE = [0.3, 0.2, 0.3, 0.3, 0.3, 0.3, 0.3]
#: bridge watchdog [s wall]; the controller's stale timeout [s wall]. Both well below
#: the 1 s partition, both above the stalls a busy 2-core machine shows.
COMMAND_TIMEOUT = 0.3
STATE_TIMEOUT = 0.5
MAX_TORQUE_RATE = 1000.0  # [Nm/s], config/iiwa.yaml
PARTITION = 1.0  # [s wall]


@dataclass(frozen=True)
class Condition:
    """One phase: the link's state while the motion runs."""

    name: str
    delay: float = 0.0  # [s simulated] one way, each direction
    jitter: float = 0.0  # [s simulated] ± uniform, order kept
    loss: float = 0.0  # [%] each direction
    partition: float = 0.0  # [s wall] of a cut, 0: none
    partition_at: float = 0.3  # [s simulated] into the motion (moving out, near full speed)
    after_heal: float = 1.0  # [s simulated] recorded after the loop resumed


NONE = Condition("none")
DELAYS = [Condition(f"delay {d * 1e3:g} ms", delay=d) for d in (0.00025, 0.001, 0.002)]
JITTER = Condition("delay 1 ms ± 0.5 ms", delay=0.001, jitter=0.0005)
LOSSES = [Condition(f"loss {p:g} %", loss=p) for p in (1.0, 5.0)]
CUT = Condition("partition 1 s", partition=PARTITION)


@dataclass(frozen=True)
class Session:
    """One set of processes: a rate, a QoS, a link, and the phases run in turn."""

    rate: float  # [Hz] bridge time_step = 1 / rate
    best_effort: bool
    phases: tuple[Condition, ...]
    link: str = "tap"
    #: simulated s per wall s. Below 1 the delay line stretches every delay by 1 / rtf,
    #: so in simulated time the loop sees the delay of the table on a computer 1 / rtf
    #: times faster: the link's effect without a busy machine's starvation. Timeouts and
    #: the partition stay wall time (both nodes' watchdogs count wall time).
    real_time_factor: float = 1.0
    duration: float = 1.0  # [s simulated] of the motion out and back
    amplitude: float = 1.0  # scale of AMPLITUDE

    @property
    def label(self) -> str:
        qos = "best effort" if self.best_effort else "reliable"
        rtf = "" if self.real_time_factor == 1.0 else f", rtf {self.real_time_factor:g}"
        return f"{self.rate:g} Hz, {qos}, {self.link}{rtf}"


def full_table(rtf: float = 1.0) -> list[Session]:
    sessions = []
    for rate in (500.0, 1000.0):
        sessions.append(Session(rate, False, (NONE, *DELAYS, JITTER, *LOSSES, CUT), "tap", rtf))
        sessions.append(Session(rate, True, (NONE, *LOSSES), "tap", rtf))
        sessions.append(Session(rate, False, (NONE,), "veth", rtf))
    return sessions


@dataclass
class SessionResult:
    session: Session
    arrays: dict[str, np.ndarray]
    events: dict[str, Any]
    bridge_log: str
    controller_log: str
    probe_log: str
    alive: dict[str, bool]
    exit_codes: dict[str, int | None]
    round_trips: dict[str, dict[str, float]]
    forwarder: dict[str, Any]
    captures: dict[str, dict[str, int]] = field(default_factory=dict)
    interfaces: dict[str, list[str]] = field(default_factory=dict)
    cpu: dict[str, float] = field(default_factory=dict)  # [s] user + system per process
    wall: float = 0.0


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a live process [s] (/proc/<pid>/stat)."""
    with contextlib.suppress(OSError, IndexError, ValueError):
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return math.nan


def bridge_command(session: Session) -> list[str]:
    params = {
        "mode": "realtime",
        "time_step": 1.0 / session.rate,
        "initial_positions": list(Q0),
        "command_timeout": COMMAND_TIMEOUT,
        "timeout_policy": "brake",
        "qos_best_effort": session.best_effort,
        "diagnostics_period": 0.25,
        "real_time_factor": session.real_time_factor,
    }
    return node_command("sim_bridge", params_file=REPO / "config" / "iiwa.yaml", params=params)


def controller_command(session: Session) -> list[str]:
    params = {
        "law": "inverse_dynamics",
        "state_decimation": 1,
        "state_timeout": STATE_TIMEOUT,
        "qos_best_effort": session.best_effort,
        "max_torque_rate": MAX_TORQUE_RATE,
    }
    cfg = REPO / "config" / "iiwa.yaml"
    return node_command("controller", params_file=cfg, params=params)


def _delay_settings(session: Session) -> list[tuple[float, float]]:
    seen: list[tuple[float, float]] = []
    for phase in session.phases:
        if (phase.delay, phase.jitter) not in seen:
            seen.append((phase.delay, phase.jitter))
    return seen


def run_session(
    session: Session, domain: int, capture: bool = False, probe_timeout: float = 240.0
) -> SessionResult:
    """Start the lab and the three processes, run the phases, stop everything."""
    started = time.monotonic()
    with (
        tempfile.TemporaryDirectory(prefix="jointctl-network-") as tmp,
        netlab.Netlab(link=session.link) as lab,
        contextlib.ExitStack() as stack,
    ):
        # Round trip of the bare link at each delay setting, before DDS loads it.
        trips = {}
        stretch = 1.0 / session.real_time_factor
        for delay, jitter in _delay_settings(session):
            if session.link == "tap":
                lab.set_delay(delay * stretch, jitter * stretch)
            trips[f"{delay * 1e3:g}±{jitter * 1e3:g} ms"] = netlab.round_trip(lab)
        lab.set_delay(0.0)
        captures: list[netlab.Capture] = []
        marker = secrets.token_bytes(12)
        if capture:
            captures = netlab.capture_everywhere(lab, marker)
            for cap in captures:
                stack.callback(cap.close)
            netlab.send_marker(marker, domain)
        env_a = {**ros_env(domain), **netlab.dds_env(lab, "a")}
        env_b = {**ros_env(domain), **netlab.dds_env(lab, "b")}
        procs = {}
        for name, ns, cmd, env in (
            ("bridge", lab.ns_a, bridge_command(session), env_a),
            ("controller", lab.ns_b, controller_command(session), env_b),
        ):
            proc = NodeProcess(netlab.in_netns(ns, cmd), env, name, log_dir=tmp, cwd=REPO)
            stack.callback(proc.stop)
            procs[name] = proc
        plan = {
            "domain": domain,
            "delay_stretch": 1.0 / session.real_time_factor,
            "netlab": lab.describe(),
            "joints": list(JOINTS),
            "home": list(Q0),
            "motion": {
                "amplitude": [a * session.amplitude for a in AMPLITUDE],
                "duration": session.duration,
            },
            # simulated time before a goal starts and after it ends: 0.3 / 0.2 s of wall
            "lead": 0.3 * session.real_time_factor,
            "tail": 0.2 * session.real_time_factor,
            "phases": [asdict(p) for p in session.phases],
        }
        plan_path = Path(tmp, "plan.json")
        plan_path.write_text(json.dumps(plan))
        output = Path(tmp, "probe")
        probe_cmd = [sys.executable, "-m", "bench.network_probe", "--plan", str(plan_path)]
        probe_cmd += ["--output", str(output)]
        probe = NodeProcess(netlab.in_netns(lab.ns_b, probe_cmd), env_b, "probe", tmp, cwd=REPO)
        stack.callback(probe.stop)
        try:
            probe.wait(probe_timeout)
        except Exception:
            probe.stop()
        lab.check()
        alive = {name: proc.alive() for name, proc in procs.items()}
        cpu = {name: cpu_seconds(proc.pid) for name, proc in procs.items()}
        if lab.forwarder is not None:
            cpu["delay line"] = cpu_seconds(lab.forwarder.pid)
        forwarder = lab.forwarder_stats()
        codes = {name: proc.stop() for name, proc in procs.items()}
        codes["probe"] = probe.proc.returncode
        events: dict[str, Any] = {"phases": [], "statuses": [], "diagnostics": [], "error": ""}
        arrays: dict[str, np.ndarray] = {}
        if Path(f"{output}.json").exists():
            events = json.loads(Path(f"{output}.json").read_text())
            with np.load(f"{output}.npz") as data:
                arrays = {k: data[k] for k in data.files}
        else:
            events["error"] = f"the probe wrote nothing (exit {codes['probe']})"
        names = {"root": netlab.interfaces(None), "a": netlab.interfaces(lab.ns_a)}
        names["b"] = netlab.interfaces(lab.ns_b)
        for cap in captures:
            cap.close()
        seen = {
            cap.where: {f"{s}>{d} domain {dom}": n for (s, d, dom), n in cap.rtps.items()}
            for cap in captures
        }
        frames = {cap.where: cap.frames for cap in captures}
        result = SessionResult(
            session,
            arrays,
            events,
            procs["bridge"].output(),
            procs["controller"].output(),
            probe.output(),
            alive,
            codes,
            trips,
            forwarder,
            seen,
            names,
            cpu,
        )
        result.events["frames"] = frames
        result.events["marker_seen"] = {cap.where: cap.marker_seen for cap in captures}
        result.events["prefix"] = lab.prefix
    result.wall = time.monotonic() - started
    return result


# ---------------------------------------------------------------------- analysis
def _diag_value(d: dict[str, str], key: str) -> float:
    with contextlib.suppress(KeyError, ValueError):
        return float(d[key])
    return math.nan


def _bracket(diags: list[tuple[float, dict[str, str]]], t0: float, t1: float) -> tuple[Any, Any]:
    """The last diagnostics at or before simulated time t0 and the first at or after t1."""
    before = [d for _w, d in diags if _diag_value(d, "sim_time") <= t0]
    after = [d for _w, d in diags if _diag_value(d, "sim_time") >= t1]
    return (before[-1] if before else None), (after[0] if after else None)


def phase_rows(result: SessionResult) -> list[dict[str, Any]]:
    """One row per phase: the condition and what it did (the comment at the top of this module)."""
    rows = []
    a = result.arrays
    diags = result.events["diagnostics"]
    attempts: dict[str, int] = {}
    for phase in result.events["phases"]:
        attempts[phase["name"]] = phase.get("attempt", 1)
    for phase in result.events["phases"]:
        if phase.get("discarded"):
            continue
        t_end = phase.get("last_before", phase["end"]) if phase.get("partition") else phase["end"]
        keep = (a["t"] >= phase["start"]) & (a["t"] <= t_end) if a else np.zeros(0, bool)
        e = a["e"][keep] if a else np.zeros((0, len(JOINTS)))
        expected = (t_end - phase["start"]) * result.session.rate
        d0, d1 = _bracket(diags, phase["start"], phase["end"])
        delta = {}
        for key in ("steps", "late_commands", "stale_commands", "timeouts", "overruns"):
            delta[key] = _diag_value(d1, key) - _diag_value(d0, key) if d0 and d1 else math.nan
        age = command_ages(a, phase["start"], phase["end"])
        states = sorted(
            {
                s
                for w, s in result.events["statuses"]
                if phase["wall_start"] <= w <= phase["wall_end"]
            }
        )
        rows.append(
            {
                "session": result.session.label,
                "rate": result.session.rate,
                "qos": "best effort" if result.session.best_effort else "reliable",
                "link": result.session.link,
                "condition": phase["name"],
                "attempts": attempts[phase["name"]],
                "rms_e": float(np.sqrt(np.mean(e**2))) if e.size else math.nan,
                "max_e": float(np.max(np.abs(e))) if e.size else math.nan,
                "samples": int(keep.sum()),
                "expected_samples": round(expected),
                "late_fraction": delta["late_commands"] / delta["steps"]
                if delta["steps"]
                else math.nan,
                "stale_commands": delta["stale_commands"],
                "timeouts": delta["timeouts"],
                "overruns": delta["overruns"],
                "controller_states": states,
                "all_finite": bool(np.all(np.isfinite(a["tau"][keep]))) if a else False,
                "age_median": float(np.median(age)) if age.size else math.nan,
                "age_max": float(age.max()) if age.size else math.nan,
                "age_samples": int(age.size),
            }
        )
    return rows


def command_ages(a: dict[str, np.ndarray], t0: float, t1: float) -> np.ndarray:
    """Age of the command the bridge applied in each step of [t0, t1] [s simulated].

    Independent of the bridge's own bookkeeping: ``joint_states.effort`` of the state at
    t is the torque applied in the step that led to it, from t − dt; the command with
    exactly those values names the state it answers (its tag). Age = (t − dt) − that
    stamp; steps whose effort matches no recorded command (the brake, or a command the
    probe did not get) are left out.
    """
    if "js_t" not in a or not a["js_t"].size or not a["cmd_t"].size:
        return np.zeros(0)
    answered = {tuple(row): t for t, row in zip(a["cmd_t"], a["cmd"], strict=True)}
    keep = (a["js_t"] >= t0) & (a["js_t"] <= t1)
    dt = float(np.median(np.diff(a["js_t"]))) if a["js_t"].size > 1 else 0.0
    ages = [
        t - dt - answered[key]
        for t, row in zip(a["js_t"][keep], a["js_effort"][keep], strict=True)
        if (key := tuple(row)) in answered
    ]
    return np.array(ages)


def _brake_events(log: str) -> list[tuple[str, float]]:
    """("brake" | "resume", simulated time [s]) from the bridge's log, in order."""
    found = []
    for line in log.splitlines():
        brake = re.search(r"no valid command for .* from t = (\d+\.\d+) s", line)
        resume = re.search(r"torque control resumed at t = (\d+\.\d+) s", line)
        if brake:
            found.append(("brake", float(brake.group(1))))
        elif resume:
            found.append(("resume", float(resume.group(1))))
    return found


def partition_report(result: SessionResult) -> dict[str, Any]:
    """What the partition phase did: stale, the bridge's brake, the resumption."""
    phase = next(p for p in result.events["phases"] if p.get("partition"))
    a = result.arrays
    before = a["wall"] < phase["heal_wall"]
    s_last = float(a["t"][before].max())  # the last state answered before the cut healed
    # The holding window: from the first state answered after healing to the phase's end.
    after = (a["wall"] >= phase["heal_wall"]) & (a["t"] > s_last) & (a["t"] <= phase["end"])
    first = int(np.argmax(after))
    q0, tau0 = a["q"][first], a["tau"][first]
    model = RobotModel.from_urdf(robots.urdf_path("iiwa"), JOINTS)
    g0 = model.g(q0)
    held = a["q_d"][after]
    stale_walls = [
        w for w, s in result.events["statuses"] if s == "stale" and w >= phase["partition_wall"]
    ]
    resumed = float(a["t"][first])
    # The brake in force when the link healed: the last one engaged before the resumption.
    brakes = [t for kind, t in _brake_events(result.bridge_log) if kind == "brake" and t <= resumed]
    resumes = [t for kind, t in _brake_events(result.bridge_log) if kind == "resume" and t > s_last]
    events = [(k, t) for k, t in _brake_events(result.bridge_log) if phase["start"] <= t]
    return {
        "cut_at": phase["last_before"],
        "watchdog_events": events,
        "last_answered": s_last,
        "resumed": resumed,
        "stale_after": (stale_walls[0] - phase["partition_wall"]) if stale_walls else math.nan,
        "stale_seen": bool(stale_walls) and stale_walls[0] <= phase["heal_wall"],
        "brake_reaction": (brakes[-1] - s_last) if brakes else math.nan,
        "bridge_resumed": bool(resumes),
        "first_tau_minus_g": float(np.max(np.abs(tau0 - g0))),
        "held_offset": float(np.max(np.abs(held - q0))),
        "drift_after": float(np.max(np.abs(a["q"][after] - q0))),
        "samples_after": int(after.sum()),
        "rate_bound": MAX_TORQUE_RATE / result.session.rate,
    }


def link_only(result: SessionResult, domain: int) -> dict[str, int]:
    """RTPS datagrams of ``domain`` seen per interface that is not the link (must be 0),
    counting on a namespace's lo only what is not local to that namespace's host."""
    leaks = {}
    for where, seen in result.captures.items():
        ns, ifname = where.split(":", 1)
        if ifname == netlab.LINK:
            continue
        count = 0
        for key, n in seen.items():
            pair, dom = key.rsplit(" domain ", 1)
            src, dst = pair.split(">")
            if dom != str(domain):
                continue
            local = ns != "root" and src == dst  # a host talking to itself
            if not local:
                count += n
        if count:
            leaks[where] = count
    return leaks


# ---------------------------------------------------------------------- report
def _fmt(x: float, scale: float = 1.0, digits: int = 3) -> str:
    return (
        "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x * scale:.{digits}g}"
    )


def markdown(rows: list[dict[str, Any]], baseline: dict[tuple[str, str, str], float]) -> str:
    head = (
        "| rate | QoS | link | condition | RMS e [mrad] | × none | max e [mrad] "
        "| late fraction | command age median / max [ms] | stale cmds | timeouts | controller |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for r in rows:
        base = baseline.get((str(r["rate"]), r["qos"], "tap"))
        ratio = r["rms_e"] / base if base else math.nan
        lines.append(
            f"| {r['rate']:g} Hz | {r['qos']} | {r['link']} | {r['condition']} "
            f"| {_fmt(r['rms_e'], 1e3)} | {_fmt(ratio)} | {_fmt(r['max_e'], 1e3)} "
            f"| {_fmt(r['late_fraction'])} "
            f"| {_fmt(r['age_median'], 1e3)} / {_fmt(r['age_max'], 1e3)} "
            f"| {_fmt(r['stale_commands'])} "
            f"| {_fmt(r['timeouts'])} | {', '.join(r['controller_states'])} |"
        )
    return head + "\n".join(lines) + "\n"


#: the generated block of docs/reliability.md ("Over a network link")
BLOCK = "bench.network"


def machine_load(loads: list[float], cores: int) -> str:
    """How busy the machine was: the 1-minute load averages before the sessions."""
    busy = "shared with other work" if max(loads) > cores + 1 else "otherwise idle"
    return f"{busy}: 1-minute load average {min(loads):.1f}–{max(loads):.1f} before the sessions"


def render(out: dict[str, Any]) -> str:
    """The measured part of docs/reliability.md's section, from a bench.network JSON."""
    m = out["machine"]
    loads = [s["load_average_before"][0] for s in out["sessions"]]
    rtf = float(out.get("real_time_factor", 1.0))
    lines = [
        f"Measured by `make network` (`python -m bench.network --real-time-factor {rtf:g}`) "
        f"on {m['cpu']}, {m['cores']} cores, kernel {m['kernel']}, Python {m['python']}, "
        f"rclpy {m['rclpy']}, {m['rmw']}; {machine_load(loads, int(m['cores']))}. "
        f"Bridge real-time factor "
        f"{rtf:g}, delays stretched by {1 / rtf:g} (so the simulated loop sees the delays "
        f"of the table); command_timeout {COMMAND_TIMEOUT} s, state_timeout "
        f"{STATE_TIMEOUT} s (wall); motion q0 → q0 + A → q0, A = {AMPLITUDE} rad, "
        f"{Session(1, False, ()).duration:g} s simulated, inverse dynamics ω = 20 rad/s, "
        f"ζ = 1 (config/iiwa.yaml). One session per rate and QoS; its phases run in this "
        "order in the same processes; a phase without loss or partition that met a stale "
        "spell or a watchdog timeout (no CPU for hundreds of ms) is run again, up to 3 "
        "times (column ‘runs’).",
        "",
    ]
    rows = out["rows"]
    base = {(r["rate"], r["qos"]): r["rms_e"] for r in rows if r["condition"] == "none"}
    base.update(
        {
            (r["rate"], r["qos"]): r["rms_e"]
            for r in rows
            if r["condition"] == "none" and r["link"] == "tap"
        }
    )
    lines += [
        "| rate | QoS | link | condition | RMS e [mrad] | × none | max e [mrad] | late "
        "fraction | applied command age, median / max [ms] | stale refused | watchdog "
        "timeouts | controller states | runs |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ref = base.get((r["rate"], r["qos"]))
        ratio = r["rms_e"] / ref if ref else math.nan
        lines.append(
            f"| {r['rate']:g} Hz | {r['qos']} | {r['link']} | {r['condition']} "
            f"| {_fmt(r['rms_e'], 1e3)} | {_fmt(ratio)} | {_fmt(r['max_e'], 1e3)} "
            f"| {_fmt(r['late_fraction'], 1, 2)} "
            f"| {_fmt(r.get('age_median', math.nan), 1e3)} / "
            f"{_fmt(r.get('age_max', math.nan), 1e3)} "
            f"| {_fmt(r['stale_commands'])} | {_fmt(r['timeouts'])} "
            f"| {', '.join(r['controller_states'])} | {r.get('attempts', 1)} |"
        )
    lines += [
        "",
        "| partition (1 s wall) | stale after [s wall] | brake after the last answered state "
        "[ms sim] | first τ − g(q) after healing [Nm] | reference after healing − first q "
        "[rad] | drift while holding [rad] |",
        "|---|---|---|---|---|---|",
    ]
    for p in out["partitions"]:
        lines.append(
            f"| {p['session']} | {p['stale_after']:.2f} | {p['brake_reaction'] * 1e3:.0f} "
            f"| {p['first_tau_minus_g']:.1e} | {p['held_offset']:.1e} "
            f"| {p['drift_after']:.1e} |"
        )
    lines += [
        "",
        "| session | bare link round trip, median / p99 [ms], per delay setting (wall) "
        "| delay line: lateness median / p99 [µs] | CPU [s]: bridge / controller / delay "
        "line | wall [s] |",
        "|---|---|---|---|---|",
    ]
    for s in out["sessions"]:
        trips = "; ".join(
            f"{k}: {v['median'] * 1e3:.2f} / {v['p99'] * 1e3:.2f}"
            for k, v in s["round_trips"].items()
        )
        fwd = s["forwarder"]
        late = (
            f"{fwd['lateness_median'] * 1e6:.0f} / {fwd['lateness_p99'] * 1e6:.0f}"
            if fwd.get("lateness_median") is not None
            else "– (veth)"
        )
        cpu = s.get("cpu", {})
        cpus = " / ".join(
            _fmt(cpu.get(k, math.nan), 1, 3) for k in ("bridge", "controller", "delay line")
        )
        lines.append(f"| {s['session']} | {trips} | {late} | {cpus} | {s['wall']:.0f} |")
    return "\n".join(lines) + "\n"


def write_docs(out: dict[str, Any], path: Path) -> None:
    """Replace the measured block of ``path``; the rest stays as it is."""
    doc_blocks.write(path, BLOCK, render(out))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.network", description=__doc__)
    parser.add_argument("--output", default="bench/network.json")
    parser.add_argument("--domain", type=int, default=150, help="first ROS_DOMAIN_ID")
    parser.add_argument(
        "--real-time-factor",
        type=float,
        default=1.0,
        help="bridge speed; below 1 the delays stretch by 1/rtf (see Session)",
    )
    parser.add_argument("--docs", type=Path, help="rewrite the measured part of this file")
    parser.add_argument("--from-json", type=Path, help="only render an earlier --output")
    args = parser.parse_args(argv)
    if args.from_json is not None:
        if args.docs is not None:
            write_docs(json.loads(args.from_json.read_text()), args.docs)
        print(render(json.loads(args.from_json.read_text())))
        return 0
    problems = netlab.missing_requirements()
    if problems:
        print("cannot run: " + "; ".join(problems), file=sys.stderr)
        return 2
    from bench.machine import info as machine_info

    rows: list[dict[str, Any]] = []
    partitions = []
    sessions = []
    for k, session in enumerate(full_table(args.real_time_factor)):
        print(f"session {session.label} ...", flush=True)
        load_before = os.getloadavg()
        result = run_session(session, args.domain + k)
        if result.events["error"]:
            print(f"  probe error: {result.events['error']}\n{result.probe_log[-2000:]}")
        session_rows = phase_rows(result)
        rows += session_rows
        for r in session_rows:
            print(f"  {r['condition']}: RMS {r['rms_e']:.3g} rad, late {r['late_fraction']:.3g}")
        if any(p.partition for p in session.phases) and not result.events["error"]:
            report = partition_report(result)
            partitions.append({"session": session.label, **report})
            print(f"  partition: {report}")
        sessions.append(
            {
                "session": session.label,
                "wall": result.wall,
                "load_average_before": load_before,
                "load_average_after": os.getloadavg(),
                "cpu": result.cpu,
                "round_trips": result.round_trips,
                "forwarder": result.forwarder,
                "alive": result.alive,
                "exit_codes": result.exit_codes,
                "tracebacks": [
                    n
                    for n, log in (
                        ("bridge", result.bridge_log),
                        ("controller", result.controller_log),
                    )
                    if "Traceback" in log
                ],
                "error": result.events["error"],
            }
        )
    baseline = {
        (str(r["rate"]), r["qos"], r["link"]): r["rms_e"] for r in rows if r["condition"] == "none"
    }
    table = markdown(rows, baseline)
    print(table)
    out = {
        "machine": machine_info(),
        "real_time_factor": args.real_time_factor,
        "rows": rows,
        "partitions": partitions,
        "sessions": sessions,
        "table": table,
    }
    Path(args.output).write_text(json.dumps(out, indent=1, default=str))
    if args.docs is not None:
        write_docs(json.loads(Path(args.output).read_text()), args.docs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
