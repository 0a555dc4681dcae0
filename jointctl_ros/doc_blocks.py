"""Generated blocks of the Markdown docs: the text between two marker comments, written by
the command that measured it and read back by the test that checks it against its results.
"""

from __future__ import annotations

from pathlib import Path


def markers(name: str) -> tuple[str, str]:
    """The comments that open and close the block ``name``."""
    return f"<!-- {name}: begin -->", f"<!-- {name}: end -->"


def _split(text: str, name: str, where: str) -> tuple[str, str, str]:
    begin, end = markers(name)
    if text.count(begin) != 1 or text.count(end) != 1:
        raise ValueError(
            f"{where}: the generated block {name!r} needs exactly one {begin!r} and one "
            f"{end!r} line (found {text.count(begin)} and {text.count(end)})"
        )
    head, rest = text.split(begin, 1)
    if end not in rest:
        raise ValueError(f"{where}: {end!r} comes before {begin!r}")
    body, tail = rest.split(end, 1)
    return head, body, tail


def read(path: Path, name: str) -> str:
    """The block's text (without its markers) as ``path`` holds it."""
    _head, body, _tail = _split(path.read_text(), name, str(path))
    return body.removeprefix("\n")


def _as_block(body: str) -> str:
    return body if body.endswith("\n") else body + "\n"


def matches(path: Path, name: str, body: str) -> bool:
    """Whether the block ``name`` of ``path`` is what :func:`write` would make of ``body``."""
    return read(path, name) == _as_block(body)


def write(path: Path, name: str, body: str) -> None:
    """Replace the block ``name`` of ``path`` with ``body``; the rest stays as it is."""
    head, _old, tail = _split(path.read_text(), name, str(path))
    begin, end = markers(name)
    path.write_text(f"{head}{begin}\n{_as_block(body)}{end}{tail}")
