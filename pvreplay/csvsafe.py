"""One rule for every CSV cell pvreplay writes: text that a spreadsheet would run as a formula is defused.

Why: a log named ``=cmd|calc!A0.mcap`` puts its name into ``report/per_run.csv``, and a
spreadsheet opening the file runs it (CSV injection). Text cells starting with ``= + - @``,
a tab or a carriage return get a leading ``'`` (the OWASP rule). Numbers stay numbers: a
negative number starts with ``-`` too, so a cell is only touched when it is text that does
not parse as a number.
"""

from __future__ import annotations

import math
from typing import Any

_TRIGGERS = ("=", "+", "-", "@", "\t", "\r")


def _is_number(text: str) -> bool:
    if text != text.strip():  # float() skips spaces, a spreadsheet does not
        return False
    try:
        float(text)
    except ValueError:
        return False
    return True


def safe_text(text: str) -> str:
    """``text``, prefixed with ``'`` when a spreadsheet would treat it as a formula."""
    if text.startswith(_TRIGGERS) and not _is_number(text):
        return "'" + text
    return text


def csv_cell(value: Any) -> Any:
    """A value as written to a CSV: floats full precision (``repr``), NaN empty, text defused."""
    if isinstance(value, bool):
        return value
    if isinstance(value, float):
        f = float(value)  # numpy float64 is a float; repr of the plain float is the same digits
        return "" if math.isnan(f) else repr(f)
    if hasattr(value, "item") and not isinstance(value, str | bytes):  # numpy scalars
        return csv_cell(value.item())
    if isinstance(value, str):
        return safe_text(value)
    return value
