"""The ``pvreplay`` command line: parse, call one library function per command, print.

Each command's function lives in ``pvreplay.commands.<command>`` (``info.inspect_log``,
``run.run_logs``, ``identify.identify``, ``report.write_report``, ``simulate.simulate``);
the Python API calls the same functions.

Errors are mapped to exit codes here and only here: a ``PvreplayError`` prints one
``error: ...`` line (exit 2 for bad input, 1 when the work failed); anything else is a
pvreplay bug, reported as one line too unless ``--debug`` asks for the traceback. Under
``--json`` the error is one JSON object on stdout instead (``error``, ``file``, ``hint``,
``exit_code``), so stdout is a stream of JSON lines whatever happens.
Heavy modules are imported inside the commands so ``pvreplay --help`` starts fast.

The global options (``--debug``, ``-v/--verbose``, ``-q/--quiet``, ``--log-file``) may be
given before or after the command: ``main`` moves them in front of it before parsing.
"""

from __future__ import annotations

import contextlib
import json
import logging
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal, NoReturn

import typer
import typer.core

from pvreplay.commands._once import OncePerMessage
from pvreplay.commands._text import printable
from pvreplay.commands._warning_lines import WarningLines, show_warning
from pvreplay.errors import InputError, PvreplayError
from pvreplay.version import __version__

# The fixed sets of choices, as types so that help and shell completion list them.
# tests/test_cli_conventions.py checks each against its source (settings, registries).
Preset = Literal["real", "sim", "authors"]  # settings.pipeline.PRESETS
NmpcSolver = Literal["rti", "ipopt"]  # pipeline.nmpc.NMPC_SOLVERS, settings nmpc.solver
ExtractorImpl = Literal["fast", "reference"]  # pipeline.extract.EXTRACTORS, settings extract.impl
TwistFrame = Literal["camera", "body"]  # pipeline.kalman.INPUT_FRAMES
LogFormat = Literal["ros1", "ros2", "ros2-mcap", "mcap"]  # io.write.logs.FORMATS
FlightMode = Literal["manual", "scripted", "closed-loop"]  # settings.simulate.MODES
Controller = Literal["vs-nmpc", "vs"]  # settings.simulate.CONTROLLERS
CameraPreset = Literal["d435i", "webots"]  # settings camera.preset
Ros2Distro = Literal["humble", "jazzy"]  # io.write.backends.ROS2_DISTROS

#: ``--ros2-distro`` of ``run`` (the annotated MCAP) and ``simulate``.
ROS2_DISTRO_OPTION = typer.Option(
    "--ros2-distro",
    help="ROS 2 distribution that must read the output: humble (rosbag2 metadata v5, read by all)"
    " or jazzy (v9).",
)
#: ``--mcap-out-full`` of ``run``.
MCAP_FULL_OPTION = typer.Option(
    "--mcap-out-full", help="With --mcap-out: also write the input depth, odometry and commands."
)

app = typer.Typer(
    name="pvreplay",
    help="Replay UAV flights over PV arrays through the visual-servoing + NMPC pipeline, without ROS.",
    no_args_is_help=True,
    add_completion=True,
    context_settings={"help_option_names": ["-h", "--help"]},
    pretty_exceptions_enable=False,
)

_state: dict[str, bool] = {"debug": False}

#: Options of the callback accepted after the command too (``main`` moves them in front).
GLOBAL_FLAGS = ("--debug", "-v", "--verbose", "-q", "--quiet")
GLOBAL_VALUED = ("--log-file",)


def _flag_type(original: Callable[..., str | None]) -> Callable[..., str | None]:
    """typer prints a ``<bool>``/``<int>`` type beside flags; a flag takes no value, so show none."""

    def display(self: Any, ctx: Any) -> str | None:
        if getattr(self, "is_flag", False) or getattr(self, "count", False):
            return None
        return original(self, ctx)

    return display


typer.core.TyperOption.display_type_rich = _flag_type(  # type: ignore[method-assign]
    typer.core.TyperOption.display_type_rich
)


def _no_argument_type(self: Any, ctx: Any) -> str | None:
    """An argument's metavar (``LOG...``) says what it takes; typer's ``<list[Path]>`` adds only noise."""
    return None


typer.core.TyperArgument.display_type_rich = _no_argument_type  # type: ignore[method-assign]


def _usage_name(self: Any) -> str:
    """``LOG``, ``LOG...``, ``[LOG]...`` on the usage line (typer writes a required one ``{log}``)."""
    name = self.display_name_raw
    name = name if self.required else f"[{name}]"
    return name + ("..." if self.nargs != 1 else "")


typer.core.TyperArgument._usage_display_name = _usage_name  # type: ignore[method-assign]


class _LevelHandler(logging.Handler):
    """``info:``/``debug:`` lines for ``-v``/``-vv`` (warnings keep their own handler).

    A record logged with ``extra={"notice": True}`` (the NMPC's first compilation: 40 s of
    silence otherwise) is shown without ``-v`` too, unless ``-q``.
    """

    def __init__(self, level: int, quiet: bool) -> None:
        super().__init__(logging.DEBUG)
        self.shown, self.quiet = level, quiet

    def emit(self, record: logging.LogRecord) -> None:
        if record.levelno >= logging.WARNING:
            return
        notice = getattr(record, "notice", False) and not self.quiet
        if record.levelno >= self.shown or notice:
            print(f"{record.levelname.lower()}: {printable(record.getMessage())}", file=sys.stderr)


