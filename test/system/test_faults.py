"""Faults of the running system, with the real bridge and controller processes."""

from __future__ import annotations

import re
import time

import numpy as np
from geometry_msgs.msg import WrenchStamped
from rclpy.publisher import Publisher
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from test.support.client import RosClient
from test.support.commands import bridge_cmd, controller_cmd
from test.support.loop import trajectory_msg
from test.support.models import iiwa
from test.support.names import BRIDGE, CONTROLLER, HOME, JOINTS
from test.support.processes import (
    SHM_PUBLISH_BLOCK,
    assert_no_traceback,
    crash_victim_env,
    lines_matching,
    managed,
    wait_output,
)
from test.support.recorder import (
    RECORD_QOS,
    ControllerSample,
    StateSample,
    record_topics,
)

# * the bridge (the driver) dies mid-motion: the controller goes stale, logs it once,
#   commands nothing, and resumes on a new bridge by holding the measured pose, with the
#   first command equal to g(q) within one period of the rate limit;
# * the controller dies: the bridge brakes within command_timeout, the arm drifts less than
#   0.01 rad over 2 s, and a new controller takes over without a torque jump;
# * an obstacle (a large wrench) drives the tracking error beyond max_tracking_error: the
#   controller latches a fault, holds with g(q) − d·q̇, reports it on ~/status, and recovers
#   only on ~/hold or a new trajectory;
# * a reference jump never makes the torque exceed the rate limit or the torque limits.

RATE = 1000.0  # [Nm/s] max_torque_rate used below (the controller's default)
STEP = 0.001  # [s] bridge time step = control period
TOL = 1e-6  # [Nm] float formatting / arithmetic slack


def trajectory_publisher(client: RosClient, name: str = CONTROLLER) -> Publisher:
    pub = client.node.create_publisher(JointTrajectory, f"/{name}/joint_trajectory", RECORD_QOS)
    client.wait_for(lambda: pub.get_subscription_count() > 0, 20.0, "the trajectory topic")
    return pub


# ---------------------------------------------------------------------- driver dies
#: where the second bridge starts: gravity on joints 2 and 4 has the opposite sign of
#: HOME's, so a controller that carried its old torque over would be ~70 Nm off
RESTART_POSE = np.array([0.0, -0.6, 0.0, 1.2, 0.0, -0.5, 0.0])


