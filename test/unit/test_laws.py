"""The three control laws against the seed's formulas, composed explicitly from B, C, g."""

from __future__ import annotations

import re

import numpy as np
import pytest

from jointctl_ros.core.exceptions import ConfigError
from jointctl_ros.core.laws import (
    LAWS,
    ControlLaw,
    Impedance,
    InverseDynamics,
    PDGravity,
    check_law_class,
    make_law,
    registered,
    tracking_laws,
)
from jointctl_ros.core.laws.impedance import static_deflection
from jointctl_ros.core.model import RobotModel
from jointctl_ros.core.reference import Reference
from test.support.models import ROBOTS


def _case(model: RobotModel, seed: int, moving: bool = True):
    rng = np.random.default_rng(seed)
    q = model.random_configuration(rng)
    dq = rng.uniform(-1, 1, model.n)
    ref = Reference(
        model.random_configuration(rng),
        rng.uniform(-1, 1, model.n) if moving else np.zeros(model.n),
        rng.uniform(-3, 3, model.n) if moving else np.zeros(model.n),
    )
    return rng, q, dq, ref


@pytest.mark.parametrize("seed", range(4))
def test_pd_gravity_is_eq_54(model: RobotModel, seed: int) -> None:
    rng, q, dq, ref = _case(model, seed)
    kp, kd = rng.uniform(10, 200, model.n), rng.uniform(1, 20, model.n)
    law = PDGravity(model, {"kp": kp, "kd": kd})
    expected = model.g(q) + kp * (ref.q - q) + kd * (ref.dq - dq)
    np.testing.assert_allclose(law.compute(q, dq, ref), expected, atol=1e-9)
    # The seed's law (q̇_d = 0): g + K_P e − K_D q̇.
    ref.dq[:] = 0
    seed_law = model.g(q) + np.diag(kp) @ (ref.q - q) - np.diag(kd) @ dq
    np.testing.assert_allclose(law.compute(q, dq, ref), seed_law, atol=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_inverse_dynamics_is_eqs_59_60(model: RobotModel, seed: int) -> None:
    rng, q, dq, ref = _case(model, seed)
    omega, zeta = rng.uniform(5, 40, model.n), rng.uniform(0.3, 2, model.n)
    law = InverseDynamics(model, {"omega": omega, "zeta": zeta})
    KP, KD = np.diag(omega**2), np.diag(2 * zeta * omega)
    y = ref.ddq + KP @ (ref.q - q) + KD @ (ref.dq - dq)
    explicit = model.B(q) @ y + model.C(q, dq) @ dq + model.g(q)
    np.testing.assert_allclose(law.compute(q, dq, ref), explicit, atol=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_impedance_is_the_general_law(model: RobotModel, seed: int) -> None:
    rng, q, dq, ref = _case(model, seed)
    K, D, M = (
        rng.uniform(10, 200, model.n),
        rng.uniform(1, 30, model.n),
        rng.uniform(0.1, 2, model.n),
    )
    law = Impedance(model, {"stiffness": K, "damping": D, "inertia": M})
    Minv = np.linalg.inv(np.diag(M))
    y = ref.ddq + Minv @ (np.diag(K) @ (ref.q - q) + np.diag(D) @ (ref.dq - dq))
    explicit = model.B(q) @ y + model.C(q, dq) @ dq + model.g(q)
    np.testing.assert_allclose(law.compute(q, dq, ref), explicit, atol=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_impedance_reduces_to_the_seed_formula_for_a_stationary_reference(
    model: RobotModel, seed: int
) -> None:
    _, q, dq, ref = _case(model, seed, moving=False)
    M_d, D_d, K_d = np.diag([0.5] * model.n), np.diag([5.0] * model.n), np.diag([50.0] * model.n)
    law = make_law("impedance", model, {"stiffness": 50.0, "damping": 5.0, "inertia": 0.5})
    # The seed's snippet, line for line in its own notation.
    e = q - ref.q
    v = dq - ref.dq
    seed_tau = (
        model.B(q) @ np.linalg.solve(M_d, (K_d @ (-e) - D_d @ v)) + model.C(q, dq) @ dq + model.g(q)
    )
    np.testing.assert_allclose(law.compute(q, dq, ref), seed_tau, atol=1e-9)


@pytest.mark.parametrize("name", sorted(LAWS))
def test_gravity_compensated_by_driver_leaves_out_g(model: RobotModel, name: str) -> None:
    _, q, dq, ref = _case(model, 7)
    with_g = make_law(name, model)
    without_g = make_law(name, model, gravity_compensated_by_driver=True)
    np.testing.assert_allclose(
        with_g.compute(q, dq, ref) - without_g.compute(q, dq, ref), model.g(q), atol=1e-9
    )


@pytest.mark.parametrize("name", sorted(LAWS))
def test_at_rest_on_the_reference_every_law_gives_gravity(model: RobotModel, name: str) -> None:
    q = model.random_configuration(np.random.default_rng(1))
    law = make_law(name, model)
    np.testing.assert_allclose(
        law.compute(q, np.zeros(model.n), Reference.hold(q)), model.g(q), atol=1e-9
    )


@pytest.mark.parametrize("name", sorted(LAWS))
def test_errors_given_by_the_caller_give_the_same_torque(model: RobotModel, name: str) -> None:
    """compute_into with the caller's [q_d − q; q̇_d − q̇] is the law computed alone."""
    _, q, dq, ref = _case(model, 5)
    law = make_law(name, model)
    errors = np.concatenate([ref.q - q, ref.dq - dq])
    given = law.compute_into(q, dq, ref, np.zeros(model.n), errors.copy())
    np.testing.assert_array_equal(given, law.compute(q, dq, ref))
    # The caller's array is read, never written.
    np.testing.assert_array_equal(errors, np.concatenate([ref.q - q, ref.dq - dq]))


def test_compute_into_writes_in_place_and_compute_allocates() -> None:
    model = ROBOTS["iiwa"]()
    _, q, dq, ref = _case(model, 2)
    law = make_law("inverse_dynamics", model)
    out = np.zeros(model.n)
    result = law.compute_into(q, dq, ref, out)
    assert result is out
    first = law.compute(q, dq, ref)
    second = law.compute(q, dq, ref)
    assert first is not second
    np.testing.assert_array_equal(first, out)


def test_static_deflection_formula() -> None:
    model = ROBOTS["iiwa"]()
    q = model.random_configuration(np.random.default_rng(0))
    tau = np.linspace(-5, 5, model.n)
    K, M = np.full(model.n, 80.0), np.full(model.n, 0.4)
    pred = static_deflection(model, q, tau, K, M)
    np.testing.assert_allclose(np.diag(K) @ pred, np.diag(M) @ np.linalg.solve(model.B(q), tau))


@pytest.mark.parametrize(
    ("name", "gains", "message"),
    [
        (
            "pd_gravity",
            {"kp": [1, 2, 3]},
            "pd_gravity.kp: must be a scalar or a list of 7 values (one per joint) (got [1, 2, 3])",
        ),
        ("pd_gravity", {"kd": -1.0}, "pd_gravity.kd: entry 0 must be > 0 (got -1.0)"),
        (
            "inverse_dynamics",
            {"omega": float("nan")},
            "inverse_dynamics.omega: entry 0 is not finite (got nan)",
        ),
        ("inverse_dynamics", {"zeta": 0.0}, "inverse_dynamics.zeta: entry 0 must be > 0 (got 0.0)"),
        (
            "impedance",
            {"inertia": "heavy"},
            "impedance.inertia: must be a number or a list of numbers (got 'heavy')",
        ),
        (
            "impedance",
            {"stifness": 3.0},
            "impedance.stifness: unknown gain; known: stiffness, damping, inertia (got 3.0)",
        ),
        (
            "inverse_dynamics",
            {"omega": 1e200},
            "inverse_dynamics.omega: is out of range: a gain derived from it overflows"
            " (got 1e+200)",
        ),
        ("impedance", {"inertia": 1e-320}, "impedance.inertia: is out of range"),
        (
            "computed_torque",
            {},
            "law: must be one of pd_gravity, inverse_dynamics, impedance, hand_guiding (got "
            "'computed_torque')",
        ),
    ],
)
def test_bad_gains_are_refused_with_a_precise_message(name: str, gains: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(message)) as info:
        make_law(name, ROBOTS["iiwa"](), gains)
    assert info.value.parameter == message.split(":")[0]


def test_gains_are_read_only() -> None:
    law = make_law("pd_gravity", ROBOTS["iiwa"](), {"kp": 50.0})
    with pytest.raises(ValueError):
        law.gains()["kp"][0] = 1.0


@pytest.mark.parametrize("name", sorted(tracking_laws()))
def test_each_preset_gives_the_error_dynamics_it_promises(model: RobotModel, name: str) -> None:
    """ë + 2ζω ė + ω² e = 0 around q0, read from the law's own error rates."""
    q0 = model.random_configuration(np.random.default_rng(3))
    B_q0 = model.B(q0)
    for omega, zeta, inertia in ((10.0, 1.0, 1.0), (20.0, 0.5, 0.3)):
        law = make_law(name, model, LAWS[name].preset(B_q0, omega, zeta, inertia))
        k, d = law.error_rates(np.diag(B_q0))
        np.testing.assert_allclose(k, omega**2, rtol=1e-12)
        np.testing.assert_allclose(d, 2.0 * zeta * omega, rtol=1e-12)


def test_the_presets_of_the_shipped_laws() -> None:
    B = np.diag([2.0, 0.5, 0.01])
    assert PDGravity.preset(B, 10.0, 0.5) == {"kp": [200.0, 50.0, 1.0], "kd": [20.0, 5.0, 0.1]}
    assert InverseDynamics.preset(B, 10.0, 0.5, 3.0) == {"omega": 10.0, "zeta": 0.5}
    assert Impedance.preset(B, 10.0, 0.5, 0.5) == {
        "stiffness": 50.0,
        "damping": 5.0,
        "inertia": 0.5,
    }


@pytest.mark.parametrize("name", sorted(LAWS))
def test_each_gain_states_the_rule_the_law_enforces(name: str) -> None:
    for gain, (default, doc) in LAWS[name].parameters.items():
        make_law(name, ROBOTS["iiwa"](), {gain: default})
        if doc.endswith(", ≥ 0"):
            make_law(name, ROBOTS["iiwa"](), {gain: 0.0})
            refused, rule = -1.0, "≥ 0"
        else:
            assert doc.endswith(", > 0"), doc
            refused, rule = 0.0, "> 0"
        with pytest.raises(ConfigError, match=re.escape(f"{name}.{gain}: entry 0 must be {rule}")):
            make_law(name, ROBOTS["iiwa"](), {gain: refused})


def test_labels_and_colours_tell_the_laws_apart() -> None:
    assert len({cls.label for cls in LAWS.values()}) == len(LAWS)
    assert len({cls.color.lower() for cls in LAWS.values()}) == len(LAWS)
    for cls in LAWS.values():
        check_law_class(cls)


class _Incomplete(PDGravity):
    name = "incomplete"


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"name": "Bad Name"}, "_Incomplete.name = 'Bad Name': must match"),
        ({"label": ""}, "_Incomplete.label = '': must be a non-empty text"),
        ({"color": "red"}, "_Incomplete.color = 'red': must look like #rrggbb"),
        ({"parameters": {}}, "_Incomplete.parameters: must map each gain"),
        ({"parameters": {"kp": 1.0, "kd": 1.0}}, "_Incomplete.parameters['kp'] = 1.0"),
        ({"damping_gain": "d"}, "_Incomplete.damping_gain = 'd': must name one of its"),
    ],
)
def test_a_law_that_declares_too_little_is_not_registered(
    changes: dict[str, object], message: str
) -> None:
    cls = type("_Incomplete", (_Incomplete,), changes)
    with pytest.raises(TypeError, match=re.escape(message)), registered(cls):
        pass
    assert set(LAWS) == {"pd_gravity", "inverse_dynamics", "impedance", "hand_guiding"}


def test_a_law_without_presets_is_not_registered() -> None:
    class NoPreset(ControlLaw):
        name = "no_preset"
        _set_gains = PDGravity._set_gains
        gains = PDGravity.gains
        _torque = PDGravity._torque

    with pytest.raises(TypeError, match="NoPreset: implements no preset"):
        check_law_class(NoPreset)
    with (
        pytest.raises(ValueError, match="'pd_gravity' is registered already"),
        registered(PDGravity),
    ):
        pass