class _LogFile(logging.FileHandler):
    """``--log-file``: a write that fails (a full disk, ``/dev/full``) is one warning, then no more."""

    def handleError(self, record: logging.LogRecord) -> None:
        if getattr(self, "_failed", False):
            return
        self._failed = True
        why = sys.exc_info()[1]
        detail = getattr(why, "strerror", None) or why
        print(
            f"warning: {printable(f'{self.baseFilename}: cannot write the log file: {detail}')}",
            file=sys.stderr,
        )
        self.setLevel(logging.CRITICAL + 1)


def _open_log_file(log_file: Path) -> logging.FileHandler:
    import stat

    with contextlib.suppress(OSError):
        if stat.S_ISFIFO(log_file.stat().st_mode) or stat.S_ISSOCK(log_file.stat().st_mode):
            raise InputError(  # opening a FIFO for writing waits for a reader for ever
                "cannot write the log file: it is a FIFO or socket",
                path=log_file,
                hint="give --log-file a file",
            )
    try:
        return _LogFile(log_file, encoding="utf-8")
    except OSError as exc:
        what = "it is a folder" if log_file.is_dir() else exc.strerror or str(exc)
        raise InputError(
            f"cannot write the log file: {what}", path=log_file, hint="give --log-file a file"
        ) from None


def _setup_logging(debug: bool, verbose: int = 0, quiet: bool = False, log_file: Path | None = None) -> None:
    """Console: warnings (``-q``: errors only; ``-v`` info, ``-vv``/``--debug`` debug); file: everything.

    Other libraries' warnings (the root logger) and Python warnings get the same
    ``warning:`` lines, so no raw library text reaches the terminal.
    """
    import warnings

    root = logging.getLogger("pvreplay")
    top = logging.getLogger()
    for h in [*root.handlers, *top.handlers]:
        if isinstance(h, logging.FileHandler):
            h.close()
    level = logging.DEBUG if debug or verbose >= 2 else logging.INFO if verbose == 1 else logging.WARNING
    if quiet:
        level = logging.ERROR
    console_warn = WarningLines()
    console_warn.setLevel(max(level, logging.WARNING))
    handlers: list[logging.Handler] = [console_warn, _LevelHandler(level, quiet)]
    if log_file is not None:
        file_handler = _open_log_file(log_file)
        file_handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        file_handler.setLevel(logging.DEBUG)
        handlers.append(file_handler)
    once = OncePerMessage()  # the same log opened twice warns twice; print each line once
    for handler in handlers:
        handler.addFilter(once)
    root.handlers[:] = handlers
    root.setLevel(logging.DEBUG if log_file is not None or level < logging.INFO else logging.INFO)
    root.propagate = False
    top.handlers[:] = [h for h in handlers if not isinstance(h, _LevelHandler)]
    top.setLevel(logging.WARNING)
    warnings.showwarning = show_warning  # the same hook as the workers' (commands._warning_lines)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"pvreplay {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks and debug logging.")] = False,
    verbose: Annotated[
        int, typer.Option("--verbose", "-v", count=True, help="More messages: -v info, -vv debug.")
    ] = 0,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print errors only, no warnings.")] = False,
    log_file: Annotated[
        Path | None,
        typer.Option("--log-file", help="Also write every message (debug included) to this file."),
    ] = None,
    version: Annotated[
        bool, typer.Option("--version", "-V", callback=_version, is_eager=True, help="Print the version.")
    ] = False,
) -> None:
    """pvreplay: offline replay, identification, reports and simulation for PV-array inspection flights.

    --debug, -v/--verbose, -q/--quiet and --log-file may also follow the command.
    """
    _state["debug"] = debug
    _setup_logging(debug, verbose, quiet, log_file)


TopicOption = Annotated[str | None, typer.Option(help="Use this topic instead of the automatic choice.")]
StartOption = Annotated[
    str | None,
    typer.Option(
        "--start",
        metavar="TIME",
        help="Begin here: seconds from the log's start (12.5), @unix seconds, or ISO 8601 (UTC if no zone).",
    ),
]
EndOption = Annotated[
    str | None,
    typer.Option("--end", metavar="TIME", help="Stop here (inclusive); the same forms as --start."),
]
NoCrcOption = Annotated[
    bool,
    typer.Option(
        "--no-crc",
        help="skip the checksums a format stores (MCAP chunk and data CRCs); faster, but damage goes"
        " undetected",
    ),
]
CheckDbOption = Annotated[
    bool | None,
    typer.Option(
        "--check-db/--no-check-db",
        help="run sqlite's PRAGMA quick_check on ROS 2 .db3 storage as it opens (default on; it reads"
        " every page, at about 2 GB/s)",
        show_default=False,
    ),
]
JsonOption = Annotated[
    bool, typer.Option("--json", help="Print the summary as one JSON line per log (errors as JSON too).")
]
MsgPathOption = Annotated[
    list[Path] | None,
    typer.Option(
        "--msg-path",
        metavar="DIR",
        help="a folder of <package>/msg/*.msg for the message types the log does not define"
        " (repeatable); looked in before a sourced ROS workspace and pvreplay's own definitions",
        show_default=False,
    ),
]


