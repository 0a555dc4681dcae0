"""RobotModel against dynamics identities and independent references."""

from __future__ import annotations

import numpy as np
import pytest

from jointctl_ros.core import robots
from jointctl_ros.core.exceptions import ModelError
from jointctl_ros.core.model import RobotModel
from jointctl_ros.core.payload import Payload
from test.support.models import ROBOTS

SEEDS = range(5)


def _state(model: RobotModel, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return model.random_configuration(rng), rng.uniform(-1, 1, model.n), rng.uniform(-2, 2, model.n)


def test_joint_selection_and_limits() -> None:
    m = ROBOTS["panda"]()
    assert m.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    assert m.n == 7
    np.testing.assert_allclose(m.effort_limit, [87, 87, 87, 87, 12, 12, 12])
    np.testing.assert_allclose(m.position_upper[3], 0.0)
    np.testing.assert_allclose(m.velocity_limit[:4], 2.175)
    assert not m.effort_limit.flags.writeable


@pytest.mark.parametrize("seed", SEEDS)
def test_rnea_equals_explicit_composition(model: RobotModel, seed: int) -> None:
    q, dq, y = _state(model, seed)
    explicit = model.B(q) @ y + model.C(q, dq) @ dq + model.g(q)
    np.testing.assert_allclose(model.rnea(q, dq, y), explicit, atol=1e-9)
    # Without gravity: the same pass gives B y + C q̇.
    np.testing.assert_allclose(
        model.rnea(q, dq, y, gravity=False), explicit - model.g(q), atol=1e-9
    )


@pytest.mark.parametrize("seed", SEEDS)
def test_mass_matrix_symmetric_positive_definite(model: RobotModel, seed: int) -> None:
    q, _, _ = _state(model, seed)
    B = model.B(q)
    np.testing.assert_array_equal(B, B.T)
    assert np.linalg.eigvalsh(B).min() > 0


@pytest.mark.parametrize("seed", SEEDS)
def test_Bdot_minus_2C_is_skew_symmetric(model: RobotModel, seed: int) -> None:
    q, dq, _ = _state(model, seed)
    h = 1e-6
    # Ḃ = dB/dt along q̇, by a central difference.
    B_dot = (model.B(q + h * dq) - model.B(q - h * dq)) / (2 * h)
    N = B_dot - 2 * model.C(q, dq)
    assert np.abs(N + N.T).max() < 1e-6 * max(1.0, np.abs(N).max())
    # ...and it is not trivially zero, so the check has teeth.
    assert np.abs(N).max() > 1e-3


@pytest.mark.parametrize("seed", SEEDS)
def test_gravity_is_gradient_of_potential_energy(model: RobotModel, seed: int) -> None:
    q, _, _ = _state(model, seed)
    h = 1e-6
    grad = np.empty(model.n)
    for i in range(model.n):
        dq = np.zeros(model.n)
        dq[i] = h
        grad[i] = (model.potential_energy(q + dq) - model.potential_energy(q - dq)) / (2 * h)
    np.testing.assert_allclose(model.g(q), grad, atol=1e-6)


def test_forward_dynamics_inverts_rnea(model: RobotModel) -> None:
    q, dq, ddq = _state(model, 11)
    np.testing.assert_allclose(
        model.forward_dynamics(q, dq, model.rnea(q, dq, ddq)), ddq, atol=1e-8
    )


def test_joint_order_is_the_users() -> None:
    joints = robots.default_joints("iiwa")
    forward = RobotModel.from_urdf(robots.urdf_path("iiwa"), joints)
    backward = RobotModel.from_urdf(robots.urdf_path("iiwa"), joints[::-1])
    q, dq, y = _state(forward, 3)
    np.testing.assert_allclose(
        backward.rnea(q[::-1], dq[::-1], y[::-1]), forward.rnea(q, dq, y)[::-1]
    )
    np.testing.assert_allclose(backward.B(q[::-1]), forward.B(q)[::-1, ::-1])
    np.testing.assert_allclose(backward.C(q[::-1], dq[::-1]), forward.C(q, dq)[::-1, ::-1])
    np.testing.assert_allclose(backward.g(q[::-1]), forward.g(q)[::-1])
    np.testing.assert_allclose(backward.position_upper, forward.position_upper[::-1])


def test_urdf_from_xml_string_equals_file() -> None:
    path = robots.urdf_path("iiwa")
    from_text = RobotModel.from_urdf(path.read_text())
    q, dq, y = _state(from_text, 4)
    np.testing.assert_allclose(from_text.rnea(q, dq, y), ROBOTS["iiwa"]().rnea(q, dq, y))


def test_locked_fingers_position_changes_dynamics_slightly() -> None:
    open_ = ROBOTS["panda"]()
    closed = RobotModel.from_urdf(robots.urdf_path("panda"), robots.default_joints("panda"))
    q, _, _ = _state(open_, 2)
    assert 0 < np.abs(open_.g(q) - closed.g(q)).max() < 0.1


_TWO_LINK = """<robot name="two_link">
<link name="base"/>
<link name="l1"><inertial><origin xyz="0.5 0 0"/><mass value="1"/>
  <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
<link name="l2"><inertial><origin xyz="0.5 0 0"/><mass value="1"/>
  <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 1 0"/>
  <limit lower="-3" upper="3" effort="10" velocity="5"/></joint>
<joint name="j2" type="continuous"><parent link="l1"/><child link="l2"/>
  <origin xyz="1 0 0"/><axis xyz="0 1 0"/></joint>
</robot>"""


@pytest.mark.parametrize("theta", [0.0, 1.0, np.pi / 2])
def test_a_locked_continuous_joint_is_locked_at_its_angle(theta: float) -> None:
    # Two 1 kg links, COMs 0.5 m from their joints, arm horizontal (q1 = 0). The second
    # link's COM sits at x = 1 + 0.5 cos θ (rotation about y tips it out of the plane).
    m = RobotModel.from_urdf(_TWO_LINK, ["j1"], {"j2": theta})
    expected = -9.81 * (0.5 + 1.0 + 0.5 * np.cos(theta))
    np.testing.assert_allclose(m.g([0.0]), [expected], atol=1e-12)


def test_payload_adds_the_point_mass_weight() -> None:
    base = ROBOTS["iiwa"]()
    mass, frame = 2.0, "lbr_iiwa_link_7"
    loaded = RobotModel.from_urdf(
        robots.urdf_path("iiwa"), payload=Payload(mass, frame, (0, 0, 0.1))
    )
    q, _, _ = _state(base, 5)
    # Independent reference: the weight m·g of the point mass mapped by the Jacobian of
    # the point where it sits.
    R = _frame_rotation(base, q, frame)
    p_local = np.array([0, 0, 0.1])
    J = base.frame_jacobian(q, frame)
    J_point = J[:3] - _skew(R @ p_local) @ J[3:]
    expected = base.g(q) + J_point.T @ np.array([0, 0, mass * 9.81])
    np.testing.assert_allclose(loaded.g(q), expected, atol=1e-9)


def _frame_rotation(model: RobotModel, q: np.ndarray, frame: str) -> np.ndarray:
    import pinocchio as pin

    m = model.pinocchio_model
    d = m.createData()
    pin.framesForwardKinematics(m, d, q)
    return np.array(d.oMf[m.getFrameId(frame)].rotation)


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"urdf": "/nonexistent/robot.urdf"}, "URDF file not found: /nonexistent/robot.urdf"),
        ({"urdf": "<robot name='x'><link name='a'/>"}, "URDF does not parse"),
        (
            {"joints": ["lbr_iiwa_joint_1", "elbow"]},
            "joint 'elbow' is not a movable joint of the URDF",
        ),
        (
            {"joints": ["lbr_iiwa_joint_1", "lbr_iiwa_joint_1"]},
            "joint 'lbr_iiwa_joint_1' is listed twice",
        ),
        ({"joints": []}, "joints: at least one controlled joint is needed"),
        (
            {"joints": ["lbr_iiwa_joint_1"], "locked_positions": {"lbr_iiwa_joint_1": 0.0}},
            "joint 'lbr_iiwa_joint_1' is both controlled and locked",
        ),
        ({"locked_positions": {"nope": 0.0}}, "locked joint 'nope' is not a movable joint"),
        (
            {"payload": Payload(-1.0, "lbr_iiwa_link_7")},
            "payload mass must be finite and > 0 kg, got -1.0",
        ),
        ({"payload": Payload(1.0, "no_such_link")}, "payload frame 'no_such_link' is not a frame"),
        (
            {"payload": Payload(1.0, "lbr_iiwa_link_7", (0, 0, np.nan))},
            "payload com must be 3 finite",
        ),
    ],
)
def test_model_errors_name_the_problem(kwargs: dict, message: str) -> None:
    kwargs = {"urdf": robots.urdf_path("iiwa"), **kwargs}
    with pytest.raises(ModelError, match=_escape(message)):
        RobotModel.from_urdf(**kwargs)


def _escape(text: str) -> str:
    import re

    return re.escape(text)