def test_bridge_killed_mid_motion_controller_stops_then_resumes(ros_domain: int) -> None:
    # Not shorter: on a loaded 2-core machine a 0.2 s gap in the controller's own
    # scheduling looks like a dead driver before the kill.
    timeout = 0.5
    ctl_cmd = controller_cmd(state_timeout=timeout, max_torque_rate=RATE)
    with (
        managed(ctl_cmd, ros_domain, "controller") as ctl,
        managed(bridge_cmd(), ros_domain, "bridge1", **crash_victim_env()) as bridge1,
        RosClient(ros_domain) as client,
    ):
        rec = record_topics(client).listen_commands().listen_status().listen_controller_state()
        rec.wait_status(lambda s: s["state"] == "running", 30.0, "running")
        pub = trajectory_publisher(client)
        goal = np.array(HOME) + np.array([0.5, 0.3, 0.0, 0.3, 0.0, 0.0, 0.0])
        pub.publish(trajectory_msg(JOINTS, [1.0], [goal]))
        client.wait_for(
            lambda: rec.controller_states and rec.controller_states[-1].q_d[0] > 0.05,
            30.0,
            "the arm in motion",
        )
        last_stamp_before = rec.controller_states[-1].stamp
        killed_at = time.monotonic()
        bridge1.kill()  # SIGKILL: no goodbye message
        status = rec.wait_status(lambda s: s["state"] == "stale", 5.0, "stale")
        stale_at = rec.statuses[-1][0]
        commands_at_stale = len(rec.commands)
        # Nothing is commanded while stale: wait for the next 1 Hz status, then count.
        heartbeats = len(rec.statuses)
        client.wait_for(lambda: len(rec.statuses) > heartbeats, 5.0, "a status heartbeat")
        assert len(rec.commands) == commands_at_stale, "commands while stale"
        assert rec.status["state"] == "stale"
        # The controller's last commands go to the dead bridge: each publish may block
        # (SHM_PUBLISH_BLOCK) the whole process, its watchdog with it, and two such
        # publishes can follow one another before the watchdog runs.
        bound = timeout + 0.5 + 2 * SHM_PUBLISH_BLOCK
        assert stale_at - killed_at < bound, "stale reported late"
        stale_lines = lines_matching(ctl.output(), r"stale")
        assert len(stale_lines) == 1, f"stale must be logged once: {stale_lines}"
        last_command_wall = rec.commands[-1][0]
        assert last_command_wall <= stale_at

        first = len(rec.controller_states)
        bridge2_cmd = bridge_cmd(initial_positions=RESTART_POSE.tolist())
        with managed(bridge2_cmd, ros_domain, "bridge2") as bridge2:
            rec.wait_status(lambda s: s["state"] == "running", 30.0, "running again")
            states = rec.controller_states

            def restart() -> int | None:
                # The recorder may still be reading the old bridge's last cycles when the
                # stale status comes: the new bridge's first cycle is where the clock
                # goes back.
                for i in range(max(first, 1), len(states)):
                    if states[i].stamp < states[i - 1].stamp:
                        return i
                return None

            client.wait_for(
                lambda: (i := restart()) is not None and len(states) >= i + 300,
                60.0,
                "300 cycles after restart",
            )
            begin = restart()
            assert begin is not None
            after = states[begin:]
            assert after[0].stamp < last_stamp_before, "expected the new bridge's clock"
            q0, tau0 = after[0].q, after[0].tau
            np.testing.assert_allclose(q0, RESTART_POSE, atol=1e-9)
            jump = np.abs(tau0 - iiwa().g(q0))
            assert np.all(jump <= RATE * STEP + TOL), f"first command − g(q) = {jump} Nm"
            # Then it holds the measured pose (not the old trajectory), rate-limited.
            q_d = np.array([s.q_d for s in after])
            np.testing.assert_allclose(q_d, np.tile(RESTART_POSE, (len(after), 1)), atol=1e-9)
            drift = np.max(np.abs(np.array([s.q for s in after]) - RESTART_POSE))
            assert drift < 0.01, f"drift {drift} rad after the restart"
            tau = np.array([s.tau for s in after])
            dt = np.diff([s.stamp for s in after])
            assert np.all(np.abs(np.diff(tau, axis=0)) <= RATE * dt[:, None] + TOL)
            assert_no_traceback(bridge2)
        detect = stale_at - killed_at
        print(
            f"\nstale reported {detect * 1e3:.0f} ms after the kill "
            f"(state_timeout {timeout * 1e3:.0f} ms); status {status['state']}; "
            f"first command after restart − g(q): max {jump.max():.2e} Nm; "
            f"drift while holding {drift:.2e} rad"
        )
        assert ctl.alive()
        assert_no_traceback(ctl)


