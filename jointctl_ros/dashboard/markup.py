"""Markdown for viser's markdown elements, with every value shown as plain text."""

from __future__ import annotations

import string
import unicodedata
from typing import LiteralString

#: characters shown of one value from the robot side (a joint name, a reason, a field)
MAX_TEXT = 240
_ESCAPE = {ord(c): "\\" + c for c in string.punctuation}


def clip(value: object, limit: int = MAX_TEXT) -> str:
    """``value`` as one line of at most ``limit`` characters, without control characters."""
    text = str(value)
    if len(text) > 4 * limit:
        text = text[: 4 * limit]  # the per-character pass below costs only what is shown
    text = "".join(" " if unicodedata.category(c)[0] == "C" else c for c in text)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def escape(value: object, limit: int = MAX_TEXT) -> str:
    """``value`` clipped and escaped: markdown that shows exactly its characters."""
    return clip(value, limit).translate(_ESCAPE)


def md(template: LiteralString, *values: object) -> str:
    """``template.format(*values)``, the template trusted, every value that is not a
    number escaped (numbers keep their format specs: digits, signs and dots are text).

    viser renders markdown with raw HTML enabled, so a value such as ``<img onerror=...>``
    or ``**x**`` from a topic would be evaluated in every browser. The page builds its
    markdown only through :func:`md`: the template is the page's own text, each value is
    clipped and has every ASCII punctuation character backslash-escaped (CommonMark and MDX
    both read an escaped punctuation character as that character, never as syntax) and its
    line breaks and control characters turned into spaces.
    """
    return template.format(*(v if _number(v) else escape(v) for v in values))


def _number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)
