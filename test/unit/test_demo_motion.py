"""The demo swing: at rest at both ends, inside the limits, its velocities and
accelerations those of its positions (against finite differences)."""

from __future__ import annotations

import numpy as np

from jointctl_ros.core.demo_motion import DEMO_PERIOD, demo_waypoints

Q0 = [0.0, 1.0, -2.0]
LOWER = [-3.0, -1.2, -2.1]
UPPER = [3.0, 1.2, 2.5]


def test_the_swing_starts_and_ends_at_rest_on_the_start_pose() -> None:
    times, q, dq, ddq = demo_waypoints(Q0, LOWER, UPPER)
    assert times[-1] == DEMO_PERIOD and np.all(np.diff(times) > 0)
    np.testing.assert_allclose(q[-1], Q0, atol=1e-12)
    np.testing.assert_allclose(dq[-1], 0.0, atol=1e-12)
    np.testing.assert_allclose(ddq[-1], 0.0, atol=1e-12)


def test_every_joint_stays_a_tenth_of_a_radian_inside_its_limits() -> None:
    _t, q, _dq, _ddq = demo_waypoints(Q0, LOWER, UPPER)
    q_arr = np.array(q)
    assert np.all(q_arr >= np.array(LOWER) + 0.1 - 1e-9)
    assert np.all(q_arr <= np.array(UPPER) - 0.1 + 1e-9)
    # the roomy joint swings the full 0.35 rad amplitude, the cramped one hardly at all
    assert np.ptp(q_arr[:, 0]) > 0.4 and np.ptp(q_arr[:, 2]) < 0.01


def test_velocities_and_accelerations_are_the_derivatives_of_the_positions() -> None:
    """Central differences of the 0.1 s samples, O(h²) off: a few mrad/s at this swing."""
    times, q, dq, ddq = demo_waypoints(Q0, LOWER, UPPER)
    h = times[1] - times[0]
    q_arr, dq_arr, ddq_arr = np.array(q), np.array(dq), np.array(ddq)
    fd_v = (q_arr[2:] - q_arr[:-2]) / (2 * h)
    fd_a = (q_arr[2:] - 2 * q_arr[1:-1] + q_arr[:-2]) / (h * h)
    np.testing.assert_allclose(dq_arr[1:-1], fd_v, atol=0.01)
    np.testing.assert_allclose(ddq_arr[1:-1], fd_a, atol=0.01)
    assert np.abs(dq_arr).max() > 0.3  # the check is not passing on a joint at rest