# ---------------------------------------------------------------------- controller dies
def test_controller_killed_bridge_brakes_then_new_controller_resumes(ros_domain: int) -> None:
    command_timeout = 0.1
    bridge = bridge_cmd(mode="realtime", command_timeout=command_timeout, timeout_policy="brake")
    with (
        managed(bridge, ros_domain, "bridge") as br,
        managed(
            controller_cmd(max_torque_rate=RATE), ros_domain, "controller1", **crash_victim_env()
        ) as ctl1,
        RosClient(ros_domain) as client,
    ):
        rec = record_topics(client).listen_commands().listen_states().listen_status()
        rec.wait_status(lambda s: s["state"] == "running", 30.0, "running")
        rec.wait_commands(300, 30.0)
        # The states come from another process: matched later on a busy machine.
        client.wait_for(lambda: len(rec.states) >= 300, 30.0, "300 joint states")
        killed_at = time.time()  # the bridge's log stamps are on the system clock
        ctl1.kill()
        killed = len(rec.states)
        q_kill = rec.states[killed - 1].q
        stamp_kill = rec.states[killed - 1].stamp
        client.wait_for(
            lambda: rec.states[-1].stamp >= stamp_kill + 2.0, 30.0, "2 s of braked simulation"
        )
        # The reaction is measured in simulated time, from the last state the dead controller
        # answered to the step the brake took over: how long the arm ran on its own. (Wall
        # time from the kill also counts the time slices a busy machine withheld from the
        # bridge, during which the arm does not move either; it is printed.) A lagging
        # controller may have tripped the watchdog before the kill and resumed: the last
        # event counts, and no command of the dead one may lift it (a late-read one is
        # refused by its answer tag).
        text = wait_output(br, r"no valid command for", 5.0)
        events = lines_matching(text, r"no valid command for|torque control resumed")
        line = events[-1]
        assert "no valid command" in line and "'brake'" in line, f"no brake at the end: {events}"
        braked_at = float(re.search(r"from t = (\d+\.\d+) s", line).group(1))  # type: ignore[union-attr]
        wall = float(re.search(r"\[(\d+\.\d+)\]", line).group(1))  # type: ignore[union-attr]
        reaction = braked_at - max(rec.answered)
        window = [s for s in rec.states[killed:] if s.stamp <= stamp_kill + 2.0]
        drift = float(np.max(np.abs(np.array([s.q for s in window]) - q_kill)))
        # Bound: the last command may be up to command_timeout old when it is read (older
        # ones are refused), the watchdog then waits command_timeout, and catching up after
        # a stall steps up to 50 ms without sleeping; 0.05 s more for time slices.
        assert 0.0 <= reaction <= 2 * command_timeout + 0.1, (
            f"brake {reaction:.3f} s of simulated time after the last answered state"
        )
        assert drift < 0.01, f"drift {drift} rad over 2 s with the brake"
        ctl1.stop()

        first_state = len(rec.states)
        restarted = time.monotonic()
        with managed(controller_cmd(max_torque_rate=RATE), ros_domain, "controller2") as ctl2:
            rec.listen_controller_state()
            rec.wait_status(
                lambda s: s["state"] == "running" and s["commands"] > 0,
                30.0,
                "new controller",
                since=restarted,
            )
            client.wait_for(lambda: len(rec.controller_states) >= 300, 30.0, "300 cycles")
            c0 = rec.controller_states[0]
            jump = np.abs(c0.tau - iiwa().g(c0.q))
            assert np.all(jump <= RATE * STEP + 0.05), f"first command − g(q) = {jump} Nm"
            held = np.array([s.q for s in rec.states[first_state:]])
            drift_after = float(np.max(np.abs(held - q_kill)))
            assert drift_after < 0.01, f"drift {drift_after} rad after the new controller"
            assert_no_traceback(ctl2)
        print(
            f"\nbrake engaged {reaction * 1e3:.0f} ms of simulated time after the last answered "
            f"state, logged {(wall - killed_at) * 1e3:.0f} ms (wall) after the kill "
            f"(command_timeout {command_timeout * 1e3:.0f} ms); "
            f"drift over 2 s {drift:.2e} rad; "
            f"new controller's first command − g(q): max {jump.max():.3f} Nm; "
            f"drift after the restart {drift_after:.2e} rad"
        )
        assert br.alive()
        assert_no_traceback(br)


# ---------------------------------------------------------------------- tracking fault
LINK = "lbr_iiwa_link_7"
MAX_ERROR = 0.1  # [rad]
#: d·Δt/B_ii < 1 on every joint (the iiwa's last link has B_77 ≈ 0.001 kg·m²)
FAULT_DAMPING = [5.0, 5.0, 5.0, 5.0, 2.0, 2.0, 0.5]


def push(pub: Publisher, force_y: float) -> None:
    msg = WrenchStamped()
    msg.header.frame_id = LINK
    msg.wrench.force.y = force_y
    pub.publish(msg)


