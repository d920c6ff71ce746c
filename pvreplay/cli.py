"""The ``pvreplay`` command line: parse, call one library function per command, print.

Errors are mapped to exit codes here and only here: a ``PvreplayError`` prints one
``error: ...`` line (exit 2 for bad input, 1 when the work failed); anything else is a
pvreplay bug, reported as one line too unless ``--debug`` asks for the traceback.
Heavy modules are imported inside the commands so ``pvreplay --help`` starts fast.
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from pvreplay import __version__
from pvreplay.errors import PvreplayError

app = typer.Typer(
    name="pvreplay",
    help="Replay UAV flights over PV arrays through the visual-servoing + NMPC pipeline, without ROS.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

_state: dict[str, bool] = {"debug": False}


class _WarningHandler(logging.Handler):
    """Print library warnings as one ``warning:`` line each on stderr."""

    def emit(self, record: logging.LogRecord) -> None:
        print(f"warning: {record.getMessage()}", file=sys.stderr)


def _setup_logging(debug: bool) -> None:
    root = logging.getLogger("pvreplay")
    root.handlers[:] = [_WarningHandler()]
    root.setLevel(logging.DEBUG if debug else logging.WARNING)
    root.propagate = False


def _version(value: bool) -> None:
    if value:
        typer.echo(f"pvreplay {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks and debug logging.")] = False,
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version.")
    ] = False,
) -> None:
    """pvreplay: offline replay, identification, reports and simulation for PV-array inspection flights."""
    _state["debug"] = debug
    _setup_logging(debug)


TopicOption = Annotated[str | None, typer.Option(help="Use this topic instead of the automatic choice.")]


@app.command()
def info(
    log: Annotated[Path, typer.Argument(help="A ROS 1 bag, ROS 2 bag directory/.db3/.mcap, or MCAP file.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object instead of tables.")] = False,
    color_topic: TopicOption = None,
    depth_topic: TopicOption = None,
    odom_topic: TopicOption = None,
    info_topic: TopicOption = None,
    cmd_topic: TopicOption = None,
) -> None:
    """Formats, topics, counts, duration and rates; which topics pvreplay would use, and why."""
    from pvreplay.io.inspect import inspect_log

    overrides = {
        "color": color_topic,
        "depth": depth_topic,
        "odom": odom_topic,
        "camera_info": info_topic,
        "cmd": cmd_topic,
    }
    result = inspect_log(log, overrides)
    if as_json:
        typer.echo(json.dumps(result.as_json(), indent=1))
        return
    from pvreplay.console import print_log_info

    print_log_info(result)


def main(argv: list[str] | None = None) -> Any:
    """Console-script entry point with the one place that maps errors to exit codes."""
    args = sys.argv[1:] if argv is None else argv
    debug = "--debug" in args
    try:
        return app(args=args, standalone_mode=False)
    except PvreplayError as exc:
        if debug:
            raise
        print(f"error: {exc.line()}", file=sys.stderr)
        sys.exit(exc.exit_code)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        print("error: aborted", file=sys.stderr)
        sys.exit(130)
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        sys.exit(130)
    except Exception as exc:  # click usage errors and pvreplay bugs
        import click

        if isinstance(exc, click.ClickException):
            exc.show()
            sys.exit(exc.exit_code)
        if debug:
            raise
        print(
            f"error: internal error: {type(exc).__name__}: {exc} (run with --debug for the traceback)",
            file=sys.stderr,
        )
        sys.exit(1)


if __name__ == "__main__":
    main()