def _msg_paths(paths: list[Path] | None) -> Any:
    """``--msg-path`` checked and passed on to the command's readers (``commands._msg_path``)."""
    from pvreplay.commands._msg_path import msg_paths

    return msg_paths(paths)


def _note(text: str, as_json: bool) -> None:
    """A remark for the reader: on stdout normally, on stderr when stdout carries JSON."""
    typer.echo(text, err=as_json)


def _json_line(path: Path) -> str:
    """The JSON file a command wrote (``summary.json``, ``identify_report.json``) as one line."""
    return json.dumps(json.loads(path.read_text(encoding="utf-8")), allow_nan=False)


def _report_json(result: Any) -> dict[str, Any]:
    """``pvreplay report --json``: the result's fields, paths as strings, non-finite numbers as null."""
    import dataclasses
    import math

    def plain(v: Any) -> Any:
        if isinstance(v, Path):
            return str(v)
        if isinstance(v, dict):
            return {str(k): plain(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [plain(x) for x in v]
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if hasattr(v, "item") and callable(v.item):  # numpy scalars
            return plain(v.item())
        return v

    return {f.name: plain(getattr(result, f.name)) for f in dataclasses.fields(result)}


def _integrity(no_crc: bool, check_db: bool | None) -> dict[str, bool]:
    """``--no-crc`` and ``--[no-]check-db`` as the configuration overrides they stand for (if given)."""
    out = {"sync.validate_crcs": False} if no_crc else {}
    return out | ({} if check_db is None else {"sync.check_db": check_db})


def _topics(
    color: str | None, depth: str | None, odom: str | None, camera_info: str | None, cmd: str | None
) -> dict[str, str | None]:
    """The ``--*-topic`` overrides keyed by selection role."""
    return {"color": color, "depth": depth, "odom": odom, "camera_info": camera_info, "cmd": cmd}


@app.command()
def info(
    log: Annotated[
        Path,
        typer.Argument(metavar="LOG", help="A ROS 1 bag, ROS 2 bag directory/.db3/.mcap, or MCAP file."),
    ],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object instead of tables.")] = False,
    color_topic: TopicOption = None,
    depth_topic: TopicOption = None,
    odom_topic: TopicOption = None,
    info_topic: TopicOption = None,
    cmd_topic: TopicOption = None,
    start: StartOption = None,
    end: EndOption = None,
    no_crc: NoCrcOption = False,
    check_db: CheckDbOption = None,
    msg_path: MsgPathOption = None,
    config: Annotated[
        Path | None,
        typer.Option(
            "--config",
            help="TOML configuration file, as run takes it: its [topics.odom] mapping and [sync] checks"
            " choose the topics shown.",
        ),
    ] = None,
    preset: Annotated[
        Preset | None,
        typer.Option("--preset", help="As run takes it (checked; no preset changes what info shows)."),
    ] = None,
) -> None:
    """Formats, topics, counts, duration and rates; which topics pvreplay would use, and why."""
    from pvreplay.commands.info import inspect_log
    from pvreplay.settings.pipeline import load_config

    cfg = load_config(config, preset=preset, overrides=_integrity(no_crc, check_db))
    topics = _topics(color_topic, depth_topic, odom_topic, info_topic, cmd_topic)
    with _msg_paths(msg_path):
        result = inspect_log(
            log,
            topics,
            (start, end),
            validate_crcs=cfg.sync.validate_crcs,
            check_db=cfg.sync.check_db,
            odom_mapping=cfg.topics.odom_mapping(),
        )
    if as_json:
        typer.echo(json.dumps(result.as_json(), indent=1))
        return
    from pvreplay.console import print_log_info

    print_log_info(result)


@app.command()
def run(
    logs: Annotated[
        list[Path] | None,
        typer.Argument(
            metavar="LOG",
            help="Logs to replay (default: the bundled inspection sample).",
            show_default=False,
        ),
    ] = None,
    out: Annotated[Path, typer.Option("--out", help="Output root; each log writes OUT/<log stem>/.")] = Path(
        "out"
    ),
    config: Annotated[Path | None, typer.Option("--config", help="TOML configuration file.")] = None,
    preset: Annotated[
        Preset | None, typer.Option("--preset", help="real (D435i), sim (simulator) or authors (their code).")
    ] = None,
    model: Annotated[
        str | None, typer.Option("--model", help="Kalman model.json (or 'authors', 'default').")
    ] = None,
    nmpc: Annotated[NmpcSolver | None, typer.Option("--nmpc", help="NMPC solver.")] = None,
    extractor: Annotated[ExtractorImpl | None, typer.Option("--extractor", help="Line extractor.")] = None,
    mcap_out: Annotated[
        Path | None, typer.Option("--mcap-out", help="Also write an annotated MCAP for Foxglove.")
    ] = None,
    workers: Annotated[int, typer.Option("--workers", min=1, help="Logs replayed in parallel.")] = 1,
    scheduler: Annotated[
        str | None, typer.Option("--scheduler", help="Dask scheduler address (tcp://host:8786) to run on.")
    ] = None,
    print_config: Annotated[
        bool, typer.Option("--print-config", help="Print the effective configuration (TOML) and exit.")
    ] = False,
    force: Annotated[bool, typer.Option("--force", help="Replace existing outputs.")] = False,
    color_topic: TopicOption = None,
    depth_topic: TopicOption = None,
    odom_topic: TopicOption = None,
    info_topic: TopicOption = None,
    cmd_topic: TopicOption = None,
    mcap_out_full: Annotated[bool, MCAP_FULL_OPTION] = False,
    ros2_distro: Annotated[Ros2Distro, ROS2_DISTRO_OPTION] = "humble",
    start: StartOption = None,
    end: EndOption = None,
    no_crc: NoCrcOption = False,
    check_db: CheckDbOption = None,
    as_json: JsonOption = False,
    msg_path: MsgPathOption = None,
) -> None:
    """Open-loop replay of each log through extractor, Kalman filter, visual servoing and NMPC."""
    if workers == 1 and scheduler is None and not print_config:
        from pvreplay.commands._early import start_plot_helper

        start_plot_helper()  # the first log's helper imports matplotlib while this process starts
    from pvreplay.settings.pipeline import load_config

    overrides = {
        "kalman.model": model,
        "nmpc.solver": nmpc,
        "extract.impl": extractor,
        **_integrity(no_crc, check_db),
    }
    cfg = load_config(config, preset=preset, overrides=overrides)
    if print_config:
        typer.echo(cfg.to_toml(), nl=False)
        return
    from pvreplay.commands import run as runner

    time_range = runner.time_range_of((start, end))
    paths = list(logs or [])
    if not paths:
        sample = runner.default_sample()
        if preset is None and config is None:  # the sample was flown by the simulator's pipeline
            cfg = load_config(None, preset="sim", overrides=overrides)
        _note(
            f"no LOG given: replaying the bundled inspection sample {sample} (preset {cfg.preset})", as_json
        )
        paths = [sample]
    topics = _topics(color_topic, depth_topic, odom_topic, info_topic, cmd_topic)
    with _msg_paths(msg_path):
        results = runner.run_logs(
            paths,
            out,
            cfg,
            topics=topics,
            mcap_out=mcap_out,
            force=force,
            workers=workers,
            scheduler=scheduler,
            progress=sys.stdout.isatty() and not as_json,
            on_done=lambda r: typer.echo(
                _json_line(r.summary_json) if as_json else printable(runner.format_result(r), lines=True)
            ),
            mcap_options={"full": mcap_out_full, "ros2_distro": ros2_distro},
            time_range=time_range,
        )
    if len(results) > 1 and not as_json:
        typer.echo(f"{len(results)} logs replayed into {out}")


@app.command()
def identify(
    inputs: Annotated[
        list[Path],
        typer.Argument(
            metavar="INPUT", help="Logs and/or frames.csv files of `pvreplay run`.", show_default=False
        ),
    ],
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Folder for model.json, identify_report.json, plots/.")
    ] = Path("identify"),
    input_frame: Annotated[
        TwistFrame, typer.Option("--input-frame", help="Frame of the model's twist input.")
    ] = "camera",
    twist_inputs: Annotated[
        str | None,
        typer.Option(
            "--inputs",
            help="Twist components to identify B for, e.g. vx,vy,vz,wz (default all six); "
            "the others get zero columns.",
        ),
    ] = None,
    per_line: Annotated[
        bool, typer.Option("--per-line", help="One model per edge line (left, right).")
    ] = False,
    rank: Annotated[int | None, typer.Option("--rank", min=1, help="SVD truncation rank of DMDc.")] = None,
    ridge: Annotated[float, typer.Option("--ridge", min=0.0, help="Tikhonov regularisation of DMDc.")] = 0.0,
    dt: Annotated[
        float | None, typer.Option("--dt", help="Resample each segment to this uniform step (s).")
    ] = None,
    train_fraction: Annotated[
        float, typer.Option("--train-fraction", help="Time-ordered share of each input used for fitting.")
    ] = 0.8,
    horizon: Annotated[
        int, typer.Option("--horizon", min=1, help="Steps of the multi-step validation.")
    ] = 30,
    estimate_noise: Annotated[
        bool,
        typer.Option(
            "--estimate-noise/--no-estimate-noise",
            help="Write the identified Kalman noise Q, R into the model.",
        ),
    ] = True,
    dynamics: Annotated[
        bool, typer.Option("--dynamics", help="Also fit the UAV dynamic parameters X1..X19.")
    ] = False,
    dynamics_only: Annotated[
        bool, typer.Option("--dynamics-only", help="Fit only X1..X19 (writes dynamics.json).")
    ] = False,
    csv_twist_frame: Annotated[
        TwistFrame | None,
        typer.Option(
            "--csv-twist-frame", help="Frame of a CSV's tw_* (default: from summary.json, else camera)."
        ),
    ] = None,
    savgol_window: Annotated[
        int, typer.Option("--savgol-window", help="Savitzky-Golay window (odd, samples) for --dynamics.")
    ] = 11,
    savgol_order: Annotated[int, typer.Option("--savgol-order", help="Savitzky-Golay polynomial order.")] = 3,
    model_out: Annotated[
        Path | None, typer.Option("--model-out", help="Also copy the fitted model.json here.")
    ] = None,
    config: Annotated[Path | None, typer.Option("--config", help="TOML configuration file.")] = None,
    preset: Annotated[
        Preset | None, typer.Option("--preset", help="real (D435i), sim (simulator) or authors (their code).")
    ] = None,
    no_plots: Annotated[bool, typer.Option("--no-plots", help="Skip the figures.")] = False,
    force: Annotated[bool, typer.Option("--force", help="Replace existing outputs.")] = False,
    color_topic: TopicOption = None,
    depth_topic: TopicOption = None,
    odom_topic: TopicOption = None,
    cmd_topic: TopicOption = None,
    start: StartOption = None,
    end: EndOption = None,
    no_crc: NoCrcOption = False,
    check_db: CheckDbOption = None,
    as_json: JsonOption = False,
    msg_path: MsgPathOption = None,
) -> None:
    """DMD with control for the Kalman model A, B; --dynamics fits the UAV parameters X1..X19."""
    from pvreplay.commands.identify import IdentifyOptions
    from pvreplay.commands.identify import identify as run_identify
    from pvreplay.commands.identify_text import format_result
    from pvreplay.settings.pipeline import load_config

    options = IdentifyOptions(
        input_frame=input_frame,
        inputs=None
        if twist_inputs is None
        else tuple(n.strip() for n in twist_inputs.split(",") if n.strip()),
        per_line=per_line,
        rank=rank,
        ridge=ridge,
        dt=dt,
        train_fraction=train_fraction,
        horizon=horizon,
        estimate_noise=estimate_noise,
        dynamics=dynamics,
        dynamics_only=dynamics_only,
        cmd_topic=cmd_topic,
        odom_topic=odom_topic,
        color_topic=color_topic,
        depth_topic=depth_topic,
        csv_twist_frame=csv_twist_frame,
        savgol_window=savgol_window,
        savgol_order=savgol_order,
        plots=not no_plots,
        progress=sys.stdout.isatty() and not as_json,
    )
    from pvreplay.commands.run import time_range_of

    time_range = time_range_of((start, end))
    cfg = load_config(config, preset=preset, overrides=_integrity(no_crc, check_db))
    with _msg_paths(msg_path):
        result = run_identify(
            inputs, out, options, cfg, force=force, model_out=model_out, time_range=time_range
        )
    typer.echo(_json_line(result.report_path) if as_json else printable(format_result(result), lines=True))


@app.command()
def simulate(
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", "-o", help="Output file (ros1, mcap) or bag dir (ros2*); required to simulate."
        ),
    ] = None,
    fmt: Annotated[
        LogFormat, typer.Option("--format", "-f", help="Log format (ros2: the sqlite3 storage).")
    ] = "mcap",
    config: Annotated[Path | None, typer.Option("--config", "-c", help="Simulation TOML file.")] = None,
    mode: Annotated[
        FlightMode | None,
        typer.Option(help="Flight mode (closed-loop: flown by the pipeline)."),
    ] = None,
    trajectory: Annotated[
        Path | None, typer.Option(help="CSV of velocity references (t_s,u,v,w,r) for --mode scripted.")
    ] = None,
    controller: Annotated[
        Controller | None,
        typer.Option(help="Closed loop: vs-nmpc (the NMPC's nu_ref) or vs (the servo's nu_c alone)."),
    ] = None,
    preset: Annotated[
        Preset | None, typer.Option("--preset", help="Closed loop: pipeline preset (default sim).")
    ] = None,
    pipeline_config: Annotated[
        Path | None,
        typer.Option("--pipeline-config", help="Closed loop: a `pvreplay run` TOML for the pipeline."),
    ] = None,
    lateral_offset: Annotated[
        float | None, typer.Option(help="Start this far (m) beside the array centre line (left > 0).")
    ] = None,
    yaw_offset: Annotated[
        float | None, typer.Option(help="Start turned this much (deg) from the array direction.")
    ] = None,
    height: Annotated[float | None, typer.Option(help="Start at this height (m) over the array.")] = None,
    duration: Annotated[float | None, typer.Option(help="Flight duration in seconds.")] = None,
    fps: Annotated[int | None, typer.Option(help="Camera rate: 15 or 30.")] = None,
    frame_every: Annotated[
        int | None,
        typer.Option(
            min=1, help="Write every n-th camera frame, as a throttled recording (the loop sees all)."
        ),
    ] = None,
    seed: Annotated[int | None, typer.Option(help="Random seed (same seed, same bytes).")] = None,
    compress: Annotated[
        bool | None, typer.Option("--compress/--raw", help="jpeg color + compressedDepth png, or raw images.")
    ] = None,
    camera: Annotated[CameraPreset | None, typer.Option(help="Intrinsics preset.")] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing output.")] = False,
    print_config: Annotated[
        bool, typer.Option("--print-config", help="Print the effective configuration (TOML) and exit.")
    ] = False,
    ros2_distro: Annotated[Ros2Distro, ROS2_DISTRO_OPTION] = "humble",
) -> None:
    """Render an RGB-D flight over a PV array and write it as a log, with ground-truth topics."""
    from pvreplay.settings.simulate import load_sim_config, to_toml

    overrides = {
        "flight.mode": mode,
        "flight.trajectory": None if trajectory is None else str(trajectory),
        "flight.controller": controller,
        "flight.lateral_offset_m": lateral_offset,
        "flight.yaw_offset_deg": yaw_offset,
        "flight.height_over_array_m": height,
        "flight.duration_s": duration,
        "flight.fps": fps,
        "output.frame_every": frame_every,
        "seed": seed,
        "output.compress": compress,
        "camera.preset": camera,
        "pipeline.preset": preset,
        "pipeline.config": None if pipeline_config is None else str(pipeline_config),
    }
    cfg = load_sim_config(config, overrides)
    if print_config:
        typer.echo(to_toml(cfg), nl=False)
        return
    if out is None:
        raise InputError("simulate needs --out (the log to write)", hint="or --print-config")
    from pvreplay.commands.simulate import format_result
    from pvreplay.commands.simulate import simulate as run_simulation

    result = run_simulation(
        cfg, out, fmt, progress=sys.stdout.isatty(), overwrite=force, ros2_distro=ros2_distro
    )
    typer.echo(format_result(result))


