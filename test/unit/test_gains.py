"""Gain validation and the (ω, ζ) helpers."""

from __future__ import annotations

import re

import numpy as np
import pytest

from jointctl_ros.core.exceptions import ConfigError
from jointctl_ros.core.gains import inertia_scaled_pd_gains, joint_vector, kp_kd_from_frequency


def test_scalar_broadcasts_and_result_is_read_only() -> None:
    v = joint_vector("x.kp", 3.0, 4)
    np.testing.assert_array_equal(v, [3, 3, 3, 3])
    assert not v.flags.writeable


@pytest.mark.parametrize(
    ("value", "kwargs", "message"),
    [
        ([1, 2], {}, "x.kp: must be a scalar or a list of 3 values (one per joint) (got [1, 2])"),
        ([[1, 2, 3]], {}, "x.kp: must be a scalar or a list of 3 values (one per joint)"),
        ([1, float("inf"), 3], {}, "x.kp: entry 1 is not finite"),
        ([1, float("nan"), 3], {"allow_inf": True}, "x.kp: entry 1 is not finite"),
        ([1, -float("inf"), 3], {"allow_inf": True}, "x.kp: entry 1 is not finite"),
        ([1, 0, 3], {}, "x.kp: entry 1 must be > 0 (got [1, 0, 3])"),
        ([1, -2, 3], {"allow_zero": True}, "x.kp: entry 1 must be ≥ 0"),
        (None, {}, "x.kp: must be a number or a list of numbers (got None)"),
        ("abc", {}, "x.kp: must be a number or a list of numbers (got 'abc')"),
    ],
)
def test_bad_values_are_refused(value: object, kwargs: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(message)) as info:
        joint_vector("x.kp", value, 3, **kwargs)  # type: ignore[arg-type]
    assert info.value.parameter == "x.kp"
    assert info.value.value is value


def test_zero_and_inf_when_allowed() -> None:
    np.testing.assert_array_equal(joint_vector("d", [0, 1], 2, allow_zero=True), [0, 1])
    assert np.isinf(joint_vector("r", np.inf, 2, allow_inf=True)).all()


def test_gains_from_frequency() -> None:
    kp, kd = kp_kd_from_frequency([2.0, 10.0], [0.5, 1.0])
    np.testing.assert_allclose(kp, [4.0, 100.0])
    np.testing.assert_allclose(kd, [2.0, 20.0])


def test_inertia_scaled_gains_use_the_diagonal() -> None:
    B = np.array([[2.0, 0.3], [0.3, 0.01]])
    kp, kd = inertia_scaled_pd_gains(B, 10.0, 1.0)
    np.testing.assert_allclose(kp, [200.0, 1.0])
    np.testing.assert_allclose(kd, [40.0, 0.2])
