"""Load: a flood of joint states (10 kHz) and trajectories (100 Hz) into the real
controller process, which keeps answering, reporting and bounded in memory."""

from __future__ import annotations

from bench.flood import run


def test_flood_of_states_and_trajectories(ros_domain: int) -> None:
    """It keeps answering or drops (keep-last queues), its 1 Hz status keeps coming, its
    memory stays bounded and it answers a state right after the flood.

    The full 10 s flood is ``python -m bench.flood``; CI runs 3 s. The 10-minute soak at 1
    kHz lockstep is ``make soak`` (bench/soak.py), not part of the tests.
    """
    result = run(duration=3.0, rate=10_000.0, trajectory_rate=100.0, domain=ros_domain)
    print(f"\nflood: {result}")
    assert result["alive"], "the controller died under the flood"
    assert not result["traceback"], "the controller printed a traceback"
    assert result["achieved_rate_hz"] > 3_000, "the flood itself was too slow to mean anything"
    # It answered throughout (its own count, from the status heartbeats)...
    assert result["commands_by_status"] > 50, "stopped answering under the flood"
    assert result["commands_received"] > 0
    assert result["status_heartbeats"] >= 2, "the executor starved the 1 Hz status timer"
    assert result["probe_latency_s"] is not None and result["probe_latency_s"] < 1.0
    assert result["rss_growth_after_third_kib"] < 8 * 1024, f"RSS grew: {result['rss_kib']}"
    assert result["status"].get("rejected_states", 0) == 0, result["status"]