@app.command()
def sweep(
    grid: Annotated[
        Path, typer.Option("--grid", help="TOML: keys with value lists, and/or explicit combination tables.")
    ],
    logs: Annotated[
        list[Path] | None,
        typer.Argument(
            metavar="[LOG]...", help="Logs to replay under every combination.", show_default=False
        ),
    ] = None,
    out: Annotated[
        Path, typer.Option("--out", help="Output folder (sweep.csv, sweep.json, sweep.html, ...).")
    ] = Path("sweep"),
    config: Annotated[
        Path | None, typer.Option("--config", help="Base TOML configuration the grid varies.")
    ] = None,
    preset: Annotated[Preset | None, typer.Option("--preset", help="Base preset.")] = None,
    workers: Annotated[int, typer.Option("--workers", min=1, help="Local worker processes.")] = 1,
    scheduler: Annotated[
        str | None, typer.Option("--scheduler", help="Dask scheduler address (tcp://host:8786) to run on.")
    ] = None,
    frames: Annotated[
        bool, typer.Option("--frames/--no-frames", help="Also write runs/<combination>/<log>/frames.csv.")
    ] = True,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing --out folder.")] = False,
    no_crc: NoCrcOption = False,
    check_db: CheckDbOption = None,
    msg_path: MsgPathOption = None,
    closed_loop: Annotated[
        Path | None,
        typer.Option("--closed-loop", help="Scenario TOML: fly every combination in closed loop instead."),
    ] = None,
    sim_config: Annotated[
        Path | None, typer.Option("--sim-config", help="Closed loop: the simulate TOML scenarios start from.")
    ] = None,
    scenario_from: Annotated[
        list[Path] | None,
        typer.Option("--scenario-from", help="Closed loop: also fly the situation of this recorded flight."),
    ] = None,
) -> None:
    """Replay logs (or fly --closed-loop scenarios) under every combination of a grid of settings."""
    from pvreplay.commands import sweep as sweeper

    with _msg_paths(msg_path):
        if closed_loop is not None or sim_config is not None or scenario_from:
            from pvreplay.commands.sweep_closed import closed_loop_command

            line = closed_loop_command(logs or [], grid, out, closed_loop, scenario_from or [], config,
                                       preset, sim_config, workers, scheduler, force, typer.echo)  # fmt: skip
            typer.echo(line)
            return
        result = sweeper.sweep(
            logs or [], grid, out, config=config, preset=preset, workers=workers, scheduler=scheduler,
            keep_frames=frames, force=force, on_pair=lambda row: typer.echo(sweeper.format_row(row)),
            overrides=_integrity(no_crc, check_db),
        )  # fmt: skip
    typer.echo(sweeper.format_result(result))


