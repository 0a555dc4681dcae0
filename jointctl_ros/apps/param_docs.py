"""The docs' parameter tables, written from the nodes' PARAMETERS declarations (no ROS)."""

from __future__ import annotations

import argparse
import math
import re
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from jointctl_ros.core import config as controller_config
from jointctl_ros.core.param_types import ParamSpec
from jointctl_ros.dashboard import config as dashboard_config
from jointctl_ros.paths import SOURCE_ROOT
from sim_bridge import config as bridge_config

#: the command that rewrites every table (the Makefile target runs this module)
COMMAND = "make params-docs"

#: how a kind reads in the docs: the ROS type a user sets
TYPE_NAMES = {
    "str": "string",
    "bool": "bool",
    "int": "int",
    "float": "double",
    "str_list": "string[]",
    "float_list": "double[]",
    "float_or_list": "double or double[] (one per joint)",
}


@dataclass(frozen=True)
class Row:
    """One line of a parameter table, every cell as the doc shows it."""

    name: str
    cells: tuple[str, ...]


@dataclass(frozen=True)
class Table:
    """A doc's parameter table: where it goes and how its rows come from a declaration."""

    node: str  # the marker's name, e.g. "controller"
    doc: str  # path from the repository root
    source: str  # the module holding the declarations, named in the begin marker
    header: tuple[str, ...]
    rows: Callable[[], list[Row]]

    def begin(self) -> str:
        return (
            f"<!-- parameters:{self.node} begin: generated from {self.source} by "
            f"`{COMMAND}`; edit the declarations, not this table -->"
        )

    def end(self) -> str:
        return f"<!-- parameters:{self.node} end -->"

    def render(self) -> str:
        lines = [_line(self.header), _line(("---",) * len(self.header))]
        lines += [_line((f"`{row.name}`", *row.cells)) for row in self.rows()]
        return "\n".join(lines)


def _line(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _cell(text: str) -> str:
    """Text safe inside a Markdown table cell."""
    return text.replace("|", "\\|").replace("\n", " ")


def default_text(value: Any) -> str:
    """A default as a user writes it in a params file or on the command line."""
    if isinstance(value, bool):
        return "`true`" if value else "`false`"
    if isinstance(value, float) and math.isinf(value):
        return "`.inf`" if value > 0 else "`-.inf`"
    if isinstance(value, str):
        return f"`{value}`" if value else '`""`'
    if isinstance(value, list | tuple):
        return "`[" + ", ".join(str(x) for x in value) + "]`"
    return f"`{value}`"


def _spec_cells(spec: ParamSpec) -> tuple[str, str, str]:
    return TYPE_NAMES[spec.kind], default_text(spec.default), _cell(spec.description)


def controller_runtime(name: str, spec: ParamSpec) -> str:
    """Whether (and how) the controller takes a change of ``name`` while running."""
    if not spec.runtime:
        return "no"
    tighten = controller_config.TIGHTEN_ONLY.get(name)
    if tighten is None:
        return "yes"
    return {"lowered": "lower only", "raised": "raise only"}[tighten[0]]


def controller_rows() -> list[Row]:
    rows = [
        Row(name, (*_spec_cells(spec), controller_runtime(name, spec)))
        for name, spec in controller_config.PARAMETERS.items()
    ]
    # One row per kind stands for the per-joint parameters every controlled joint gets.
    for name, spec in controller_config.joint_constraint_parameters(["<joint>"]).items():
        rows.append(Row(name, (*_spec_cells(spec), controller_runtime(name, spec))))
    return rows


def _plain_rows(table: Mapping[str, ParamSpec]) -> Callable[[], list[Row]]:
    return lambda: [Row(name, _spec_cells(spec)) for name, spec in table.items()]


TABLES = (
    Table(
        "controller",
        "docs/controller.md",
        "jointctl_ros/core/config.py",
        ("name", "type", "default", "rule / meaning", "runtime"),
        controller_rows,
    ),
    Table(
        "sim_bridge",
        "docs/bridge.md",
        "sim_bridge/config.py",
        ("name", "type", "default", "rule / meaning"),
        _plain_rows(bridge_config.PARAMETERS),
    ),
    Table(
        "dashboard",
        "docs/dashboard.md",
        "jointctl_ros/dashboard/config.py",
        ("name", "type", "default", "rule / meaning"),
        _plain_rows(dashboard_config.PARAMETERS),
    ),
)


class MarkerError(Exception):
    """A doc lacks its table's marker comments, or has them twice or out of order."""


def _span(text: str, table: Table) -> tuple[int, int]:
    """The start and end offsets of the text between the table's two markers."""
    begin = re.escape(f"<!-- parameters:{table.node} begin")
    end = re.escape(table.end())
    starts = [m.end() for m in re.finditer(begin + r"[^\n]*-->\n", text)]
    ends = [m.start() for m in re.finditer(r"^" + end, text, re.MULTILINE)]
    if len(starts) != 1 or len(ends) != 1 or ends[0] < starts[0]:
        raise MarkerError(
            f"{table.doc}: needs one line starting {table.begin()[:40]!r}... and, after "
            f"it, one line {table.end()!r} around the parameter table"
        )
    return starts[0], ends[0]


def rewritten(text: str, table: Table) -> str:
    """``text`` with the table between its markers (and the begin marker) made anew."""
    start, end = _span(text, table)
    head = text[:start]
    head = head[: head.rindex("<!-- parameters:")] + table.begin() + "\n"
    return head + table.render() + "\n" + text[end:]


def parse_rows(block: str) -> dict[str, tuple[str, ...]]:
    """The rows of a Markdown parameter table: the backquoted name -> the other cells."""
    rows: dict[str, tuple[str, ...]] = {}
    for line in block.splitlines()[2:]:
        cells = tuple(c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1])
        if cells:
            rows[cells[0].strip("`")] = cells[1:]
    return rows