def test_tracking_fault_latches_until_hold_or_new_trajectory(ros_domain: int) -> None:
    ctl_cmd = controller_cmd(
        max_tracking_error=MAX_ERROR, fault_damping=FAULT_DAMPING, max_torque_rate=RATE
    )
    with (
        managed(bridge_cmd(), ros_domain, "bridge") as br,
        managed(ctl_cmd, ros_domain, "controller") as ctl,
        RosClient(ros_domain) as client,
    ):
        rec = record_topics(client).listen_status().listen_controller_state()
        wrench = client.node.create_publisher(WrenchStamped, f"/{BRIDGE}/apply_wrench", 10)
        client.wait_for(lambda: wrench.get_subscription_count() > 0, 20.0, "apply_wrench")
        rec.wait_status(lambda s: s["state"] == "running", 30.0, "running")
        client.wait_for(lambda: len(rec.controller_states) > 50, 30.0, "cycles")
        traj = trajectory_publisher(client)
        latencies = []
        rests: list[float] = []  # simulated time from the fault to rest in the hold [s]

        for recovery in ("hold", "trajectory"):
            pushed_at = rec.controller_states[-1].stamp
            push(wrench, 80.0)
            status = rec.wait_status(lambda s: s["state"] == "fault", 30.0, "fault")
            push(wrench, 0.0)  # the obstacle is gone; the fault stays latched
            assert "tracking error" in status["fault_reason"], status

            # The status and the controller_state of one cycle arrive on two topics, in
            # either order: wait for the state that shows the error beyond the limit.
            def beyond(t0: float = pushed_at) -> ControllerSample | None:
                return next(
                    (
                        s
                        for s in rec.controller_states
                        if s.stamp > t0 and np.max(np.abs(s.e)) > MAX_ERROR
                    ),
                    None,
                )

            over = client.wait_for(
                beyond,
                10.0,
                "a controller_state beyond max_tracking_error",
            )
            latencies.append(over.stamp - pushed_at)
            # Hold with damping: a while later the arm is at rest and τ = g(q) − d·q̇. When
            # the push was cleared in simulated time is not known here (the recorder may
            # lag the loop), so the test waits for rest: 100 cycles in a row below
            # 0.05 rad/s, at least 1.5 s after the limit was crossed; a hold that kept
            # moving would time out.
            faulted = len(rec.controller_states)
            fault_seen = time.monotonic()

            def at_rest(n: int = faulted, t0: float = over.stamp) -> ControllerSample | None:
                tail = rec.controller_states[n:][-100:]
                if len(tail) < 100 or tail[-1].stamp < t0 + 1.5:
                    return None
                speed = max(float(np.max(np.abs(s.dq))) for s in tail)
                return tail[-1] if speed < 0.05 else None

            last = client.wait_for(at_rest, 60.0, "rest in the fault hold")
            rests.append(last.stamp - over.stamp)
            assert rests[-1] < 10.0, f"at rest only {rests[-1]:.1f} s after the fault"
            states_since = [st["state"] for t, st in rec.statuses if t > fault_seen]
            assert set(states_since) <= {"fault"}, f"the fault did not stay latched: {states_since}"
            assert rec.status["state"] == "fault", "the fault did not stay latched"
            expected = iiwa().g(last.q) - np.array(FAULT_DAMPING) * last.dq
            np.testing.assert_allclose(last.tau, expected, atol=1e-3)
            assert np.all(np.isfinite(last.tau))

            if recovery == "hold":
                reply = client.call(Trigger, f"/{CONTROLLER}/hold", Trigger.Request())
                assert reply.success, reply.message
            else:
                traj.publish(trajectory_msg(JOINTS, [0.5], [last.q + 0.02]))
            rec.wait_status(lambda s: s["state"] == "running", 10.0, f"recovery by {recovery}")
            # The status overtakes the controller_state backlog of the fault hold on a busy
            # machine, so recovery is found in the stream itself: from some cycle on, 100
            # cycles in a row within the limit (a fault hold far from the old reference
            # shows |e| ≈ 0.4 rad).
            recovered = len(rec.controller_states)

            def holding(n: int = recovered) -> bool:
                tail = rec.controller_states[n:][-100:]
                return len(tail) == 100 and all(np.max(np.abs(s.e)) < MAX_ERROR for s in tail)

            client.wait_for(holding, 30.0, f"100 cycles within the limit after {recovery}")
            error = float(np.max(np.abs(rec.controller_states[-1].e)))
            assert error < MAX_ERROR, f"error {error} rad after recovery by {recovery}"

        taus = np.array([s.tau for s in rec.controller_states])
        limit = np.asarray(iiwa().effort_limit)
        assert np.all(np.isfinite(taus)) and np.all(np.abs(taus) <= limit + TOL)
        print(
            f"\nfault latched {', '.join(f'{t * 1e3:.0f}' for t in latencies)} ms (sim) after "
            f"the 80 N push; reason: {status['fault_reason']}; at rest in the hold "
            f"{', '.join(f'{t:.2f}' for t in rests)} s (sim) after it; recovered by ~/hold and "
            "by a new trajectory"
        )
        assert br.alive() and ctl.alive()
        assert_no_traceback(ctl)


