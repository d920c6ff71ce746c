"""Untrusted text (paths, topic names, message text from a log) shown literally on a terminal.

Why: a log's name or topic can hold ESC sequences that reprogram the terminal, or ``[...]``
that rich would read as markup. Control characters are written as visible escapes
(``\\x1b``); rich markup is avoided by rendering such text through ``rich.text.Text``.
"""

from __future__ import annotations

import unicodedata


def printable(text: object, *, lines: bool = False) -> str:
    """``text`` with every control character (C0, DEL, C1; also bidi overrides) as a visible escape.

    ``lines=True`` keeps newlines (a multi-line summary); one-line messages escape them too.
    """
    s = str(text)
    if s.isprintable():
        return s
    out = []
    for ch in s:
        if ch == " " or (lines and ch == "\n") or (ch.isprintable() and unicodedata.category(ch) != "Cf"):
            out.append(ch)
        else:
            code = ord(ch)
            out.append(f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}")
    return "".join(out)