@app.command()
def report(
    run_dirs: Annotated[
        list[Path],
        typer.Argument(
            metavar="RUN_DIR",
            help="Folders written by `pvreplay run` (one per log), or parents holding several.",
            show_default=False,
        ),
    ],
    out: Annotated[Path, typer.Option("--out", help="Report folder.")] = Path("report"),
    grid_s: Annotated[float, typer.Option("--grid-s", help="Common time grid step (s) across runs.")] = 0.05,
    grid: Annotated[
        float | None, typer.Option("--grid", hidden=True, help="Deprecated name of --grid-s.")
    ] = None,
    signals: Annotated[
        str, typer.Option("--signals", help="Comma-separated frames.csv columns to summarise.")
    ] = "err_r,err_theta,err_vx",
    final_window: Annotated[
        float, typer.Option("--final-window", help="Seconds before each run's end for its final values.")
    ] = 5.0,
    valid: Annotated[
        str, typer.Option("--valid", help="Comma-separated statuses that count as valid.")
    ] = "ok",
    force: Annotated[bool, typer.Option("--force", help="Replace the report's files in --out.")] = False,
    as_json: JsonOption = False,
) -> None:
    """Batch statistics over runs: mean/std of |error| over time across runs, per-run and run-time tables."""
    from pvreplay.commands.report import ReportOptions, format_result, write_report

    if grid is not None:  # report's --grid (seconds) read like sweep's --grid (a file)
        logging.getLogger("pvreplay.cli").warning("report --grid is deprecated: use --grid-s (seconds)")
        grid_s = grid
    options = ReportOptions(
        grid_s=grid_s,
        signals=tuple(s.strip() for s in signals.split(",") if s.strip()),
        final_window_s=final_window,
        valid_statuses=tuple(s.strip() for s in valid.split(",") if s.strip()),
        force=force,
    )
    result = write_report(run_dirs, out, options)
    typer.echo(
        json.dumps(_report_json(result), allow_nan=False)
        if as_json
        else printable(format_result(result), lines=True)
    )


