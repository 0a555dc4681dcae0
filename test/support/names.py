"""What the tests run and address: the iiwa set-up, node names and topic names."""

from __future__ import annotations

from jointctl_ros.core import robots

ROBOT = "iiwa"
URDF = str(robots.urdf_path(ROBOT))
JOINTS: tuple[str, ...] = robots.default_joints(ROBOT)
N = len(JOINTS)
#: a pose well inside the limits with a large gravity torque on joints 2 and 4 [rad]
HOME = (0.0, 0.5, 0.0, -1.0, 0.0, 0.6, 0.0)
#: a bent pose away from singularities and limits, with real gravity load: the start
#: pose of config/iiwa.yaml, where the whole-loop tests begin [rad]
Q0 = (0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0)

CONTROLLER = "joint_space_controller"
BRIDGE = "sim_bridge"
COMMANDS = "effort_controller/commands"
JOINT_STATES = "joint_states"

#: PD + g gains the controller accepts on the iiwa at 1 kHz for tests that do not care
#: about the gains: the law's default kp = 100 Nm/rad with kd = 1 Nm·s/rad (its default
#: kd = 10 makes the light wrist unstable, which the discrete stability check refuses)
PD_GAINS = {"pd_gravity.kp": 100.0, "pd_gravity.kd": 1.0}
