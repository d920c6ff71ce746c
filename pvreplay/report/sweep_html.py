"""``sweep.html``: the sweep on one self-contained page (figures embedded, like ``report.html``)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pvreplay.report import html
from pvreplay.report.sweep_table import OPEN_LOOP_NOTE

#: Rows of the full table shown on the page (``sweep.csv`` has them all).
HTML_ROWS = 200


def sweep_page(
    *,
    title: str,
    subtitle: str,
    keys: Sequence[str],
    combos: Sequence[Mapping[str, Any]],
    rows: Sequence[Mapping[str, Any]],
    ranked: Mapping[str, Sequence[Mapping[str, Any]]],
    labels: Mapping[str, str],
    figures: Sequence[tuple[str, Path]],
    failures: Sequence[Mapping[str, Any]],
    columns: Sequence[str],
    divergence_note: str,
) -> str:
    """The page: combinations, a ranked table per metric, the figures, failures and all rows."""
    sections = [
        html.section(
            "Combinations",
            html.table(combos, ["combination", *keys], text_columns=("combination", *keys)),
            note="Every combination was replayed on every log; values not listed are the base configuration.",
        )
    ]
    sections.append(
        html.section(
            "What is ranked",
            note=OPEN_LOOP_NOTE
            if ranked
            else OPEN_LOOP_NOTE + " These logs carry no commands: nothing is ranked.",
        )
    )
    for metric, table in ranked.items():
        sections.append(
            html.section(
                f"Ranked by {labels.get(metric, metric)}",
                html.table(
                    table,
                    ["rank", "combination", *keys, "mean", "std", "min", "max", "n_logs"],
                    text_columns=("combination", *keys),
                ),
                note=f"{metric}: mean over the logs where the pair succeeded; std over those logs.",
            )
        )
    for key, path in figures:
        sections.append(html.section(f"Against {key}", html.figure(path, f"each metric against {key}")))
    if failures:
        sections.append(
            html.section(
                "Failed pairs",
                html.table(
                    failures, ["combination", "log", "error"], text_columns=("combination", "log", "error")
                ),
            )
        )
    shown = list(rows[:HTML_ROWS])
    more = f" First {HTML_ROWS} of {len(rows)} shown; all are in sweep.csv." if len(rows) > HTML_ROWS else ""
    sections.append(
        html.section(
            "All rows",
            html.table(shown, columns, text_columns=("combination", "log", "status", "error", *keys)),
            note="mean/std/max of |x| over frames where x was computed (paper Sec. III-C); "
            "run time per frame in ms. " + divergence_note + more,
        )
    )
    return html.page(title, sections, subtitle)
