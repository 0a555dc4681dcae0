"""Whole loop, topic level: a payload set at runtime and the hand-guiding law, on a bridge
that carries the load the controller is told of."""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.srv import SetParametersAtomically

from jointctl_ros.ros.parameter_msgs import parameter_msg
from test.support.commands import loop_bridge_cmd, loop_controller_cmd
from test.support.domains import claim_domain
from test.support.loop import assert_continuous, running_loop

MASS, OFFSET = 0.5, [0.0, 0.0, 0.05]  # the load on lbr_iiwa_link_7 [kg], [m]
RATE_LIMIT = 1000.0  # max_torque_rate [Nm/s], as shipped
LINK = "lbr_iiwa_link_7"
CONTROLLER = "/joint_space_controller"


def test_a_runtime_payload_removes_the_offset_and_hand_guiding_floats() -> None:
    bridge = loop_bridge_cmd(payload_mass=MASS, payload_offset=OFFSET)
    controller = loop_controller_cmd("inverse_dynamics", max_torque_rate=RATE_LIMIT)
    with claim_domain() as domain, running_loop(domain, bridge, controller) as loop:
        rec, client = loop.recorder, loop.client
        wrench = client.node.create_publisher(WrenchStamped, "/sim_bridge/apply_wrench", 10)
        client.wait_for(lambda: wrench.get_subscription_count() > 0, 20.0, "apply_wrench")
        t0 = rec.sim_time
        unknown = rec.trace(rec.wait_sim_time(t0 + 1.5) - 0.3)
        e_unknown = float(np.abs(unknown.e).max())

        # The load, whole, in one request.
        request = SetParametersAtomically.Request()
        request.parameters = [
            parameter_msg("payload.mass", MASS),
            parameter_msg("payload.com", OFFSET),
        ]
        reply = client.call(
            SetParametersAtomically, f"{CONTROLLER}/set_parameters_atomically", request
        )
        assert reply.result.successful, reply.result.reason
        status = rec.wait_status(
            lambda s: s.get("payload", {}).get("mass") == MASS, 10.0, "the payload on ~/status"
        )
        assert status["payload"] == {"mass": MASS, "com": OFFSET, "frame": LINK}
        changed = rec.sim_time
        settled = rec.wait_sim_time(changed + 1.5)
        known = rec.trace(settled - 0.3, settled)
        e_known = float(np.abs(known.e).max())
        # No torque step beyond the rate limit across the swap.
        assert_continuous(rec.trace(t0 + 1.0, settled), RATE_LIMIT * (1 + 1e-9), what="tau")
        # A non-physical load is refused naming the parameter; the one in force stays.
        request.parameters = [parameter_msg("payload.inertia", [0.1, 0.0, 0.0, 0.1, 0.0, 0.5])]
        reply = client.call(
            SetParametersAtomically, f"{CONTROLLER}/set_parameters_atomically", request
        )
        assert not reply.result.successful and "payload.inertia" in reply.result.reason

        # Hand guiding: it floats where it is, moves under a push, stays where let go.
        [result] = loop.commander.set_parameters({"law": "hand_guiding"})
        assert result.successful, result.reason
        rec.wait_status(lambda s: s.get("law") == "hand_guiding", 10.0, "law hand_guiding")
        start = rec.sim_time
        rest = rec.trace(start, rec.wait_sim_time(start + 1.0))
        drift_rest = float(np.abs(rest.q - rest.q[0]).max())
        push = WrenchStamped()
        push.header.frame_id = LINK
        push.wrench.force.y = 5.0  # [N]
        wrench.publish(push)
        pushed = rec.sim_time
        client.wait_for(
            lambda: np.abs(rec.trace(pushed).q[-1] - rest.q[-1]).max() > 0.02,
            30.0,
            "the push to move the arm by 20 mrad",
        )
        push.wrench.force.y = 0.0
        wrench.publish(push)
        released = rec.sim_time
        # D_i = 5 s⁻¹ · B_ii(q0): after 3 s the speed is down by far more than e⁻⁵.
        let_go = rec.trace(released + 3.0, rec.wait_sim_time(released + 4.0))
        drift_after = float(np.abs(let_go.q - let_go.q[0]).max())
        moved = float(np.abs(let_go.q[-1] - rest.q[-1]).max())
        peak = float(np.abs(rec.trace(pushed, released + 3.0).dq).max())
        final = float(np.abs(let_go.dq[-200:]).max())
        assert rec.status["state"] == "running"  # no tracking fault, however far it went

        # Back to a law with stiffness: it holds where the arm was left.
        [result] = loop.commander.set_parameters({"law": "inverse_dynamics"})
        assert result.successful, result.reason
        rec.wait_status(lambda s: s.get("law") == "inverse_dynamics", 10.0, "law back")
        # The hold starts at the cycle the switch took effect: the first whose reference
        # is no longer the one hand guiding left standing. The recorder's clock may lag
        # that cycle on a busy machine, so it is found in the samples, not from it.
        stale = let_go.q_d[-1]

        def switched() -> float | None:
            after = rec.trace(released, allow_empty=True)
            moved_on = np.flatnonzero(np.any(after.q_d != stale, axis=1))
            return float(after.t[moved_on[0]]) if moved_on.size else None

        client.wait_for(lambda: switched() is not None, 10.0, "the hold's new reference")
        back = switched()
        assert back is not None
        held = rec.trace(back, rec.wait_sim_time(back + 0.5))
        loop.assert_alive()
    print(
        f"payload unknown: max |e| {e_unknown:.3g} rad, known: {e_known:.3g} rad; hand "
        f"guiding: drift at rest {drift_rest:.3g} rad/1 s, moved {moved:.3g} rad, drift "
        f"3-4 s after release {drift_after:.3g} rad, speed {peak:.3g} -> {final:.3g} rad/s"
    )
    assert e_unknown > 0.03  # the mismatch of docs/experiments.md, measured here
    assert e_known < 1e-5  # the exact model's level
    assert drift_rest < 1e-5
    # Undamped, it would coast on at the speed it had at release; damped, the slowest mode
    # of B⁻¹D (2.5 s⁻¹ at the start pose) has taken that down by e⁻⁷ or more.
    assert moved > 0.02 and final < 0.01 * peak and drift_after < 0.02 * moved
    assert float(np.abs(held.q - held.q[0]).max()) < 1e-3
    assert float(np.abs(held.e).max()) < 2e-3
