"""The dashboard's gain panel as plain data: one folder per registered law, one text field
per gain and joint, and the reading of those fields back into per-joint gains."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from jointctl_ros.core.laws import LAWS
from jointctl_ros.dashboard.buffers import parse_joint_values


@dataclass(frozen=True)
class GainRow:
    """One gain of one law: its parameter, its description and a field per joint."""

    parameter: str  # "<law>.<gain>", the controller's parameter
    text: str  # markdown above the fields: the gain's name and its description
    fields: tuple[str, ...]  # the fields' labels, one per joint, e.g. "omega 3"


@dataclass(frozen=True)
class LawFolder:
    """The folder of one law: its gains and the button that applies them."""

    law: str
    title: str
    color: tuple[int, int, int]  # the law's colour, RGB 0..255 (the apply button's)
    button: str  # "apply <law> gains"
    rows: tuple[GainRow, ...]


def rgb(color: str) -> tuple[int, int, int]:
    """``"#rrggbb"`` -> (r, g, b), 0..255."""
    return int(color[1:3], 16), int(color[3:5], 16), int(color[5:7], 16)


def gain_panel(joint_labels: Sequence[str]) -> tuple[LawFolder, ...]:
    """A folder for every law in ``LAWS``; ``joint_labels``: one short label per
    controlled joint, in command order (e.g. "1" .. "7")."""
    return tuple(
        LawFolder(
            law,
            f"{cls.label} gains",
            rgb(cls.color),
            f"apply {law} gains",
            tuple(
                GainRow(
                    f"{law}.{gain}", f"`{gain}`: {doc}", tuple(f"{gain} {j}" for j in joint_labels)
                )
                for gain, (_default, doc) in cls.parameters.items()
            ),
        )
        for law, cls in LAWS.items()
    )


def read_gains(
    folder: LawFolder, texts: Mapping[str, Sequence[str]], joints: Sequence[str]
) -> dict[str, list[float]]:
    """The gains typed into ``folder``'s fields (``texts``: parameter -> one text per
    joint) as parameter -> per-joint values.

    Raises:
        ValueError: a text is not a number, naming the parameter and the joint.
    """
    return {
        row.parameter: parse_joint_values(list(texts[row.parameter]), joints, row.parameter)
        for row in folder.rows
    }
