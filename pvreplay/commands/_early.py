"""Work a command can start before the command line is parsed, imported without the command.

Parsing costs ``pvreplay run`` about a tenth of a second (typer builds a validator per
option), and its plot helper is the last thing a short run waits for (``report.plot_worker``):
started here, from the raw arguments, it imports matplotlib that much sooner. Only the
standard library is imported on the way.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence


def replays_in_this_process(args: Sequence[str], valued_globals: Sequence[str] = ()) -> bool:
    """Whether ``args`` (global options first) are ``pvreplay run`` on local logs, one at a time.

    ``--help``, ``--print-config``, ``--scheduler`` and ``--workers`` other than 1 say no (the
    CLI itself decides again once parsed; an unused helper ends with the process).
    """
    i = 0
    while i < len(args) and args[i].startswith("-"):
        i += 2 if args[i] in valued_globals else 1
    if i >= len(args) or args[i] != "run":
        return False
    rest = list(args[i + 1 :])
    if "--" in rest:
        rest = rest[: rest.index("--")]
    for k, arg in enumerate(rest):
        if arg in ("--help", "-h", "--print-config") or arg.startswith("--scheduler"):
            return False
        if arg == "--workers" and (k + 1 >= len(rest) or rest[k + 1] != "1"):
            return False
        if arg.startswith("--workers=") and arg != "--workers=1":
            return False
    return True


def start_plot_helper() -> None:
    """Start the next replay's plot helper now (``report.plot_worker.start_early``, idempotent)."""
    from pvreplay.report.plot_worker import start_early

    start_early()


def stop_plot_helper() -> None:
    """Stop a helper started here that no replay took (``report.plot_worker.discard_early``)."""
    module = sys.modules.get("pvreplay.report.plot_worker")  # none started if never imported
    if module is not None:
        module.discard_early()
