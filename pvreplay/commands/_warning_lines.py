"""Warnings as one ``warning:`` line each on stderr, control bytes escaped: the CLI's and its workers'.

Why one module: a pool worker (``run --workers N``, ``sweep``, ``reproduce``) is a fresh
interpreter without the CLI's logging setup, so numpy's and matplotlib's Python warnings
would print there as Python does (``file:line: RuntimeWarning: ...`` and the source line),
library log records bare, and any text as it is (an ESC byte from a file name reaching the
terminal). The CLI (``cli._setup_logging``) and the workers (``worker_warnings``) print
through the same handler and the same ``warnings.showwarning`` hook, so a warning reads
the same whichever process raised it.
"""

from __future__ import annotations

import logging
import sys
import warnings
from typing import Any

from pvreplay.commands._once import OncePerMessage
from pvreplay.commands._text import printable


class WarningLines(logging.Handler):
    """Print each record as one ``warning: ...`` line on stderr (control bytes escaped).

    A record of another library's logger (matplotlib's) is prefixed with its logger's name.
    """

    def emit(self, record: logging.LogRecord) -> None:
        try:
            text = record.getMessage()
            if not record.name.startswith("pvreplay"):
                text = f"{record.name}: {text}"
            print(f"warning: {printable(text)}", file=sys.stderr)
        except Exception:
            self.handleError(record)


def show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: Any = None,
    line: Any = None,
) -> None:
    """``warnings.showwarning``: a Python warning (numpy's, matplotlib's) as one line, through logging."""
    logging.getLogger("pvreplay.warnings").warning("%s (%s)", message, category.__name__)


def worker_warnings() -> None:
    """In a worker: pvreplay's, other libraries' and Python warnings as the CLI prints them, once each.

    pvreplay's logger is set up only where nothing set it up yet (the CLI's own process, an
    in-process Dask worker, keeps its handlers). The root logger (where it has no handler
    yet) and ``warnings.showwarning`` are taken over only in a child process (a pool's or a
    Dask nanny's worker), never in the caller's own process, whose settings are its own.
    """
    import multiprocessing

    once = OncePerMessage()
    ours = logging.getLogger("pvreplay")
    if not ours.handlers:
        handler = WarningLines(logging.WARNING)
        handler.addFilter(once)
        ours.addHandler(handler)
        ours.setLevel(logging.WARNING)
        ours.propagate = False
    if multiprocessing.parent_process() is None:
        return
    top = logging.getLogger()
    if not top.handlers:  # a Dask worker's root logger keeps distributed's own handlers
        handler = WarningLines(logging.WARNING)
        handler.addFilter(once)
        top.addHandler(handler)
    warnings.showwarning = show_warning