@app.command()
def reproduce(
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Folder for results.json, figures, reproduction.md.")
    ],
    quick: Annotated[
        bool, typer.Option("--quick", help="Shortened flights (same keys), about 2 minutes; for tests.")
    ] = False,
    workers: Annotated[
        int | None, typer.Option("--workers", min=1, help="Flights in parallel (default: up to 2).")
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Replace earlier reproduce outputs in --out.")
    ] = False,
) -> None:
    """Fly the paper's experiments in closed loop; the paper's value beside pvreplay's, claim by claim."""
    from pvreplay.commands.reproduce import format_result
    from pvreplay.commands.reproduce import reproduce as run_reproduce

    result = run_reproduce(out, quick=quick, force=force, workers=workers, progress=sys.stdout.isatty())
    typer.echo(format_result(result))


def _is_usage_error(exc: BaseException) -> bool:
    """A click-style usage error (missing argument, bad option) from typer or click itself.

    typer vendors its own copy of click, so the class is not ``click.ClickException``.
    """
    return any(cls.__name__ == "ClickException" for cls in type(exc).__mro__) and hasattr(exc, "show")


def hoist_global_options(args: list[str]) -> list[str]:
    """Move the global options found after the command in front of it (they belong to the app).

    Everything after a ``--`` is left alone; ``--log-file`` takes its value with it.
    """
    front: list[str] = []
    rest: list[str] = []
    i = 0
    while i < len(args):
        arg = args[i]
        if arg == "--":
            rest += args[i:]
            break
        if arg in GLOBAL_FLAGS or (arg.startswith("-v") and set(arg[1:]) == {"v"}):
            front.append(arg)
        elif arg in GLOBAL_VALUED and i + 1 < len(args):
            front += [arg, args[i + 1]]
            i += 1
        elif any(arg.startswith(f"{name}=") for name in GLOBAL_VALUED):
            front.append(arg)
        else:
            rest.append(arg)
        i += 1
    return front + rest


