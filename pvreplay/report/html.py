"""One self-contained HTML page: inline CSS, PNGs embedded as base64 ``data:`` URIs, tables.

The page must open offline, be mailed as one file and survive the report folder being
moved, so nothing in it refers to another file or to the network: no ``src`` pointing to
a path, no stylesheet or script links. All text from runs (names, paths) is escaped.
"""

from __future__ import annotations

import base64
import html
import math
import numbers
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 1.5em auto;
       max-width: 1200px; padding: 0 1em; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.5em 0; }
th, td { border: 1px solid #ccc; padding: 2px 6px; text-align: right; white-space: nowrap; }
th { background: #f0f0f0; } td.text, th.text { text-align: left; }
figure { margin: 0.8em 0; } figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption, p.note { font-size: 0.85em; color: #555; }
div.scroll { overflow-x: auto; }
"""


def esc(text: Any) -> str:
    """HTML-escaped ``str(text)`` (quotes included, so it is safe in attributes too)."""
    return html.escape(str(text), quote=True)


def fmt_value(value: Any, digits: int = 4) -> str:
    """A table cell: floats with ``digits`` significant digits, NaN/None as an en dash."""
    if value is None:
        return "\u2013"
    if isinstance(value, bool | str):
        return str(value)
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        f = float(value)
        return "\u2013" if math.isnan(f) else f"{f:.{digits}g}"
    return str(value)


def png_data_uri(png: bytes) -> str:
    """``data:image/png;base64,...`` of PNG bytes (checked, so a wrong file is caught here)."""
    if not png.startswith(PNG_SIGNATURE):
        raise ValueError("not PNG data")
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def figure(png: bytes | Path, caption: str = "", alt: str = "") -> str:
    """An embedded image with a caption."""
    data = png.read_bytes() if isinstance(png, Path) else png
    cap = f"<figcaption>{esc(caption)}</figcaption>" if caption else ""
    return f'<figure><img alt="{esc(alt or caption)}" src="{png_data_uri(data)}">{cap}</figure>'


def table(
    rows: Sequence[Mapping[str, Any]],
    columns: Sequence[str] | None = None,
    headers: Mapping[str, str] | None = None,
    text_columns: Sequence[str] = (),
    digits: int = 4,
) -> str:
    """A table of flat rows; ``text_columns`` are left-aligned and never number-formatted."""
    cols = list(columns) if columns is not None else list(dict.fromkeys(k for r in rows for k in r))
    heads = headers or {}

    def cls(c: str) -> str:
        return ' class="text"' if c in text_columns else ""

    head = "".join(f"<th{cls(c)}>{esc(heads.get(c, c))}</th>" for c in cols)
    body = []
    for r in rows:
        cells = []
        for c in cols:
            v = r.get(c)
            text = esc(v) if c in text_columns else esc(fmt_value(v, digits))
            cells.append(f"<td{cls(c)}>{text}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    rows_html = "".join(body)
    return (
        f'<div class="scroll"><table><thead><tr>{head}</tr></thead><tbody>{rows_html}</tbody></table></div>'
    )


def section(title: str, *parts: str, note: str = "") -> str:
    """A titled section of already-rendered parts, with an optional explanatory note."""
    text = f'<p class="note">{esc(note)}</p>' if note else ""
    return f"<section><h2>{esc(title)}</h2>{text}{''.join(parts)}</section>"


def page(title: str, sections: Sequence[str], subtitle: str = "") -> str:
    """The complete document."""
    sub = f'<p class="note">{esc(subtitle)}</p>' if subtitle else ""
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{esc(title)}</title><style>{_CSS}</style></head>"
        f"<body><h1>{esc(title)}</h1>{sub}{''.join(sections)}</body></html>\n"
    )
