"""The loopback rule in process: an unset or empty discovery range becomes LOCALHOST, a
range the user chose stays."""

from __future__ import annotations

import pytest

from jointctl_ros.ros.discovery import LOCAL_RANGE, RANGE_ENV, confine_discovery


@pytest.mark.parametrize(
    ("given", "used"),
    [(None, LOCAL_RANGE), ("", LOCAL_RANGE), ("SUBNET", "SUBNET"), ("OFF", "OFF")],
)
def test_the_loopback_rule_fills_in_only_an_unset_range(given: str | None, used: str) -> None:
    env = {} if given is None else {RANGE_ENV: given}
    assert confine_discovery(env) == used
    assert env[RANGE_ENV] == used
