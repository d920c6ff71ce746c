"""The ``pvreplay`` command line: parse, call one library function per command, print.

Each command's function lives in ``pvreplay.commands.<command>`` (``info.inspect_log``,
``run.run_logs``, ``identify.identify``, ``report.write_report``, ``simulate.simulate``);
the Python API calls the same functions.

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
from pvreplay.commands._text import printable
from pvreplay.errors import InputError, PvreplayError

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
    add_completion=False,
    pretty_exceptions_enable=False,
)

_state: dict[str, bool] = {"debug": False}


class _WarningHandler(logging.Handler):
    """Print library warnings as one ``warning:`` line each on stderr."""

    def emit(self, record: logging.LogRecord) -> None:
        print(f"warning: {printable(record.getMessage())}", file=sys.stderr)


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


def _topics(
    color: str | None, depth: str | None, odom: str | None, camera_info: str | None, cmd: str | None
) -> dict[str, str | None]:
    """The ``--*-topic`` overrides keyed by selection role."""
    return {"color": color, "depth": depth, "odom": odom, "camera_info": camera_info, "cmd": cmd}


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
    from pvreplay.commands.info import inspect_log

    result = inspect_log(log, _topics(color_topic, depth_topic, odom_topic, info_topic, cmd_topic))
    if as_json:
        typer.echo(json.dumps(result.as_json(), indent=1))
        return
    from pvreplay.console import print_log_info

    print_log_info(result)


@app.command()
def run(
    logs: Annotated[
        list[Path] | None,
        typer.Argument(help="Logs to replay (default: the bundled inspection sample).", show_default=False),
    ] = None,
    out: Annotated[Path, typer.Option("--out", help="Output root; each log writes OUT/<log stem>/.")] = Path(
        "out"
    ),
    config: Annotated[Path | None, typer.Option("--config", help="TOML configuration file.")] = None,
    preset: Annotated[
        str | None, typer.Option("--preset", help="real (D435i footage) or sim (simulator thresholds).")
    ] = None,
    model: Annotated[
        str | None, typer.Option("--model", help="Kalman model.json (or 'authors', 'default').")
    ] = None,
    nmpc: Annotated[str | None, typer.Option("--nmpc", help="NMPC solver: rti or ipopt.")] = None,
    extractor: Annotated[str | None, typer.Option("--extractor", help="fast or reference.")] = None,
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
    ros2_distro: Annotated[str, ROS2_DISTRO_OPTION] = "humble",
) -> None:
    """Open-loop replay of each log through extractor, Kalman filter, visual servoing and NMPC."""
    from pvreplay.settings.pipeline import load_config

    overrides = {"kalman.model": model, "nmpc.solver": nmpc, "extract.impl": extractor}
    cfg = load_config(config, preset=preset, overrides=overrides)
    if print_config:
        typer.echo(cfg.to_toml(), nl=False)
        return
    from pvreplay.commands import run as runner

    paths = list(logs or [])
    if not paths:
        sample = runner.default_sample()
        typer.echo(f"no LOG given: replaying the bundled inspection sample {sample}")
        paths = [sample]
    topics = _topics(color_topic, depth_topic, odom_topic, info_topic, cmd_topic)
    results = runner.run_logs(
        paths,
        out,
        cfg,
        topics=topics,
        mcap_out=mcap_out,
        force=force,
        workers=workers,
        scheduler=scheduler,
        progress=sys.stdout.isatty(),
        on_done=lambda r: typer.echo(printable(runner.format_result(r), lines=True)),
        mcap_options={"full": mcap_out_full, "ros2_distro": ros2_distro},
    )
    if len(results) > 1:
        typer.echo(f"{len(results)} logs replayed into {out}")


@app.command()
def identify(
    inputs: Annotated[
        list[Path], typer.Argument(help="Logs and/or frames.csv files of `pvreplay run`.", show_default=False)
    ],
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Folder for model.json, identify_report.json, plots/.")
    ] = Path("identify"),
    input_frame: Annotated[
        str, typer.Option("--input-frame", help="Frame of the model's twist input: camera or body.")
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
        str | None,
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
        str | None, typer.Option("--preset", help="real (D435i footage) or sim (simulator thresholds).")
    ] = None,
    no_plots: Annotated[bool, typer.Option("--no-plots", help="Skip the figures.")] = False,
    force: Annotated[bool, typer.Option("--force", help="Replace existing outputs.")] = False,
    color_topic: TopicOption = None,
    depth_topic: TopicOption = None,
    odom_topic: TopicOption = None,
    cmd_topic: TopicOption = None,
) -> None:
    """DMD with control for the Kalman model A, B; --dynamics fits the UAV parameters X1..X19."""
    from pvreplay.commands.identify import IdentifyOptions, format_result
    from pvreplay.commands.identify import identify as run_identify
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
        progress=sys.stdout.isatty(),
    )
    cfg = load_config(config, preset=preset)
    result = run_identify(inputs, out, options, cfg, force=force, model_out=model_out)
    typer.echo(printable(format_result(result), lines=True))


@app.command()
def simulate(
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", "-o", help="Output file (ros1, mcap) or bag dir (ros2*); required to simulate."
        ),
    ] = None,
    fmt: Annotated[
        str, typer.Option("--format", "-f", help="Log format: ros1, ros2 (sqlite3), ros2-mcap or mcap.")
    ] = "mcap",
    config: Annotated[Path | None, typer.Option("--config", "-c", help="Simulation TOML file.")] = None,
    mode: Annotated[
        str | None,
        typer.Option(help="Flight mode: manual, scripted, or closed-loop (flown by the pipeline)."),
    ] = None,
    trajectory: Annotated[
        Path | None, typer.Option(help="CSV of velocity references (t_s,u,v,w,r) for --mode scripted.")
    ] = None,
    controller: Annotated[
        str | None,
        typer.Option(help="Closed loop: vs-nmpc (the NMPC's nu_ref) or vs (the servo's nu_c alone)."),
    ] = None,
    preset: Annotated[
        str | None, typer.Option("--preset", help="Closed loop: pipeline preset, sim (default) or real.")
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
    seed: Annotated[int | None, typer.Option(help="Random seed (same seed, same bytes).")] = None,
    compress: Annotated[
        bool | None, typer.Option("--compress/--raw", help="jpeg color + compressedDepth png, or raw images.")
    ] = None,
    camera: Annotated[str | None, typer.Option(help="Intrinsics preset: d435i or webots.")] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing output.")] = False,
    print_config: Annotated[
        bool, typer.Option("--print-config", help="Print the effective configuration (TOML) and exit.")
    ] = False,
    ros2_distro: Annotated[str, ROS2_DISTRO_OPTION] = "humble",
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
    logs: Annotated[
        list[Path], typer.Argument(help="Logs to replay under every combination.", show_default=False)
    ],
    grid: Annotated[
        Path, typer.Option("--grid", help="TOML: keys with value lists, and/or explicit combination tables.")
    ],
    out: Annotated[
        Path, typer.Option("--out", help="Output folder (sweep.csv, sweep.json, sweep.html, ...).")
    ] = Path("sweep"),
    config: Annotated[
        Path | None, typer.Option("--config", help="Base TOML configuration the grid varies.")
    ] = None,
    preset: Annotated[str | None, typer.Option("--preset", help="real or sim (base preset).")] = None,
    workers: Annotated[int, typer.Option("--workers", min=1, help="Local worker processes.")] = 1,
    scheduler: Annotated[
        str | None, typer.Option("--scheduler", help="Dask scheduler address (tcp://host:8786) to run on.")
    ] = None,
    frames: Annotated[
        bool, typer.Option("--frames/--no-frames", help="Also write runs/<combination>/<log>/frames.csv.")
    ] = True,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing --out folder.")] = False,
) -> None:
    """Replay logs under every combination of a grid of settings; one table, plots and page."""
    from pvreplay.commands import sweep as sweeper

    result = sweeper.sweep(
        logs, grid, out, config=config, preset=preset, workers=workers, scheduler=scheduler,
        keep_frames=frames, force=force, on_pair=lambda row: typer.echo(sweeper.format_row(row)),
    )  # fmt: skip
    typer.echo(sweeper.format_result(result))


@app.command()
def report(
    run_dirs: Annotated[
        list[Path],
        typer.Argument(
            help="Folders written by `pvreplay run` (one per log), or parents holding several.",
            show_default=False,
        ),
    ],
    out: Annotated[Path, typer.Option("--out", help="Report folder.")] = Path("report"),
    grid: Annotated[float, typer.Option("--grid", help="Common time grid step (s) across runs.")] = 0.05,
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
) -> None:
    """Batch statistics over runs: mean/std of |error| over time across runs, per-run and run-time tables."""
    from pvreplay.commands.report import ReportOptions, format_result, write_report

    options = ReportOptions(
        grid_s=grid,
        signals=tuple(s.strip() for s in signals.split(",") if s.strip()),
        final_window_s=final_window,
        valid_statuses=tuple(s.strip() for s in valid.split(",") if s.strip()),
        force=force,
    )
    result = write_report(run_dirs, out, options)
    typer.echo(printable(format_result(result), lines=True))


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


def main(argv: list[str] | None = None) -> Any:
    """Console-script entry point with the one place that maps errors to exit codes."""
    args = sys.argv[1:] if argv is None else argv
    debug = "--debug" in args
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
        return result
    except PvreplayError as exc:
        if debug:
            raise
        print(f"error: {printable(exc.line())}", file=sys.stderr)
        sys.exit(exc.exit_code)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        print("error: aborted", file=sys.stderr)
        sys.exit(130)
    except Exception as exc:  # usage errors (typer's vendored click) and pvreplay bugs
        if _is_usage_error(exc):
            exc.show()  # type: ignore[attr-defined]
            sys.exit(exc.exit_code)  # type: ignore[attr-defined]
        if debug:
            raise
        print(
            f"error: internal error: {type(exc).__name__}: {printable(str(exc))}"
            " (run with --debug for the traceback)",
            file=sys.stderr,
        )
        sys.exit(1)


if __name__ == "__main__":
    sys.exit(main())
