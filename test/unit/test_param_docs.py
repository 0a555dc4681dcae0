"""The docs' parameter tables against the declarations, and each declared rule against its check."""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import sys
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from jointctl_ros.apps import param_docs
from jointctl_ros.core import config as controller_config
from jointctl_ros.core.exceptions import ConfigError
from jointctl_ros.core.laws import LAWS
from jointctl_ros.core.param_types import ParamSpec
from jointctl_ros.dashboard import config as dashboard_config
from jointctl_ros.paths import SOURCE_ROOT
from sim_bridge import config as bridge_config

TABLES = {table.node: table for table in param_docs.TABLES}


def doc_text(table: param_docs.Table) -> str:
    return (SOURCE_ROOT / table.doc).read_text(encoding="utf-8")


def test_the_generator_runs_without_ros() -> None:
    code = (
        "import sys, jointctl_ros.apps.param_docs\n"
        "ros = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'pybullet'))\n"
        "assert not ros, ros"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


@pytest.mark.parametrize("node", TABLES)
def test_the_docs_table_is_the_declarations(node: str) -> None:
    table = TABLES[node]
    problems = param_docs.drift(table, doc_text(table))
    assert not problems, "\n".join(problems)


def test_a_changed_cell_is_named_with_the_parameter_column_and_command() -> None:
    table = TABLES["sim_bridge"]
    row = "| `time_step` | double | `0.001` |"
    text = doc_text(table).replace(row, row.replace("0.001", "0.002"))
    [problem] = param_docs.drift(table, text)
    assert "parameter 'time_step', column 'default'" in problem
    assert "'`0.002`'" in problem and "'`0.001`'" in problem
    assert problem.endswith("run `make params-docs`")


def test_a_changed_declaration_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    table = TABLES["controller"]
    text = doc_text(table)
    spec = controller_config.PARAMETERS["state_timeout"]
    monkeypatch.setitem(
        controller_config.PARAMETERS, "state_timeout", replace(spec, description="changed")
    )
    monkeypatch.setitem(controller_config.PARAMETERS, "new_one", ParamSpec(1, "int", "new"))
    problems = param_docs.drift(table, text)
    assert any("'state_timeout', column 'rule / meaning'" in p for p in problems), problems
    assert any("'new_one' is declared but not in the table" in p for p in problems), problems


def test_a_row_only_in_the_doc_and_a_missing_marker_are_named() -> None:
    table = TABLES["dashboard"]
    text = doc_text(table)
    extra = text.replace(table.end(), "| `gone` | int | `1` | old |\n" + table.end())
    problems = param_docs.drift(table, extra)
    assert any("'gone' is in the table but not declared" in p for p in problems), problems
    [problem] = param_docs.drift(table, text.replace(table.end(), ""))
    assert "docs/dashboard.md: needs one line" in problem and "make params-docs" in problem


def test_the_command_rewrites_a_drifted_table(tmp_path: Path) -> None:
    for table in param_docs.TABLES:
        (tmp_path / table.doc).parent.mkdir(exist_ok=True)
        shutil.copy(SOURCE_ROOT / table.doc, tmp_path / table.doc)
    path = tmp_path / "docs/bridge.md"
    path.write_text(path.read_text().replace("`0.001`", "`9`"), encoding="utf-8")
    assert param_docs.main(["--check"], root=tmp_path) == 1
    assert param_docs.main([], root=tmp_path) == 0
    assert param_docs.main(["--check"], root=tmp_path) == 0
    assert path.read_text() == (SOURCE_ROOT / "docs/bridge.md").read_text()


# ---------------------------------------------------------------- the rules as declared
def controller_check(params: dict[str, Any]) -> None:
    controller_config.load(params)


def bridge_check(params: dict[str, Any]) -> None:
    bridge_config.BridgeConfig.from_params(params)


def dashboard_check(params: dict[str, Any]) -> None:
    values = {name: spec.default for name, spec in dashboard_config.PARAMETERS.items()}
    dashboard_config.validate({**values, "port": 0, **params})


NODES: dict[str, tuple[dict[str, ParamSpec], Callable[[dict[str, Any]], None]]] = {
    "controller": (controller_config.PARAMETERS, controller_check),
    "sim_bridge": (bridge_config.PARAMETERS, bridge_check),
    "dashboard": (dashboard_config.PARAMETERS, dashboard_check),
}
NUMBER = r"(-?\d+(?:\.\d+)?(?:e-?\d+)?)"
INTERVAL = re.compile(rf"\bin ([\[(]){NUMBER}, {NUMBER}([\])])", re.IGNORECASE)
INT_RANGE = re.compile(rf"\bin {NUMBER}\.\.{NUMBER}", re.IGNORECASE)
LOWER = re.compile(rf"(?:^|[\s,;(])(>|≥|>=) {NUMBER}(?!\w|\.\d)")
#: words stating an upper bound that is not a number (checked where it is computed)
BOUNDED_ABOVE = re.compile(r"<|stable|may only lower")
UPPER = re.compile(rf"(?:^|[\s,;(])(<=|≤) {NUMBER}(?!\w|\.\d)")


def stated_cases(spec: ParamSpec) -> Iterator[tuple[float, bool, str]]:
    """(value, refused?, the words it comes from) for each numeric rule the text states."""
    text, integer = spec.description, spec.kind == "int"
    step = 1 if integer else 1e-6
    if match := INTERVAL.search(text):
        open_low, open_high = match[1] == "(", match[4] == ")"
        low, high = float(match[2]), float(match[3])
        yield (low, True, match[0]) if open_low else (low - step, True, match[0])
        yield (high, True, match[0]) if open_high else (high * (1 + step) + step, True, match[0])
        if not open_low:
            yield low, False, match[0]
        if not open_high:
            yield high, False, match[0]
    if match := INT_RANGE.search(text):
        low, high = int(match[1]), int(match[2])
        yield from ((low - 1, True, match[0]), (high + 1, True, match[0]))
        yield from ((low, False, match[0]), (high, False, match[0]))
    if match := LOWER.search(text):
        bound = float(match[2])
        if match[1] == ">":
            yield bound, True, match[0]
        else:
            yield bound - 1, True, match[0]
            yield bound, False, match[0]
        if not (INTERVAL.search(text) or UPPER.search(text) or BOUNDED_ABOVE.search(text)):
            # no upper bound stated: a large value must not be refused for this parameter
            yield 1e6, False, f"{match[0]}, no upper bound"
    if match := UPPER.search(text):
        bound = float(match[2])
        yield from ((bound + step * max(1.0, abs(bound)), True, match[0]), (bound, False, match[0]))
    if "finite" in text:
        yield from ((math.nan, True, "finite"), (math.inf, True, "finite"))


def rule_cases() -> Iterator[Any]:
    for node, (table, _) in NODES.items():
        for name, spec in table.items():
            if spec.kind in ("int", "float", "float_or_list"):
                for value, refused, words in stated_cases(spec):
                    yield pytest.param(
                        node, name, value, refused, id=f"{node}:{name}={value} ({words})"
                    )


@pytest.mark.parametrize(("node", "name", "value", "refused"), list(rule_cases()))
def test_a_declared_rule_is_the_one_checked(
    node: str, name: str, value: float, refused: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A value the description refuses is refused naming the parameter; one it allows is
    not refused for that parameter (another parameter's rule may still object)."""
    monkeypatch.setattr(dashboard_config, "port_free", lambda host, port: True)
    table, check = NODES[node]
    given = int(value) if table[name].kind == "int" else value
    try:
        check({name: given})
    except ConfigError as exc:
        assert refused or exc.parameter != name, f"{name} = {given} refused: {exc}"
        if refused:
            assert exc.parameter == name, f"{name} = {given} refused for another reason: {exc}"
        return
    assert not refused, f"{name} = {given} is against {table[name].description!r}, but accepted"


def test_every_numeric_parameter_states_a_rule() -> None:
    for node, (table, _) in NODES.items():
        for name, spec in table.items():
            if spec.kind in ("int", "float", "float_or_list"):
                rules = list(stated_cases(spec))
                assert rules, f"{node} {name}: {spec.description!r} states no rule"


CHOICES = {
    ("controller", "law"): tuple(LAWS),
    ("sim_bridge", "mode"): bridge_config.MODES,
    ("sim_bridge", "timeout_policy"): bridge_config.TIMEOUT_POLICIES,
}


@pytest.mark.parametrize(("node", "name"), CHOICES)
def test_the_choices_are_declared_and_checked(node: str, name: str) -> None:
    table, check = NODES[node]
    text = table[name].description
    assert "one of:" in text.lower() and all(choice in text for choice in CHOICES[node, name])
    with pytest.raises(ConfigError) as info:
        check({name: "none_of_them"})
    assert info.value.parameter == name


def test_a_tighten_only_limit_says_so_and_only_those_do() -> None:
    for name, spec in controller_config.PARAMETERS.items():
        tighten = controller_config.TIGHTEN_ONLY.get(name)
        says = re.search(r"Runtime: may only be (lowered|raised)", spec.description)
        assert (says and says[1]) == (tighten and tighten[0]), f"{name}: {spec.description!r}"
        assert not tighten or spec.runtime, f"{name} is tighten-only but not runtime"