# ---------------------------------------------------------------------- reference jump
def test_reference_jump_is_rate_and_torque_limited(ros_domain: int) -> None:
    rate = 500.0
    limits = [150.0, 150.0, 100.0, 100.0, 50.0, 30.0, 30.0]
    ctl_cmd = controller_cmd(
        max_torque_rate=rate, torque_limits=limits, max_tracking_error=10.0, state_decimation=1
    )
    with (
        managed(bridge_cmd(), ros_domain, "bridge") as br,
        managed(ctl_cmd, ros_domain, "controller") as ctl,
        RosClient(ros_domain) as client,
    ):
        rec = record_topics(client).listen_commands().listen_status().listen_controller_state()
        rec.wait_status(lambda s: s["state"] == "running", 30.0, "running")
        pub = trajectory_publisher(client)
        client.wait_for(lambda: len(rec.controller_states) > 20, 30.0, "cycles")
        start = len(rec.controller_states)
        far = np.array(HOME) + np.array([0.8, 0.6, 0.8, 0.6, 0.8, 0.6, 0.8])
        # 0.8 rad in 0.1 s: 8 rad/s, just inside the URDF's 10 rad/s (a faster jump is
        # refused by the trajectory checks before it reaches the torque filter).
        pub.publish(trajectory_msg(JOINTS, [0.1], [far]))
        client.wait_for(
            lambda: len(rec.controller_states) > start + 800, 90.0, "0.8 s after the jump"
        )
        samples = rec.controller_states[start - 1 :]
        tau = np.array([s.tau for s in samples])
        dt = np.diff([s.stamp for s in samples])
        assert np.all(dt > 0)
        dtau = np.abs(np.diff(tau, axis=0))
        peak_rate = float(np.max(dtau / dt[:, None]))
        assert np.all(dtau <= rate * dt[:, None] + TOL), f"peak {peak_rate:.1f} Nm/s > {rate}"
        commands = rec.command_array()
        assert np.all(np.isfinite(commands))
        assert np.all(np.abs(commands) <= np.array(limits) + TOL)
        assert np.all(np.abs(tau) <= np.array(limits) + TOL)
        # The scenario has teeth: the law asked for more than the rate limit allows.
        assert peak_rate > 0.9 * rate, f"the rate limit never engaged ({peak_rate:.1f} Nm/s)"
        print(
            f"\nreference jump: peak |dτ/dt| {peak_rate:.1f} Nm/s (limit {rate}), "
            f"peak |τ|/limit {np.max(np.abs(tau) / limits):.3f}, {len(samples)} cycles checked"
        )
        assert br.alive() and ctl.alive()
        assert_no_traceback(ctl)


# ---------------------------------------------------------------------- lockstep sync
def test_lockstep_applies_each_answer_to_the_next_step(ros_domain: int) -> None:
    """A late answer must not leave the loop running on old states: the torque the bridge
    applies in step k (the effort it reports with state k+1) is the controller's answer to
    state k. Every multi-step lag is a delay in the loop (10 steps = 10 ms with keep-last
    10 queues), which destabilises stiff damping on the light wrist joints."""
    with (
        managed(bridge_cmd(), ros_domain, "bridge") as br,
        managed(controller_cmd(), ros_domain, "controller") as ctl,
        RosClient(ros_domain) as client,
    ):
        rec = record_topics(client).listen_states().listen_status().listen_controller_state()
        rec.wait_status(lambda s: s["state"] == "running", 30.0, "running")
        trajectory_publisher(client).publish(trajectory_msg(JOINTS, [2.0], [np.array(HOME) + 0.3]))

        def judged() -> list[StateSample]:
            """The joint states whose answer could have been read already: the readers of
            the two topics run at their own pace, a loaded machine lets one trail."""
            if not rec.controller_states:
                return []
            newest = round(rec.controller_states[-1].stamp / STEP)
            return [s for s in rec.states if round(s.stamp / STEP) - 1 <= newest]

        client.wait_for(
            lambda: len(rec.controller_states) > 1200 and len(judged()) > 1000,
            90.0,
            "1200 cycles and 1000 joint states with their answers read",
        )
        answers = {round(s.stamp / STEP): s.tau for s in rec.controller_states}
        lags = []
        for state in judged()[-1000:]:
            k = round(state.stamp / STEP)
            lag = next(
                (
                    d
                    for d in range(0, 30)
                    if k - d in answers and np.array_equal(answers[k - d], state.effort)
                ),
                None,
            )
            lags.append(lag)
        in_step = lags.count(1) / len(lags)
        worst = max((x for x in lags if x is not None), default=None)
        print(
            f"\nlockstep: {in_step:.1%} of steps apply the answer to the previous state; "
            f"largest lag {worst} steps"
        )
        assert in_step >= 0.9, (
            f"only {in_step:.1%} of steps applied the answer to the state before; "
            f"lags seen: { {x: lags.count(x) for x in set(lags)} }"
        )
        assert br.alive() and ctl.alive()
