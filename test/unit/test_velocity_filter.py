"""The q̇ low-pass (jointctl_ros.core.velocity_filter) alone, in the cycle, and its docs table."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from jointctl_ros.core import velocity_filter
from jointctl_ros.core.config import load
from jointctl_ros.core.controller import Controller
from jointctl_ros.core.exceptions import ConfigError
from jointctl_ros.core.laws import make_law
from jointctl_ros.core.reference import Reference
from jointctl_ros.paths import SOURCE_ROOT as REPO
from test.support.names import PD_GAINS

Q0 = np.array([0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0])
DT = 1e-3


def make(**params: object) -> Controller:
    config, model = load({"law": "pd_gravity", **PD_GAINS, **params})
    return Controller(config, model)


def test_step_response_is_exact_for_any_interval() -> None:
    """y = 1 − exp(−2π f_c t) at every sample, however irregular the intervals."""
    cutoff = np.array([10.0, 50.0, 0.0])
    f = velocity_filter.VelocityFilter(cutoff)
    f.apply(np.zeros(3), 0.0)
    rng = np.random.default_rng(1)
    t = 0.0
    for dt in rng.uniform(2e-4, 3e-3, 200):
        t += dt
        out = f.apply(np.ones(3), float(dt))
        expected = np.where(cutoff > 0, 1.0 - np.exp(-2.0 * math.pi * cutoff * t), 1.0)
        np.testing.assert_allclose(out, expected, rtol=1e-9, atol=1e-12)
    assert out[2] == 1.0  # f_c = 0: that joint is not filtered


def test_sine_lag_and_gain_are_the_stated_ones() -> None:
    """A 5 Hz sine through a 20 Hz filter at 1 kHz: phase lag and gain of the formula."""
    fc, freq = 20.0, 5.0
    f = velocity_filter.VelocityFilter(np.array([fc]))
    t = np.arange(4000) * DT
    out = np.array([f.apply(np.array([math.sin(2 * math.pi * freq * s)]), DT)[0] for s in t])
    tail = slice(2000, 4000)  # ten periods, long after the start transient
    phase = 2 * math.pi * freq * t[tail]
    basis = np.column_stack([np.sin(phase), np.cos(phase)])
    (s, c), *_ = np.linalg.lstsq(basis, out[tail], rcond=None)
    lag = -math.atan2(c, s)
    assert lag == pytest.approx(velocity_filter.phase_lag(fc, freq, DT), abs=1e-6)
    assert lag == pytest.approx(math.radians(13.2), abs=math.radians(0.05))
    a, w = math.exp(-2 * math.pi * fc * DT), 2 * math.pi * freq * DT
    gain = (1 - a) / abs(1 - a * complex(math.cos(w), -math.sin(w)))
    assert math.hypot(s, c) == pytest.approx(gain, rel=1e-6)


def test_off_by_default_and_the_measured_velocity_goes_through() -> None:
    c = make()
    assert c.velocity_filter is None
    dq = np.linspace(-0.3, 0.3, 7)
    c.update(0.0, Q0, dq)
    c.update(DT, Q0, -dq)
    np.testing.assert_array_equal(c.dq, -dq)


def test_the_law_sees_the_filtered_velocity() -> None:
    """The command is the law's torque at the filtered q̇ (D term and ė alike)."""
    fc = 30.0
    c = make(max_torque_rate=math.inf, **{"velocity_filter.cutoff": fc})
    law = make_law("pd_gravity", c.model, {k.split(".", 1)[1]: v for k, v in PD_GAINS.items()})
    expect = np.zeros(7)
    rng = np.random.default_rng(2)
    for k in range(50):
        dq = rng.normal(0.0, 0.2, 7)
        a = math.exp(-2 * math.pi * fc * DT)
        expect = dq.copy() if k == 0 else a * expect + (1 - a) * dq
        command = c.update(k * DT, Q0, dq)
        assert command is not None
        np.testing.assert_allclose(c.dq, expect, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(c.de, -expect, rtol=1e-12, atol=1e-15)
        if k:
            ref = Reference.zeros(7)
            ref.q[:] = Q0
            np.testing.assert_allclose(command, law.compute(Q0, expect, ref), atol=1e-9)


def test_restart_of_the_stream_is_not_filtered_against_the_stale_state() -> None:
    c = make(state_timeout=0.2, **{"velocity_filter.cutoff": 5.0})
    for k in range(20):
        c.update(k * DT, Q0, np.full(7, 0.5), wall_time=k * DT)
    assert c.check_stale(now_wall=1.0)
    c.update(100.0, Q0, np.full(7, -0.1), wall_time=1.01)
    np.testing.assert_array_equal(c.dq, np.full(7, -0.1))


def test_runtime_cutoff_change_continues_from_the_filtered_value() -> None:
    c = make(**{"velocity_filter.cutoff": 5.0})
    for k in range(20):
        c.update(k * DT, Q0, np.full(7, 1.0))
    before = c.dq.copy()
    c.apply_config(c.config.with_changes({"velocity_filter.cutoff": 10.0}, c.model))
    c.update(20 * DT, Q0, np.full(7, 1.0))
    a = math.exp(-2 * math.pi * 10.0 * DT)
    np.testing.assert_allclose(c.dq, a * before + (1 - a), rtol=1e-12)
    c.apply_config(c.config.with_changes({"velocity_filter.cutoff": 0.0}, c.model))
    assert c.velocity_filter is None


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (-1.0, "entry 0 must be ≥ 0"),
        (math.inf, "entry 0 is not finite"),
        (2e6, "entry 0 must be <= 1e"),
        ([1.0, 2.0], "one per joint"),
    ],
)
def test_bad_cutoff_is_refused(value: object, message: str) -> None:
    with pytest.raises(ConfigError, match=f"velocity_filter.cutoff: .*{message}"):
        load({"velocity_filter.cutoff": value})


