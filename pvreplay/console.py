"""Rich rendering of command results for a terminal (the CLI's printing, kept out of cli.py).

Every value that comes from a log (its path, topic names, types, encodings, reasons that
quote them) goes in as ``Text`` with control characters escaped: rich
markup in a name (``run_[test].mcap``, ``[/]``) is shown as typed, never interpreted.
"""

from __future__ import annotations

from datetime import UTC, datetime

from rich.console import Console
from rich.table import Table
from rich.text import Text

from pvreplay.commands._text import printable
from pvreplay.commands.info import LogInfo
from pvreplay.io.stream.select import ROLES, profile_title


def _stamp(t_ns: int | None) -> str:
    if t_ns is None:
        return "-"
    when = datetime.fromtimestamp(t_ns / 1e9, tz=UTC)
    return f"{when:%Y-%m-%d %H:%M:%S}.{t_ns % 1_000_000_000:09d} UTC ({t_ns} ns)"


def _lit(value: object) -> Text:
    """Untrusted text as a literal cell."""
    return Text(printable(value))


#: Width of the tables when stdout is not a terminal (a pipe, a file): wide enough that no
#: cell is wrapped, since nothing there re-flows the text.
PIPE_WIDTH = 500


class _PipeConsole(Console):
    """rich's console, but a closed pipe (``pvreplay info LOG | head``) raises ``BrokenPipeError``.

    rich's own answer is ``SystemExit(1)``; the CLI ends quietly with 0 instead (``cli.main``).
    """

    def on_broken_pipe(self) -> None:
        self.quiet = True
        raise BrokenPipeError


def _console() -> Console:
    """A console for stdout: the terminal's width there, ``PIPE_WIDTH`` into a pipe or file.

    Colours and styles only on a terminal: no escape bytes in a file or a pipe.
    """
    import sys

    if sys.stdout.isatty():
        return _PipeConsole()
    return _PipeConsole(width=PIPE_WIDTH, no_color=True, highlight=False, color_system=None)


def print_log_info(info: LogInfo, console: Console | None = None) -> None:
    """The ``pvreplay info`` tables: the log, its topics, and the topics the pipeline would use."""
    console = console or _console()
    topic_width = max([len(t.name) for t in info.topics] + [5])
    head = Table(show_header=False, box=None, pad_edge=False)
    head.add_column(style="bold")
    head.add_column()
    head.add_row("path", _lit(info.path))
    fmt = info.format + (
        f" (storage {info.storage})" if info.storage and info.storage not in info.format else ""
    )
    head.add_row("format", _lit(fmt))
    head.add_row("version", _lit(info.version or "-"))
    duration = info.duration_s
    head.add_row("duration", "-" if duration is None else f"{duration:.3f} s")
    head.add_row("start", _stamp(info.start_ns))
    head.add_row("end", _stamp(info.end_ns))
    head.add_row("messages", str(info.message_count))
    if info.clock_offset_ns is not None:  # PX4 stamps with its boot time: how it maps to log time
        head.add_row("platform clock", f"log time = platform time + {info.clock_offset_ns / 1e9:.6f} s")
    head.add_row("truncated", "yes: read up to the damage" if info.truncated else "no")
    # The warnings themselves are the reader's ``warning:`` lines on stderr (once each, -q hides them).
    head.add_row("warnings", f"{len(info.warnings)} (on stderr)" if info.warnings else "none")
    console.print(head)

    topics = Table(title="topics", title_justify="left")
    for column, justify in (
        ("topic", "left"),
        ("type", "left"),
        ("encoding", "left"),
        ("count", "right"),
        ("rate [Hz]", "right"),
        ("definition", "left"),
    ):
        if column == "topic":  # a topic name is never broken: it is what users copy
            topics.add_column(column, no_wrap=True, min_width=topic_width)
        else:
            topics.add_column(column, justify=justify, overflow="fold")  # type: ignore[arg-type]
    for t in info.topics:
        rate = "-" if t.rate_hz is None else f"{t.rate_hz:.2f}"
        definition = t.definition if t.definition in ("", "log") else f"{t.definition}: {t.definition_detail}"
        topics.add_row(_lit(t.name), _lit(t.type), _lit(t.encoding), str(t.count), rate, _lit(definition))
    console.print(topics)

    profile = profile_title(info.selection)
    title = "selected for the pipeline" + (f" (platform: {profile})" if profile else "")
    chosen = Table(title=_lit(title), title_justify="left")
    chosen.add_column("role")
    chosen.add_column("topic", no_wrap=True, min_width=topic_width)
    chosen.add_column("why", overflow="fold")
    for role in ROLES:
        name = getattr(info.selection, role)
        chosen.add_row(role, _lit(name or "-"), _lit(info.selection.reasons.get(role, "")))
    console.print(chosen)