def drift(table: Table, text: str) -> list[str]:
    """What differs between ``text`` (a doc) and the table its declarations give; [] if none."""
    try:
        start, end = _span(text, table)
    except MarkerError as exc:
        return [f"{exc}; then run `{COMMAND}`"]
    problems = []
    if text[text.rindex("<!-- parameters:", 0, start) : start - 1] != table.begin():
        problems.append(f"{table.doc}: the begin marker differs from {table.begin()!r}")
    have = parse_rows(text[start:end])
    want = parse_rows(table.render())
    header = text[start:end].splitlines()[:1]
    if header != [_line(table.header)]:
        problems.append(f"{table.doc}: the header is {header}, declared {_line(table.header)!r}")
    for name in want.keys() - have.keys():
        problems.append(f"{table.doc}: parameter {name!r} is declared but not in the table")
    for name in have.keys() - want.keys():
        problems.append(f"{table.doc}: parameter {name!r} is in the table but not declared")
    for name in want.keys() & have.keys():
        for column, doc_cell, declared in zip(
            table.header[1:], have[name], want[name], strict=False
        ):
            if doc_cell != declared:
                problems.append(
                    f"{table.doc}: parameter {name!r}, column {column!r}: the doc says "
                    f"{doc_cell!r}, {table.source} declares {declared!r}"
                )
        if len(have[name]) != len(want[name]):
            problems.append(f"{table.doc}: parameter {name!r} has the wrong number of cells")
    if not problems and list(have) != list(want):
        problems.append(f"{table.doc}: the rows are not in the order of {table.source}")
    if not problems and text[start:end] != table.render() + "\n":
        problems.append(f"{table.doc}: the table's text differs from the generated one")
    return [f"{problem}; run `{COMMAND}`" for problem in problems]


def main(argv: Sequence[str] | None = None, root: Path = SOURCE_ROOT) -> int:
    """Rewrite every doc's parameter table, or with ``--check`` report drift (exit 1)."""
    parser = argparse.ArgumentParser(prog="python -m jointctl_ros.apps.param_docs")
    parser.add_argument("--check", action="store_true", help="report drift, write nothing")
    args = parser.parse_args(argv)
    problems: list[str] = []
    for table in TABLES:
        path = root / table.doc
        text = path.read_text(encoding="utf-8")
        if args.check:
            problems += drift(table, text)
            continue
        try:
            new = rewritten(text, table)
        except MarkerError as exc:
            problems.append(str(exc))
            continue
        if new != text:
            path.write_text(new, encoding="utf-8")
            print(f"{table.doc}: parameter table rewritten")
    for problem in problems:
        print(problem, file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
