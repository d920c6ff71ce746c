"""A rich progress bar shown only on a terminal (DESIGN: long work stays quiet otherwise)."""

from __future__ import annotations

from typing import Any


class ProgressBar:
    """``advance()`` per item and ``stop()`` at the end; does nothing when ``enabled`` is False."""

    def __init__(self, enabled: bool, total: int | None, label: str) -> None:
        self._bar: Any = None
        if not enabled:
            return
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self._bar = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeRemainingColumn(),
            transient=True,
        )
        self._bar.start()
        self._task = self._bar.add_task(_literal(label), total=total)

    def advance(self) -> None:
        if self._bar is not None:
            self._bar.advance(self._task)

    def stop(self) -> None:
        if self._bar is not None:
            self._bar.stop()


def _literal(label: str) -> str:
    """A log's name as typed: control characters escaped, rich markup (``[/]``) not interpreted."""
    from rich.markup import escape

    return escape(label if label.isprintable() else repr(label)[1:-1])
