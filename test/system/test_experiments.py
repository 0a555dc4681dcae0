"""The experiments: each scenario's fast version through the real bridge and controller
(lockstep, own domain), asserting the seed's quantitative claims."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np
import pytest

from jointctl_ros.core.gains import inertia_floor
from jointctl_ros.experiments import cli, metrics
from jointctl_ros.experiments.context import ExperimentContext
from jointctl_ros.experiments.results import ScenarioResult
from jointctl_ros.experiments.scenarios import (
    compliance,
    limits,
    mismatch,
    regulation,
    tracking,
)


def context(tmp_path: Path, domain: int, *laws: str) -> ExperimentContext:
    ctx = ExperimentContext(output=tmp_path, fast=True, domain_id=domain, stream=None)
    if laws:
        ctx.laws = laws
    return ctx


def assert_checks(result: ScenarioResult) -> None:
    failed = [f"{c.claim}: {c.measured} (bound {c.relation} {c.bound})"
              for c in result.checks if not c.passed]  # fmt: skip
    assert not failed, failed


def test_regulation_pd_gravity_converges_and_v_never_rises(tmp_path: Path, ros_domain: int) -> None:
    result = regulation.run(context(tmp_path, ros_domain, "pd_gravity"))
    assert_checks(result)
    assert result.values["final_error/pd_gravity/0"] < 0.02 * result.values["e0/pd_gravity/0"]
    _t, v_model, v_topic = result.values["lyapunov/0"]
    assert v_model[-1] < 0.05 * v_model[0]  # it converged, V fell by far
    assert metrics.largest_increase(v_model) <= 1e-3 * v_model[0]
    np.testing.assert_allclose(v_topic, v_model, rtol=0, atol=1e-3 * v_model[0])
    assert (tmp_path / "regulation_lyapunov.png").stat().st_size > 10_000


def test_tracking_inverse_dynamics_beats_pd_gravity_tenfold(
    tmp_path: Path, ros_domain: int
) -> None:
    result = tracking.run(context(tmp_path, ros_domain, "pd_gravity", "inverse_dynamics"))
    assert_checks(result)
    (ratio,) = (v for k, v in result.values.items() if k.startswith("ratio/"))
    assert ratio <= 0.1


def test_damping_matches_the_analytic_response_through_the_cli(
    tmp_path: Path, ros_domain: int, capsys: pytest.CaptureFixture[str]
) -> None:
    code = cli.main(
        ["damping", "--fast", "--output", str(tmp_path), "--domain-id", str(ros_domain)]
    )
    # the bridge's own count, read from /diagnostics, is reported with the results
    assert re.search(r"lockstep misses: \d+ \(", capsys.readouterr().out)
    rows = list(csv.DictReader((tmp_path / "checks.csv").open()))
    assert len(rows) == 6
    for row in rows:
        assert float(row["measured"]) <= float(row["bound"]), row
    assert code == 0
    table = list(csv.DictReader((tmp_path / "damping.csv").open()))
    assert [float(r["ζ"]) for r in table] == [0.5, 1.0, 2.0]
    for r in table:
        assert float(r["max |e − e_analytic| / |e0| [%]"]) <= 2.0
    assert (tmp_path / "metrics.md").read_text().count("![") == 1


def test_compliance_deflection_matches_the_prediction(tmp_path: Path, ros_domain: int) -> None:
    result = compliance.run(context(tmp_path, ros_domain, "impedance"))
    assert_checks(result)
    soft = result.values["deflection/K_d = 100"]
    stiff = result.values["deflection/K_d = 400"]
    assert soft > 1e-3  # the push really bent the arm
    # ∝ 1/K_d up to the change of B(q) and J(q) with the (larger) soft deflection
    assert stiff == pytest.approx(soft / 4.0, rel=0.1)


def test_mismatch_grows_the_error_and_compensation_removes_it(
    tmp_path: Path, ros_domain: int
) -> None:
    result = mismatch.run(context(tmp_path, ros_domain, "inverse_dynamics"))
    assert_checks(result)
    assert result.values["growth/payload 0.5 kg/inverse_dynamics"] > 2.0
    # friction compensated with the bridge's own coefficients: back near the exact model
    assert result.values["growth/friction/inverse_dynamics"] > 100.0
    assert result.values["ratio/friction, compensation on/inverse_dynamics"] < 2.0


def test_limits_cut_the_overshoot_into_the_margin(tmp_path: Path, ros_domain: int) -> None:
    result = limits.run(context(tmp_path, ros_domain))
    assert_checks(result)
    depth = {k.split("/", 1)[1]: v for k, v in result.values.items() if k.startswith("depth/")}
    off, on = (
        depth["to the margin's edge, soft limits off"],
        depth["to the margin's edge, soft limits on"],
    )
    assert on < 0.75 * off
    assert (tmp_path / "limits.png").stat().st_size > 10_000


def test_integral_removes_the_offset_an_unmodelled_payload_leaves(
    tmp_path: Path, ros_domain: int
) -> None:
    ctx = context(tmp_path, ros_domain)
    model = ctx.model
    floor = inertia_floor(model.B, model.position_lower, model.position_upper)
    # A fifth of the Routh-Hurwitz bound of inverse dynamics (ω = 20 rad/s, ζ = 1, the iiwa
    # params) on the smallest inertia, k_i < 2ζω³·B_ii: the unknown payload makes the
    # wrist heavier than the model, which eats into the bound (at half of it the wrist
    # keeps oscillating).
    gain = (0.2 * 2.0 * 20.0**3 * floor).tolist()
    params = ctx.base_params.with_bridge(initial_positions=ctx.home.tolist(), **mismatch.PAYLOAD)
    with ctx.session(params, "integral") as session:
        session.set_parameters({"law": "inverse_dynamics", "integral.gain": gain})
        session.wait_until(session.now + 0.6)  # the payload bends the held arm, then rests
        before = np.abs(session.run_for(0.3).e.mean(axis=0)).max()
        session.set_parameters({"integral.limit": 20.0, "integral.enabled": True})
        session.wait_until(session.now + 2.0)
        after = np.abs(session.run_for(0.3).e).max()
    print(f"static offset of inverse dynamics: {before:.4g} rad off, {after:.4g} rad on")
    assert before > 5e-3  # the payload really left an offset
    assert after < 1e-3