def _error_json(message: str, exit_code: int, file: Any = None, hint: Any = None) -> None:
    """The one JSON object an error prints under ``--json`` (on stdout, with the results)."""
    print(
        json.dumps(
            {
                "error": message,
                "file": None if file is None else str(file),
                "hint": hint,
                "exit_code": exit_code,
            }
        ),
        flush=True,
    )


#: pydantic's wording of typer's number checks -> the sentence pvreplay's own errors use.
_PYDANTIC = (
    (r"Input should be greater than or equal to (\S+)", r"expected a number >= \1"),
    (r"Input should be less than or equal to (\S+)", r"expected a number <= \1"),
    (r"Input should be greater than (\S+)", r"expected a number > \1"),
    (r"Input should be less than (\S+)", r"expected a number < \1"),
    (r"Input should be a valid integer[^.']*", "expected a whole number"),
    (r"Input should be a valid number[^.']*", "expected a number"),
    (r"Input should be a valid boolean[^.']*", "expected true or false"),
)


def _bad_value_line(message: str) -> str:
    """click's "Invalid value for '--x': Value error, 'y' is not one of ..." as one plain sentence."""
    import re

    text = message.replace("Value error, ", "").replace("Invalid value", "invalid value").rstrip(".")
    for pattern, plain in _PYDANTIC:
        text = re.sub(pattern, plain, text)
    return text


def _help_hint(args: Sequence[str]) -> str:
    names = {c.name or getattr(c.callback, "__name__", "") for c in app.registered_commands}
    command = next((a for a in args if a in names), None)
    return f"see pvreplay {command} --help" if command else "see pvreplay --help"


def _wants_json(args: Sequence[str]) -> bool:
    return "--json" in (args[: args.index("--")] if "--" in args else args)


def _not_utf8(args: Sequence[str]) -> str | None:
    """The first argument that is not valid UTF-8 (a file name in another encoding), if any."""
    for arg in args:
        try:
            arg.encode("utf-8")
        except UnicodeEncodeError:
            return arg
    return None


def _os_error_line(exc: OSError, args: Sequence[str]) -> tuple[str, int] | None:
    """The error line and exit code for a file system refusal; None for other ``OSError`` s.

    A full disk or quota (ENOSPC, EDQUOT: exit 1, the work failed) names the file, or the
    ``--out`` folder it was writing under; a path that cannot be made or written (no such
    folder, no permission, read-only, not a folder: exit 2) names the path.
    """
    import errno

    full = exc.errno in (errno.ENOSPC, errno.EDQUOT)
    refused = exc.errno in (
        errno.ENOENT, errno.EACCES, errno.EPERM, errno.EROFS, errno.EISDIR, errno.ENOTDIR,
        errno.ENAMETOOLONG, errno.ELOOP,
    )  # fmt: skip
    if not full and not (refused and exc.filename is not None):
        return None
    where = exc.filename
    if where is None:
        flags = [a for a in args if a == "--out" or a.startswith("--out=") or a == "-o"]
        if flags and flags[-1] in ("--out", "-o") and args.index(flags[-1]) + 1 < len(args):
            where = f"under {args[args.index(flags[-1]) + 1]}"
        elif flags:
            where = f"under {flags[-1].split('=', 1)[1]}"
        else:
            where = "under the output folder"
    why = exc.strerror or str(exc)
    if full:
        return f"{where}: {why} (free some space, or write elsewhere with --out)", 1
    return f"{where}: {why}", 2


