"""The payload at runtime (core/payload.py, RobotModel.with_payload, Controller.apply_config)
against closed forms: the weight and inertia of a rigid load mapped through Jacobians."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from jointctl_ros.core import robots
from jointctl_ros.core.config import load
from jointctl_ros.core.controller import Controller
from jointctl_ros.core.exceptions import ConfigError
from jointctl_ros.core.payload import Payload, inertia_problem
from jointctl_ros.dashboard.inputs import InputError, parse_status
from test.support.models import iiwa, panda

GRAVITY = 9.81
DT = 1e-3
Q0 = np.array([0.3, 0.5, -0.2, -1.2, 0.4, 0.8, 0.6])
COM = (0.02, -0.03, 0.08)
#: a box-like inertia with products, about its centre of mass [kg m²]
INERTIA = (0.02, 0.001, -0.002, 0.03, 0.0015, 0.025)


def _placement(model: pin.Model, q: np.ndarray, frame: str) -> pin.SE3:
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return data.oMf[model.getFrameId(frame)]


def _point_height(model: pin.Model, q: np.ndarray, frame: str, com: np.ndarray) -> float:
    return float(_placement(model, q, frame).act(com)[2])


@pytest.mark.parametrize(("robot", "frame"), [("iiwa", "lbr_iiwa_link_7"), ("panda", "panda_hand")])
def test_the_rebuilt_models_gravity_is_the_loads_weight_through_its_jacobian(
    robot: str, frame: str
) -> None:
    base = {"iiwa": iiwa, "panda": panda}[robot]()
    mass = 1.7
    loaded = base.with_payload(Payload(mass, frame, COM, INERTIA))
    q = Q0 if robot == "iiwa" else np.array([0.2, -0.5, 0.1, -2.0, 0.3, 1.6, 0.8])
    # Independent reference: g = ∂V/∂q of the load's potential m·g·z_com(q), by central
    # differences of forward kinematics (the inertia carries no weight).
    com = np.array(COM)
    pm = base.pinocchio_model
    grad = np.zeros(base.n)
    for i in range(base.n):
        h = np.zeros(base.n)
        h[i] = 1e-6
        up, down = _point_height(pm, q + h, frame, com), _point_height(pm, q - h, frame, com)
        grad[i] = (up - down) / 2e-6
    np.testing.assert_allclose(loaded.g(q), base.g(q) + mass * GRAVITY * grad, atol=1e-6)
    assert loaded.payload == Payload(mass, frame, COM, INERTIA)
    assert base.payload is None and base.with_payload(None).payload is None
    np.testing.assert_allclose(loaded.with_payload(None).g(q), base.g(q), atol=1e-12)


def test_the_rebuilt_mass_matrix_adds_the_loads_mass_and_rotated_inertia() -> None:
    base = panda()
    frame, mass = "panda_hand", 0.8  # panda_hand is turned by −45° about z on its joint
    loaded = base.with_payload(Payload(mass, frame, COM, INERTIA))
    q = np.array([0.2, -0.5, 0.1, -2.0, 0.3, 1.6, 0.8])
    # B_load = m J_vᵀ J_v + J_ωᵀ (R I Rᵀ) J_ω with J_v the Jacobian of the CoM point.
    placement = _placement(base.pinocchio_model, q, frame)
    R = placement.rotation
    J = base.frame_jacobian(q, frame)
    r = R @ np.array(COM)
    skew = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
    Jv, Jw = J[:3] - skew @ J[3:], J[3:]
    inertia = Payload(mass, frame, COM, INERTIA).inertia_matrix()
    expected = mass * Jv.T @ Jv + Jw.T @ (R @ inertia @ R.T) @ Jw
    np.testing.assert_allclose(loaded.B(q) - base.B(q), expected, atol=1e-10)


def test_the_default_frame_is_the_records_end_effector_or_the_chains_last_link() -> None:
    config, model = load({"payload.mass": 1.0})
    assert config.payload is not None and config.payload.frame == "lbr_iiwa_link_7"
    assert model.payload == config.payload
    assert load({"urdf_path": "panda", "payload.mass": 1.0})[0].payload.frame == "panda_link8"  # type: ignore[union-attr]
    # No record: the child link of the last controlled joint.
    xml = robots.urdf_path("iiwa").read_text()
    described = load({"robot_description": xml, "payload.mass": 1.0})[0]
    assert described.payload is not None and described.payload.frame == "lbr_iiwa_link_7"
    assert load({})[0].payload is None and load({"payload.mass": 0.0})[1].payload is None


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"payload.mass": -0.5}, r"^payload\.mass: must be finite and ≥ 0 kg"),
        ({"payload.mass": float("nan")}, r"^payload\.mass: must be finite"),
        ({"payload.com": [0.0, float("inf"), 0.0]}, r"^payload\.com: must be 3 finite"),
        ({"payload.com": [0.0, 0.1]}, r"^payload\.com: must be 3 finite"),
        ({"payload.inertia": [0.1, 0, 0, 0.1, 0]}, r"^payload\.inertia: must be 6 finite"),
        (
            {"payload.inertia": [0.1, 0.2, 0.0, 0.1, 0.0, 0.1]},
            r"^payload\.inertia: must be positive semi-definite",
        ),
        (
            {"payload.inertia": [0.01, 0.0, 0.0, 0.01, 0.0, 0.05]},
            r"^payload\.inertia: breaks the triangle inequality.*0\.05 kg·m² > 0\.02 kg·m²",
        ),
        ({"payload.frame": "no_such_link"}, r"^payload\.frame: must be a link of the URDF"),
    ],
)
def test_a_non_physical_payload_is_refused_naming_the_parameter_and_the_old_one_stays(
    change: dict, message: str
) -> None:
    config, model = load({"law": "inverse_dynamics"})
    c = Controller(config, model)
    loaded = config.with_changes({"payload.mass": 2.0, "payload.com": [0, 0, 0.1]}, model)
    c.apply_config(loaded)
    with pytest.raises(ConfigError, match=message):
        loaded.with_changes({"payload.mass": 1.0, **change}, c.model)
    assert c.config.payload == c.model.payload == Payload(2.0, "lbr_iiwa_link_7", (0, 0, 0.1))


def test_the_triangle_inequality_holds_for_real_bodies_and_a_rod_is_its_edge() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):  # random point clouds: their inertia about the CoM is always valid
        points, masses = rng.normal(size=(5, 3)), rng.uniform(0.1, 1.0, 5)
        points -= np.average(points, axis=0, weights=masses)
        second = (masses[:, None, None] * points[:, :, None] * points[:, None, :]).sum(axis=0)
        assert inertia_problem(np.trace(second) * np.eye(3) - second) is None
    assert inertia_problem(np.diag([1.0, 1.0, 0.0])) is None  # a thin rod along z


def test_a_runtime_payload_swaps_the_model_under_the_rate_limit() -> None:
    config, model = load({"law": "inverse_dynamics", "max_torque_rate": 50.0})
    c = Controller(config, model)
    zeros = np.zeros(7)
    t = 0.0
    for _ in range(5):
        c.update(t, Q0, zeros)
        t += DT
    before = c.command.copy()
    np.testing.assert_allclose(before, model.g(Q0), atol=1e-9)
    loaded = config.with_changes({"payload.mass": 3.0, "payload.com": [0.0, 0.0, 0.1]}, model)
    new_model = c.model_for(loaded)
    assert new_model is not c.model and c.model_for(config) is c.model
    c.apply_config(loaded, new_model)
    assert c.model is new_model and c.law.model is new_model
    assert c.status()["payload"] == {
        "mass": 3.0,
        "com": [0.0, 0.0, 0.1],
        "frame": "lbr_iiwa_link_7",
    }
    target = new_model.g(Q0)
    previous, steps = before, 0
    while not np.allclose(c.command, target, atol=1e-9):
        command = c.update(t, Q0, zeros)
        assert command is not None
        assert np.max(np.abs(command - previous)) <= 50.0 * DT + 1e-9
        previous, t, steps = command.copy(), t + DT, steps + 1
        assert steps < 1000
    assert steps > 1  # the jump was larger than one rate step: the limit did the work
    c.apply_config(config)  # load removed: back to the URDF's model
    assert c.model.payload is None and c.status()["payload"]["mass"] == 0.0


def test_the_dashboard_reads_the_payload_from_status() -> None:
    status = parse_status(
        '{"state": "running", "payload": {"mass": 1.5, "com": [0, 0, 0.1], "frame": "tool"}}'
    )
    assert (status.payload_mass, status.payload_com, status.payload_frame) == (
        1.5,
        (0.0, 0.0, 0.1),
        "tool",
    )
    assert parse_status('{"state": "running"}').payload_mass == 0.0
    for bad, field in [
        ('"payload": 3', "'payload' must be an object"),
        ('"payload": {"mass": -1}', "'payload.mass' must be a number >= 0"),
        ('"payload": {"com": [0, 0]}', "'payload.com' must be 3 finite numbers"),
        ('"payload": {"frame": 7}', "'payload.frame' must be a string"),
    ]:
        with pytest.raises(InputError, match=field):
            parse_status("{" + bad + "}")
