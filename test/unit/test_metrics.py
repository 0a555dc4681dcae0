"""The experiment metrics against hand-computed cases and the closed-form response."""

from __future__ import annotations

import math

import numpy as np
import pytest

from jointctl_ros.analysis.second_order import msd_response, step_overshoot
from jointctl_ros.experiments import metrics

T5 = np.arange(5.0)


def test_settling_time_is_the_sample_after_the_last_excursion() -> None:
    e = [1.0, 0.5, 0.03, 0.01, 0.0]  # 2% band = 0.02: outside at samples 0, 1, 2
    assert metrics.settling_time(T5, e)[0] == 3.0


def test_settling_time_counts_from_the_first_sample() -> None:
    t = T5 + 10.0
    assert metrics.settling_time(t, [1.0, 0.5, 0.03, 0.01, 0.0])[0] == 3.0


def test_settling_time_of_a_late_excursion_is_after_it() -> None:
    e = [1.0, 0.0, 0.0, 0.5, 0.0]  # back outside at sample 3
    assert metrics.settling_time(T5, e)[0] == 4.0


def test_settling_time_is_inf_when_still_outside_at_the_end() -> None:
    assert metrics.settling_time(T5, [1.0, 0.8, 0.6, 0.4, 0.2])[0] == math.inf


def test_settling_time_is_zero_when_always_inside_the_given_band() -> None:
    assert metrics.settling_time(T5, [0.01, 0.0, 0.0, 0.0, 0.0], e0=1.0)[0] == 0.0


def test_settling_time_per_column_and_nan_without_a_band() -> None:
    e = np.column_stack([[1.0, 0.5, 0.03, 0.01, 0.0], np.zeros(5), [-2.0, -0.1, 0.0, 0.0, 0.0]])
    out = metrics.settling_time(T5, e, band=0.1)  # bands 0.1, none, 0.2
    assert out[0] == 2.0
    assert math.isnan(out[1])
    assert out[2] == 1.0


def test_overshoot_is_the_excursion_past_zero_over_e0() -> None:
    assert metrics.overshoot([1.0, 0.2, -0.3, 0.1])[0] == pytest.approx(0.3)
    assert metrics.overshoot([-2.0, 1.0, 0.0])[0] == pytest.approx(0.5)
    assert metrics.overshoot([1.0, 0.5, 0.0])[0] == 0.0


def test_overshoot_of_the_closed_form_matches_the_formula() -> None:
    t = np.linspace(0.0, 3.0, 30001)
    for zeta in (0.2, 0.5, 0.8):
        e = msd_response(0.3, 0.0, 10.0, zeta, t)
        assert metrics.overshoot(e)[0] == pytest.approx(step_overshoot(zeta), abs=1e-6)


def test_settling_time_of_the_closed_form_critically_damped() -> None:
    # e(t)/e0 = (1 + ωt) exp(−ωt) = 0.02 at ωt = 5.8335 (solved by hand, Newton).
    omega = 10.0
    t = np.linspace(0.0, 2.0, 200001)
    e = msd_response(1.0, 0.0, omega, 1.0, t)
    assert metrics.settling_time(t, e)[0] == pytest.approx(0.58335, abs=1e-4)


def test_rms_and_max_abs_per_column() -> None:
    e = np.array([[3.0, 1.0], [-4.0, -1.0]])
    np.testing.assert_allclose(metrics.rms(e), [math.sqrt(12.5), 1.0])
    np.testing.assert_allclose(metrics.max_abs(e), [4.0, 1.0])
    assert metrics.rms_norm(np.array([[3.0, 4.0], [0.0, 0.0]])) == pytest.approx(math.sqrt(12.5))


def test_rms_of_a_sine_is_amplitude_over_root_two() -> None:
    t = np.linspace(0.0, 1.0, 10000, endpoint=False)
    assert metrics.rms(0.2 * np.sin(2 * math.pi * 3 * t))[0] == pytest.approx(0.2 / math.sqrt(2))


def test_final_value_averages_the_tail() -> None:
    assert metrics.final_value(T5, [0.0, 0.0, 1.0, 3.0, 5.0], tail=1.0)[0] == 4.0


def test_max_deviation_scales_by_the_initial_error() -> None:
    measured = np.array([[0.2, -0.1], [0.1, -0.05]])
    expected = np.array([[0.2, -0.1], [0.09, -0.06]])
    np.testing.assert_allclose(metrics.max_deviation(measured, expected, [0.2, -0.1]), [0.05, 0.1])


def test_largest_increase() -> None:
    assert metrics.largest_increase([3.0, 1.0, 2.0, 0.0]) == 1.0
    assert metrics.largest_increase([3.0, 2.0, 2.0, 1.0]) == 0.0
    assert metrics.largest_increase([1.0, 4.0, 0.0, 2.0]) == 3.0


def test_relative_error() -> None:
    assert metrics.relative_error([1.0, 1.0], [1.0, 0.0]) == 1.0
    assert metrics.relative_error([3.0, 4.0], [3.0, 4.0]) == 0.0


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: metrics.settling_time([0.0, 1.0], [1.0, 0.5, 0.1]), "t must have shape"),
        (lambda: metrics.settling_time([1.0, 0.0], [1.0, 0.5]), "strictly increasing"),
        (lambda: metrics.rms(np.zeros((0, 2))), "empty"),
        (lambda: metrics.rms(np.zeros((2, 2, 2))), "shape (m,) or (m, n)"),
        (lambda: metrics.max_deviation(np.zeros(3), np.zeros(4), 1.0), "differ in shape"),
        (lambda: metrics.relative_error([1.0], [0.0]), "zero prediction"),
    ],
)
def test_bad_input_is_named(call, message: str) -> None:
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        call()
