"""The safety layer: clamp, rate limit, non-finite rejection, tracking-error latch."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jointctl_ros.core.exceptions import ConfigError, StateError
from jointctl_ros.core.safety import TorqueFilter, TrackingMonitor, check_finite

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


class _ReferenceFilter:
    """The filter's rules written out plainly, one joint at a time: NaN/Inf -> last
    value, clip to ±limit, then clip to last ± rate·min(Δt, max_step_dt)."""

    def __init__(self, limit: np.ndarray, rate: np.ndarray, max_step_dt: float = 0.01) -> None:
        self.limit, self.rate, self.max_step_dt = limit, rate, max_step_dt
        self.last: list[float] | None = None
        self.nonfinite_count = 0
        self.clamped = self.rate_limited = False

    def reset(self, tau: np.ndarray | None) -> None:
        if tau is None:
            self.last = None
        else:
            self.last = [
                min(max(t if np.isfinite(t) else 0.0, -lim), lim)
                for t, lim in zip(tau, self.limit, strict=True)
            ]

    def apply(self, tau: np.ndarray, dt: float) -> np.ndarray:
        held = self.last if self.last is not None else [0.0] * len(tau)
        if not all(np.isfinite(t) for t in tau):
            self.nonfinite_count += 1
        out = []
        self.clamped = self.rate_limited = False
        for i, t in enumerate(tau):
            v = float(t) if np.isfinite(t) else held[i]
            v = min(max(v, -self.limit[i]), self.limit[i])
            if abs(v) >= self.limit[i]:
                self.clamped = True
            if self.last is not None:
                step_dt = min(dt if np.isfinite(dt) and dt > 0 else 0.0, self.max_step_dt)
                step = self.rate[i] * step_dt if step_dt > 0 or self.rate[i] < np.inf else np.inf
                lo, hi = self.last[i] - step, self.last[i] + step
                if v < lo or v > hi:
                    self.rate_limited = True
                    v = min(max(v, lo), hi)
            out.append(v)
        self.last = out
        return np.array(out)


@pytest.mark.parametrize("rate", [800.0, np.inf, [800.0, np.inf, 50.0, 1e5, 800.0, 1.0, 800.0]])
def test_filter_matches_a_plain_reference(rate: float | list[float]) -> None:
    rng = np.random.default_rng(4)
    limit = np.array([40.0, 40.0, 10.0, 40.0, 5.0, 40.0, 40.0])
    rates = np.broadcast_to(np.asarray(rate, dtype=float), (7,))
    f, ref = TorqueFilter(limit, rates), _ReferenceFilter(limit, rates)
    assert not f.clamped and not f.rate_limited
    out = np.empty(7)
    for k in range(3000):
        tau = rng.normal(0.0, 30.0, 7)
        if k % 37 == 0:
            tau[k % 7] = (np.nan, np.inf, -np.inf)[k % 3]
        if k % 101 == 0:
            tau[:] = np.nan
        dt = (1e-3, 0.0, -1.0, 0.5, np.nan)[k % 5] if k % 9 == 0 else 1e-3
        if k % 500 == 0:
            reset = None if k % 1000 == 0 else tau
            f.reset(reset)
            ref.reset(reset)
        expected = ref.apply(tau, dt)
        if k % 2:
            got = f.apply(tau.copy(), dt)
        else:  # the controller's form: into a reused buffer, which may alias tau
            out[:] = tau
            got = f.apply(out, dt, out=out)
        np.testing.assert_array_equal(got, expected, err_msg=f"step {k}")
        assert (f.clamped, f.rate_limited, f.nonfinite_count) == (
            ref.clamped,
            ref.rate_limited,
            ref.nonfinite_count,
        ), k
        np.testing.assert_array_equal(f.last, expected)
        if k % 3:  # the loop's form: the next window computed ahead, for the same Δt
            f.prepare()


@pytest.mark.filterwarnings("ignore:overflow encountered")
def test_huge_finite_torques_are_clamped_not_counted_as_non_finite() -> None:
    f = TorqueFilter(LIMIT)
    tau = np.array([1.7e308, 1.7e308, 0.5])  # finite, but the sum overflows
    np.testing.assert_array_equal(f.apply(tau, 1e-3), [10, 5, 0.5])
    assert f.nonfinite_count == 0 and f.clamped


def _finite_error(values: np.ndarray) -> str:
    """The StateError text check_finite raises for ``values`` ('' if it accepts them)."""
    try:
        check_finite("position", values, [f"j{i}" for i in range(len(values))])
    except StateError as exc:
        return str(exc)
    return ""


@pytest.mark.filterwarnings("ignore:overflow encountered")
def test_check_finite_names_the_first_bad_joint() -> None:
    assert _finite_error(np.ones(7)) == ""
    assert _finite_error(np.zeros(0)) == ""
    values = np.ones(7)
    values[3] = values[4] = 1.7e308  # finite, but the sum overflows: must still pass
    assert _finite_error(values) == ""
    for bad in (np.nan, np.inf, -np.inf):
        values = np.ones(7)
        values[3], values[5] = bad, np.nan
        assert _finite_error(values) == f"position of joint 'j3' is not finite ({bad})"