def test_docs_lag_table_is_the_formula() -> None:
    """docs/controller.md's table of the filter's phase lag at 1 kHz."""
    text = (REPO / "docs" / "controller.md").read_text()
    row = r"^\| (\d+) Hz \| ([\d.]+)° \| ([\d.]+)° \| ([\d.]+)° \| ([\d.]+) ms \|$"
    rows = re.findall(row, text, re.M)
    assert len(rows) >= 4
    for cutoff, *lags, delay in rows:
        fc = float(cutoff)
        for f, stated in zip((1.0, 5.0, 10.0), lags, strict=True):
            assert float(stated) == pytest.approx(
                math.degrees(velocity_filter.phase_lag(fc, f, DT)), abs=0.051
            )
        lag1 = velocity_filter.phase_lag(fc, 1.0, DT)
        assert float(delay) == pytest.approx(1e3 * lag1 / (2 * math.pi), abs=0.0051)


def test_switching_the_filter_at_runtime_stays_within_the_rate_limit() -> None:
    """On noisy q̇ the filter changes the D term; switching it on or off is a torque step
    the rate limit bounds, like any other change."""
    rate = 20.0  # [Nm/s]
    c = make(max_torque_rate=rate, **{"pd_gravity.kd": 1.0})
    rng = np.random.default_rng(3)
    previous, jumps = None, []
    for k in range(300):
        if k == 100:
            c.apply_config(c.config.with_changes({"velocity_filter.cutoff": 5.0}, c.model))
        if k == 200:
            c.apply_config(c.config.with_changes({"velocity_filter.cutoff": 0.0}, c.model))
        command = c.update(k * DT, Q0, rng.normal(0.0, 0.005, 7))
        assert command is not None
        if previous is not None:
            jumps.append(float(np.max(np.abs(command - previous))))
        previous = command.copy()
    assert max(jumps) <= rate * DT * (1 + 1e-9)
    # the unfiltered noise keeps the rate limit busy; the filtered q̇ does not
    assert np.mean(jumps[100:199]) < 0.5 * np.mean(jumps[:99])
