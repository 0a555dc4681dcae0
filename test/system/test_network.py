"""Controller and robot on two hosts: the real-time loop over a network link."""

from __future__ import annotations

import os
import subprocess

import pytest

from bench import network
from jointctl_ros.harness import netlab

RTF = 0.1
SESSION = network.Session(
    1000.0,
    False,
    (
        network.NONE,
        network.DELAYS[1],
        network.LOSSES[1],
        network.Condition("partition 1 s", partition=1.0, partition_at=0.2, after_heal=0.3),
    ),
    real_time_factor=RTF,
    duration=0.5,  # simulated = 5 s of wall at RTF 0.1
    # Jerk grows as A / T³: at a quarter of the motion's time a sixth of its size keeps
    # |B d³q_d/dt³| well below max_torque_rate, as the full motion does.
    amplitude=1 / 6,
)


def require_root_tools() -> None:
    problems = netlab.missing_requirements()
    if not problems:
        return
    reason = "test_network cannot run: " + "; ".join(problems)
    if os.environ.get("CI") == "true":
        pytest.fail(reason)
    pytest.skip(reason)


def test_loop_over_a_link_with_delay_loss_and_partition(ros_domain: int) -> None:
    """Two network namespaces made by the test (jointctl_ros.harness.netlab) stand for the
    robot's PC (the bridge, real time) and the controller's PC (the controller and
    bench/network_probe.py, which sets the link's condition and records). One session runs
    the inverse-dynamics motion with no impairment, with 1 ms one-way delay and with 5 %
    loss each way, then cuts the link for 1 s in the middle of a fourth motion. Meanwhile
    raw sockets capture every interface of both namespaces and of the machine itself.

    Checked: DDS uses the link and nothing else; tracking on the unimpaired link never trips
    the fault; loss never gives a non-finite torque and the bridge applies no stale one; in
    the partition the controller goes ``stale``, the bridge brakes within its watchdog, and
    after healing the same processes resume by holding the measured pose with τ ≈ g(q).

    The full table (500 Hz and 1 kHz, all conditions, both QoS) is ``make network``. Here
    the bridge runs at a tenth of real time and the delay line stretches the delay to match
    (1 ms of simulated time = 10 ms of wall; timeouts stay wall time): on this shared 2-core
    machine a loaded minute gives each process a fraction of a core, and at full speed the
    loop starves and brakes whatever the link does (most periods late, tracking faults with
    no impairment), and a link test that fails under load is a failing test. Needs root;
    outside CI it says why it cannot run, in CI (CI=true) it fails.
    """
    require_root_tools()
    root_interfaces = netlab.interfaces(None)
    result = network.run_session(SESSION, ros_domain, capture=True, probe_timeout=150.0)
    rows = {r["condition"]: r for r in network.phase_rows(result)}

    # Nothing outlives the run: namespaces, interfaces (nft tables live in the namespaces).
    assert not [ns for ns in netlab.namespaces() if ns.startswith(result.events["prefix"])]
    assert netlab.interfaces(None) == root_interfaces

    print(f"\n{SESSION.label}: {result.wall:.1f} s wall; link round trips {result.round_trips}")
    print(f"delay line at 0 ms: {result.forwarder}; CPU [s] {result.cpu}")
    for name, r in rows.items():
        print(
            f"  {name}: RMS {r['rms_e'] * 1e3:.2f} mrad, max {r['max_e'] * 1e3:.2f} mrad, "
            f"late {r['late_fraction']:.3f}, stale {r['stale_commands']:g}, "
            f"timeouts {r['timeouts']:g}, samples {r['samples']}/{r['expected_samples']}, "
            f"command age {r['age_median'] * 1e3:.1f} / {r['age_max'] * 1e3:.1f} ms, "
            f"{r['controller_states']}, attempts {r['attempts']}"
        )
    assert not result.events["error"], f"{result.events['error']}\n{result.probe_log[-3000:]}"

    # DDS stays on the link. Each namespace has lo and link0 only; RTPS of this domain on
    # any other interface (or on a namespace's lo between different addresses) is a leak.
    assert result.interfaces["a"] == ["lo", netlab.LINK] == result.interfaces["b"]
    leaks = network.link_only(result, ros_domain)
    print(f"RTPS per interface: {result.captures}")
    assert not leaks, f"RTPS outside the link: {leaks}"
    for ns in (result.events["prefix"] + "a", result.events["prefix"] + "b"):
        assert sum(result.captures[f"{ns}:{netlab.LINK}"].values()) > 100, "no RTPS on the link"
    assert result.events["marker_seen"]["root:lo"] >= 1, "the capture on lo missed its marker"

    # Processes: the same bridge and controller all along, no crash.
    assert result.alive == {"bridge": True, "controller": True}, result.alive
    assert result.exit_codes["bridge"] == 0 and result.exit_codes["controller"] == 0
    for name, log in (("bridge", result.bridge_log), ("controller", result.controller_log)):
        assert "Traceback" not in log, f"{name}:\n{log[-3000:]}"

    # Unimpaired link: tracks, no fault, no stale (the RMS is a fraction of a mrad there;
    # 10 mrad leaves room for a starved machine, and is still 1/30 of the fault limit).
    none = rows["none"]
    assert none["controller_states"] == ["running"], none
    assert none["rms_e"] < 0.01, none
    delay = rows["delay 1 ms"]
    assert "fault" not in delay["controller_states"], delay
    assert delay["rms_e"] < 0.01, delay
    # The delay line delays: the bare link's round trip grows by the two legs, each
    # 1 ms of simulated time = 10 ms of wall at RTF 0.1.
    extra = result.round_trips["1±0 ms"]["median"] - result.round_trips["0±0 ms"]["median"]
    assert 2 * 0.001 / RTF <= extra < 2 * 0.001 / RTF + 0.02, result.round_trips

    # Loss: every torque finite, and no stale one applied. Each step's applied torque
    # (joint_states.effort) is matched to the command with those values, whose tag names
    # the state it answers: the bridge takes a command answering a state at most
    # command_timeout old (scaled by RTF), holds it until its watchdog (command_timeout
    # of wall), and catches up at most 50 ms of a stall: nothing older may be applied.
    loss = rows["loss 5 %"]
    assert all(r["all_finite"] for r in rows.values())
    oldest = RTF * (2 * network.COMMAND_TIMEOUT + 0.05) + 0.001
    for name in ("none", "delay 1 ms", "loss 5 %"):
        assert rows[name]["age_samples"] > 100, rows[name]
        assert rows[name]["age_max"] <= oldest, rows[name]
    # A fault under loss is allowed (it is the safe reaction to a loop that fell behind);
    # the loop must still have run through the phase.
    assert loss["samples"] > 0.5 * loss["expected_samples"], loss

    # Partition: stale, brake within the watchdog, resume holding the measured pose.
    report = network.partition_report(result)
    print(f"partition: {report}")
    assert report["stale_seen"], "the controller did not go stale during the partition"
    # The watchdog counts command_timeout of wall time from the last command read: in
    # simulated time ×RTF; the last answered state may be read up to command_timeout
    # late (older ones are refused), and a stall of the stepping thread catches up at most
    # 50 ms without sleeping; +0.1 s of wall for time slices.
    bound = RTF * (2 * network.COMMAND_TIMEOUT + 0.05 + 0.1)
    assert 0.0 <= report["brake_reaction"] <= bound, report
    assert report["bridge_resumed"], "the bridge did not resume torque control after healing"
    assert report["resumed"] > report["last_answered"], "the bridge's clock went back"
    # First command after the stale spell: the torque filter restarts at g(q); one period
    # of rate limit plus 0.05 Nm, as in the restart tests (test_faults.py).
    assert report["first_tau_minus_g"] <= report["rate_bound"] + 0.05, report
    assert report["held_offset"] <= 1e-9, report
    assert report["drift_after"] < 0.01, report
    assert report["samples_after"] > 100, report


def exited_pid() -> int:
    """The pid of a process that has already exited (as a crashed run's would be)."""
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


def test_a_crashed_run_and_a_failed_setup_leave_nothing() -> None:
    """Namespaces of a run whose process is gone are removed by the next run; a set-up
    that fails half-way removes what it had made."""
    require_root_tools()
    orphan = f"{netlab.PREFIX}{exited_pid()}x0000a"
    netlab.run(["ip", "netns", "add", orphan])
    try:
        assert orphan in netlab.remove_leftovers()
        assert orphan not in netlab.namespaces()
    finally:
        if orphan in netlab.namespaces():
            netlab.run(["ip", "netns", "del", orphan])

    class Broken(netlab.Netlab):
        def _start_forwarder(self) -> None:
            raise netlab.NetlabError("injected: the delay line does not start")

    before = netlab.interfaces(None)
    lab = Broken()
    with pytest.raises(netlab.NetlabError, match="injected"), lab:
        pass
    assert not [ns for ns in netlab.namespaces() if ns.startswith(lab.prefix)]
    assert netlab.interfaces(None) == before
