"""The reproduction page's comparison of two readings: the paper as printed, the authors' code as published.

``results.json``'s top-level experiments are the paper's reading; ``authors.*`` the same
experiments flown with the controller of their published nodes (docs/authors-code.md). The
table puts each claim's number and verdict under both readings side by side and says which
reading reproduces it. A workspace verdict has two parts, with the measured vertical speed fed
back to the servo's task (``servo.vz_feedback = measured``) and without it (the law as printed,
and as their node runs it): each part is named in the last column.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

#: The workspace rows' second variant: eq. 6 as printed, or the authors' law as published.
_VARIANT = "eq. 6 as printed"


def _parts(holds: str) -> list[tuple[str, bool | None]]:
    """``[(variant, held)]`` of one verdict (``yes``, ``**no**``, ``-``, or two joined by ``; ``)."""
    out: list[tuple[str, bool | None]] = []
    for i, part in enumerate(holds.split("; ")):
        name = "" if i == 0 else "without vz feedback"
        text = part.replace(_VARIANT, "").strip()
        out.append((name, None if text.startswith("-") else text.startswith("yes")))
    return out


def _who(paper: str, authors: str) -> str:
    """Which readings (and variants) reproduce a claim."""
    names = []
    for reading, holds in (("paper", paper), ("authors", authors)):
        for variant, held in _parts(holds):
            if held:
                names.append(f"{reading} ({variant})" if variant else reading)
    if all(held is None for _, held in _parts(paper) + _parts(authors)):
        return "-"
    return ", ".join(names) if names else "neither"


def comparison_rows(
    paper_rows: Sequence[tuple[str, str, str, str]], authors_rows: Sequence[tuple[str, str, str, str]]
) -> list[tuple[str, ...]]:
    """``(claim, paper, paper reading, holds, authors' code, holds, reproduced by)`` per claim.

    Both inputs are ``reproduction.claims`` rows of the same experiments, so they align.
    """
    rows: list[tuple[str, ...]] = []
    for (claim, printed, p_val, p_ok), (_, _, a_val, a_ok) in zip(paper_rows, authors_rows, strict=True):
        a_val = a_val.replace(_VARIANT, "as published")
        a_ok_shown = a_ok.replace(_VARIANT, "as published")
        rows.append((claim, printed, p_val, p_ok, a_val, a_ok_shown, _who(p_ok, a_ok)))
    return rows


def readings_section(r: Mapping[str, Any], claims: Any, table: Any) -> list[str]:
    """Markdown lines of the section (``claims``, ``table``: ``reproduction``'s helpers)."""
    authors = {**r["authors"], "runtime_ms": r["runtime_ms"]}
    n_runtime = 4  # run time rows: one machine's timing, no claim to reproduce
    paper_rows = claims({k: v for k, v in r.items() if k in authors})[:-n_runtime]  # what both flew
    authors_rows = claims(authors)[:-n_runtime]
    header = ("claim", "paper", "paper as printed", "holds", "authors' code", "holds", "reproduced by")
    return [
        "## The paper as printed beside the authors' code",
        "",
        "The same flights under the controller the authors published (`results.json` `authors.*`; "
        "their servo node's null-space vector, Jacobian and 20 Hz rate, their Kalman node's twist "
        "rotation, their NMPC's cost, height barrier, 1.575 reference scale and 30 Hz rate; "
        "docs/authors-code.md lists each with its file and line). Their law holds an image width, "
        "not a height: the desired width is the array's width in pixels at each experiment's "
        "`eta_zd`. In the workspace rows the second verdict is the servo's task without the "
        "measured vertical speed fed back (eq. 6 as printed; their node as published).",
        "",
        *table(header, comparison_rows(paper_rows, authors_rows)),
        "",
    ]


__all__ = ["comparison_rows", "readings_section"]
