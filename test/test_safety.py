"""The safety layer: clamp, rate limit, non-finite rejection, tracking-error latch."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jointctl_ros.exceptions import ConfigError, StateError
from jointctl_ros.safety import TorqueFilter, TrackingMonitor, check_finite

LIMIT = np.array([10.0, 5.0, 1.0])


def test_clamp_to_effort_limits() -> None:
    f = TorqueFilter(LIMIT)
    out = f.apply(np.array([100.0, -100.0, 0.5]), dt=0.001)
    np.testing.assert_array_equal(out, [10.0, -5.0, 0.5])
    assert f.clamped


def test_rate_limit_per_step() -> None:
    f = TorqueFilter(LIMIT, max_torque_rate=1000.0)
    f.reset(np.zeros(3))
    out = f.apply(np.array([5.0, -5.0, 0.5]), dt=0.001)
    np.testing.assert_allclose(out, [1.0, -1.0, 0.5])
    assert f.rate_limited
    out = f.apply(np.array([5.0, -5.0, 0.5]), dt=0.001)
    np.testing.assert_allclose(out, [2.0, -2.0, 0.5])


def test_a_long_gap_does_not_license_a_jump() -> None:
    f = TorqueFilter(LIMIT, max_torque_rate=100.0, max_step_dt=0.01)
    f.reset(np.zeros(3))
    out = f.apply(np.array([10.0, 5.0, 1.0]), dt=5.0)
    np.testing.assert_allclose(out, [1.0, 1.0, 1.0])


def test_repeated_or_backwards_stamp_allows_no_change() -> None:
    f = TorqueFilter(LIMIT, max_torque_rate=100.0)
    f.reset(np.array([1.0, 1.0, 0.0]))
    for dt in (0.0, -1.0, float("nan")):
        np.testing.assert_allclose(f.apply(np.array([9.0, -5.0, 1.0]), dt=dt), [1.0, 1.0, 0.0])


def test_without_rate_limit_a_zero_dt_passes_through() -> None:
    f = TorqueFilter(LIMIT)
    f.reset(np.zeros(3))
    np.testing.assert_allclose(f.apply(np.array([3.0, 2.0, 0.1]), dt=0.0), [3.0, 2.0, 0.1])


def test_non_finite_entries_hold_the_last_value() -> None:
    f = TorqueFilter(LIMIT)
    f.apply(np.array([1.0, 2.0, 0.3]), dt=0.001)
    out = f.apply(np.array([np.nan, np.inf, 0.4]), dt=0.001)
    np.testing.assert_array_equal(out, [1.0, 2.0, 0.4])
    assert f.nonfinite_count == 1


def test_configuration_errors() -> None:
    with pytest.raises(ConfigError, match=re.escape("torque_limits: entry 1 must be > 0")):
        TorqueFilter([1.0, 0.0])
    with pytest.raises(ConfigError, match=re.escape("max_torque_rate: entry 0 is not finite")):
        TorqueFilter([1.0, 1.0], [np.nan, 1.0])
    with pytest.raises(ValueError, match="max_step_dt must be finite and > 0"):
        TorqueFilter([1.0], max_step_dt=0.0)


@settings(max_examples=300, deadline=None)
@given(
    taus=st.lists(
        st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=3, max_size=3),
        min_size=1,
        max_size=20,
    ),
    dts=st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=20, max_size=20),
    rate=st.one_of(st.just(float("inf")), st.floats(1e-3, 1e6)),
)
def test_output_is_always_finite_and_within_limits(
    taus: list[list[float]], dts: list[float], rate: float
) -> None:
    f = TorqueFilter(LIMIT, max_torque_rate=rate)
    for tau, dt in zip(taus, dts, strict=False):
        out = f.apply(np.array(tau), dt)
        assert np.all(np.isfinite(out))
        assert np.all(np.abs(out) <= LIMIT)


def test_tracking_monitor_latches_until_cleared() -> None:
    m = TrackingMonitor([0.1, 0.2], ["a", "b"])
    assert not m.check(np.array([0.05, -0.19]))
    assert m.check(np.array([0.0, -0.25]))
    assert m.reason == "tracking error of joint 'b' is -0.25 rad, beyond max_tracking_error 0.2 rad"
    assert m.check(np.array([0.0, 0.0]))  # latched
    m.clear()
    assert not m.check(np.array([0.0, 0.0]))
    assert m.check(np.array([np.nan, 0.0]))


def test_check_finite_names_the_joint() -> None:
    check_finite("position", np.array([1.0, 2.0]), ["a", "b"])
    with pytest.raises(StateError, match=re.escape("velocity of joint 'b' is not finite (nan)")):
        check_finite("velocity", np.array([1.0, np.nan]), ["a", "b"])