def _fail(
    message: str, exit_code: int, as_json: bool, *, debug: bool, file: Any = None, hint: Any = None
) -> NoReturn:
    """Print the one error line (or JSON object), log it to ``--log-file``, and exit."""
    if debug:  # the traceback in addition: the exit code stays what it would be without --debug
        import traceback

        traceback.print_exc()
    record = logging.LogRecord("pvreplay", logging.ERROR, __file__, 0, "%s", (message,), None)
    for handler in logging.getLogger("pvreplay").handlers:  # the --log-file has the failure too
        if isinstance(handler, logging.FileHandler):
            handler.handle(record)
    if as_json:
        _error_json(message, exit_code, file, hint)
    else:
        line = message if file is None or str(message).startswith(str(file)) else f"{file}: {message}"
        if hint and not as_json and f"({hint})" not in line:
            line += f" ({hint})"
        print(f"error: {printable(line)}", file=sys.stderr)
    sys.exit(exit_code)


def _quiet_broken_pipe() -> NoReturn:
    """The reader of stdout went away (``pvreplay info LOG | head``): stop quietly, exit 0."""
    import os

    with contextlib.suppress(OSError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # the flush at exit must not fail again
    sys.exit(0)


def main(argv: list[str] | None = None) -> Any:
    """Console-script entry point with the one place that maps errors to exit codes."""
    args = hoist_global_options(list(sys.argv[1:] if argv is None else argv))
    from pvreplay.commands import _early

    debug = "--debug" in args
    as_json = _wants_json(args)
    bad = _not_utf8(args)
    if bad is not None:
        _fail(
            "the argument is not valid UTF-8 (a file name in another encoding?)",
            2,
            as_json,
            debug=False,
            file=bad.encode("utf-8", "surrogateescape").decode("ascii", "backslashreplace"),
            hint="rename the file to a UTF-8 name",
        )
    if _early.replays_in_this_process(args, GLOBAL_VALUED):
        _early.start_plot_helper()  # matplotlib's import overlaps the parsing and ours
    from pvreplay.commands._signals import exit_now, interruptible

    try:
        with interruptible() as caught:  # SIGTERM too runs the cleanups on the way out (exit 143)
            try:
                result = app(args=args, standalone_mode=False)
            except KeyboardInterrupt:
                caught.signum = caught.signum or 2
        if caught.signum is not None:  # typer returns 130 for a KeyboardInterrupt: say it, exit 128+N
            print(f"error: interrupted ({caught.name}); partial outputs were removed", file=sys.stderr)
            if argv is None:  # the process itself (not a caller of main): gone without teardown
                exit_now(caught.exit_code)
            sys.exit(caught.exit_code)
        if argv is None:
            sys.stdout.flush()  # a closed pipe shows here, inside the handlers below
        return result
    except PvreplayError as exc:
        _fail(exc.message, exc.exit_code, as_json, debug=debug, file=exc.path, hint=exc.hint)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        print("error: aborted", file=sys.stderr)
        sys.exit(130)
    except BrokenPipeError:
        _quiet_broken_pipe()
    except RecursionError:  # an input nested deeper than any reader of it expects
        _fail(
            "an input is nested too deeply to be read (a TOML, JSON or grid file?)", 2, as_json, debug=debug
        )
    except OSError as exc:
        refusal = _os_error_line(exc, args)
        if refusal is None:
            _internal(exc, as_json, debug)
        _fail(refusal[0], refusal[1], as_json, debug=debug)
    except Exception as exc:  # usage errors (typer's vendored click) and pvreplay bugs
        if _is_usage_error(exc):
            bad_value = type(exc).__name__ == "BadParameter"
            message = _bad_value_line(exc.format_message()) if bad_value else exc.format_message()  # type: ignore[attr-defined]
            hint = _help_hint(args)
            if as_json:
                _error_json(message, exc.exit_code, hint=hint)  # type: ignore[attr-defined]
            elif bad_value:  # a wrong choice or number: one line, as for bad input
                print(f"error: {message} ({hint})", file=sys.stderr)
            else:
                exc.show()  # type: ignore[attr-defined]
            sys.exit(exc.exit_code)  # type: ignore[attr-defined]
        _internal(exc, as_json, debug)
    finally:
        _early.stop_plot_helper()  # one no replay took (the command failed before its first log)


def _internal(exc: BaseException, as_json: bool, debug: bool) -> NoReturn:
    """A pvreplay bug: one line (the traceback with ``--debug``), exit 1."""
    if as_json:
        _fail(f"internal error: {type(exc).__name__}: {exc}", 1, True, debug=debug, hint="run with --debug")
    _fail(
        f"internal error: {type(exc).__name__}: {exc} (run with --debug for the traceback)",
        1,
        False,
        debug=debug,
    )


if __name__ == "__main__":
    sys.exit(main())
