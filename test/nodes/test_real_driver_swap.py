"""The controller runs unchanged against a driver that is not the PyBullet bridge."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jointctl_ros.core import robots
from jointctl_ros.core.model import RobotModel
from test.support.commands import loop_controller_cmd, python_module_cmd
from test.support.integrator_driver import EXTRA_JOINT
from test.support.loop import running_loop, trajectory_msg
from test.support.names import JOINTS, Q0

# test/support/integrator_driver.py integrates the pinocchio model itself and publishes
# joint_states in a different joint order with an extra joint, as a ros2_control
# joint_state_broadcaster may; the controller must map by name and command in its own order.
# The second test plays a Franka/KUKA-style driver that adds g(q) itself.

HOLD = 1.0  # [s] simulated


def driver_cmd(*extra: str) -> list[str]:
    return python_module_cmd(
        "test.support.integrator_driver",
        "--initial-positions",
        *map(str, Q0),
        "--lockstep-timeout",
        "1.0",
        *extra,
    )


def loaded_libraries(pid: int) -> str:
    return Path(f"/proc/{pid}/maps").read_text()


def test_controller_holds_and_tracks_on_a_non_pybullet_driver(ros_domain: int) -> None:
    with running_loop(
        ros_domain,
        driver_cmd(),
        loop_controller_cmd("inverse_dynamics"),
        driver_name="integrator_driver",
    ) as loop:
        rec = loop.recorder
        driver = loop.processes[0]
        assert "pybullet" not in loaded_libraries(driver.pid)
        # The driver's order really differs from the controller's, with a joint it lacks.
        published = rec.state_names
        assert published is not None
        assert EXTRA_JOINT in published and published != list(JOINTS)

        t0 = rec.sim_time
        rec.wait_sim_time(t0 + HOLD)
        _t, q = rec.joint_states(t0, t0 + HOLD)
        drift = float(np.abs(q - np.array(Q0)).max())
        assert drift < 1e-3, f"drift {drift:.2e} rad while holding"

        goal = np.array(Q0) + np.array([0.3, -0.2, 0.3, 0.2, -0.3, 0.2, 0.3])
        via = (np.array(Q0) + goal) / 2 + 0.05
        msg = trajectory_msg(JOINTS, [1.0, 2.0], [via, goal], [(goal - Q0) / 2, np.zeros(7)])
        sent = loop.commander.send(msg)
        end = rec.wait_sim_time(sent + 2.3)
        motion = rec.trace(sent, sent + 2.0)
        _t, q = rec.joint_states(end - 0.2, end)  # best effort: some may be dropped
        max_e = float(np.abs(motion.e).max())
        final = float(np.abs(q[-1] - goal).max())
        print(
            f"integrator driver, inverse dynamics: max |e| {max_e:.2e} rad, final {final:.2e} rad"
        )
        assert max_e < 2e-3
        assert final < 1e-4  # exact model, no engine mismatch: converges tightly
        loop.assert_alive()


def test_gravity_compensated_by_driver_holds_the_arm(ros_domain: int) -> None:
    controller = loop_controller_cmd("pd_gravity", gravity_compensated_by_driver=True)
    with running_loop(
        ros_domain, driver_cmd("--add-gravity"), controller, driver_name="integrator_driver"
    ) as loop:
        rec = loop.recorder
        t0 = rec.sim_time
        rec.wait_sim_time(t0 + HOLD)
        _t, q = rec.joint_states(t0, t0 + HOLD)
        drift = float(np.abs(q - np.array(Q0)).max())
        hold = rec.trace(t0, t0 + HOLD)
        # The controller leaves g(q) out: at rest its command is ~0, while g(Q0) is not.
        g = RobotModel.from_urdf(robots.urdf_path("iiwa"), JOINTS).g(np.array(Q0))
        print(f"driver adds g: drift {drift:.2e} rad, max |τ| {np.abs(hold.tau).max():.2e} Nm")
        assert np.abs(g).max() > 10.0
        assert np.abs(hold.tau).max() < 1e-3 * np.abs(g).max()
        assert drift < 1e-3
        loop.assert_alive()
