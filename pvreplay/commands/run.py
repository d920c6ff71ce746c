"""``pvreplay run`` as a library function: log -> frames -> pipeline -> frames.csv, summary.json, plots.

``run_log`` replays one log; ``run_logs`` several, in parallel worker processes when asked.
Each log gets its own folder ``OUT/<log stem>``, written under a temporary name and renamed
when complete, so an interrupted run never leaves a half-written folder that looks
finished; the folder is claimed by this process while it is written, and an existing one
is replaced only with ``force``, which removes only the files pvreplay listed in its
manifest (``commands._outputs``). SIGINT/SIGTERM stop the worker pool at once
(``commands._signals``). ``frames.csv`` is
streamed row by row (memory stays flat on long flights); the columns that the statistics
and the plots read are kept beside it as compact arrays (``report.frame_table``), so the
file is not parsed again.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pvreplay import __version__
from pvreplay.commands._files import DigestInBackground
from pvreplay.commands._once import OncePerMessage
from pvreplay.commands._outputs import OutputClaim, claim_all
from pvreplay.commands._signals import init_worker, stop_pool, worker_job
from pvreplay.csvsafe import csv_cell
from pvreplay.errors import InputError, PvreplayError, WorkFailedError
from pvreplay.machine import usable_cpus
from pvreplay.progress import ProgressBar
from pvreplay.records import seconds_from_start

log = logging.getLogger(__name__)

#: The bundled inspection sample ``pvreplay run`` uses without a LOG, relative to the package
#: (package data: ``pvreplay/data/samples/inspection.mcap`` links to the repository's
#: ``data/samples/inspection.mcap``, and the wheel carries the file itself).
SAMPLE_RELATIVE = Path("data") / "samples" / "inspection.mcap"
#: Statuses of frames where nothing could be computed.
UNPROCESSED = ("decode_error", "error")
#: Signals of the paper's statistics, from ``frames.csv``.
ERROR_SIGNALS = ("err_r", "err_theta", "err_vx")


@dataclass(frozen=True, slots=True)
class RunResult:
    """What one replayed log produced (the summary is also in ``summary.json``)."""

    log: Path
    out_dir: Path
    frames: int
    counts: dict[str, int]
    statistics: dict[str, dict[str, float]]
    runtime_ms: dict[str, dict[str, float]]
    plots: list[Path] = field(default_factory=list)
    mcap_out: Path | None = None
    wall_s: float = 0.0

    @property
    def frames_csv(self) -> Path:
        return self.out_dir / "frames.csv"

    @property
    def summary_json(self) -> Path:
        return self.out_dir / "summary.json"


def default_sample() -> Path:
    """The bundled sample: package data in an install, the repository's file in a checkout."""
    here = Path(__file__).resolve().parents[1]  # the pvreplay package
    for root in (here, here.parent):
        candidate = root / SAMPLE_RELATIVE
        if candidate.is_file():
            return candidate
    raise InputError(
        f"no LOG given and the bundled sample is missing (looked for {here / SAMPLE_RELATIVE})",
        hint="pass a LOG, or create the sample with `make samples` or `pvreplay simulate`",
    )


def run_name(log_path: Path) -> str:
    """The log's run folder name: its stem, a bag directory's own name (``.`` resolved).

    A name that would step out of ``OUT`` or be ``OUT`` itself (``..mcap`` has the stem
    ``.``; a directory ``..``) becomes ``log``.
    """
    name = log_path.name if log_path.is_dir() else log_path.stem
    if name in ("", ".", "..") and log_path.is_dir():
        name = log_path.resolve().name
    return "log" if name in ("", ".", "..") else name


def output_dir_for(log_path: Path, out_root: Path) -> Path:
    """``OUT/<stem>``: a ``.mcap``/``.bag``/``.db3`` suffix is dropped, a bag directory keeps its name."""
    return out_root / run_name(log_path)


def _timed(frames: Iterator[Any]) -> Iterator[tuple[Any, int]]:
    """Each frame with the time the reader took to produce it (read + decode + sync)."""
    while True:
        t0 = time.perf_counter_ns()
        frame = next(frames, None)
        dt = time.perf_counter_ns() - t0
        if frame is None:
            return
        yield frame, dt


#: Whether a replay decodes ahead on a reader thread (``replay_rows``): yes, except in a pool
#: worker with no spare core for that thread (``_init_pool_worker``).
_prefetch = [True]


def _init_pool_worker(scratch: str, prefetch: bool) -> None:
    """Pool initializer: ``init_worker``, and the worker's choice of decoding ahead.

    With as many workers as cores, each worker's reader thread competes with the other
    workers for a core it does not have: 4 logs of 60 s with 2 workers on 2 cores took
    26.3 s decoding in line and 28.0 s with the threads (33-34 s serially, threads on).
    """
    init_worker(scratch)
    _prefetch[0] = prefetch


def run_log(
    log_path: str | Path,
    out_dir: str | Path,
    config: Any,
    *,
    topics: Mapping[str, str | None] | None = None,
    mcap_out: str | Path | None = None,
    force: bool = False,
    progress: bool = False,
    mcap_options: Mapping[str, Any] | None = None,
    claimed: bool = False,
    time_range: Any = None,
) -> RunResult:
    """Replay one log through the whole pipeline and write its outputs into ``out_dir``.

    Args:
        log_path: any log ``pvreplay info`` reads.
        out_dir: the folder for ``frames.csv``, ``summary.json`` and ``plots/``.
        config: the run's ``pvreplay.settings.pipeline.Config``.
        topics: topic overrides per role (``color``, ``depth``, ``odom``, ``camera_info``, ``cmd``).
        mcap_out: also write the annotated MCAP there.
        force: replace an existing ``out_dir`` / ``mcap_out``.
        progress: show a progress bar (the CLI passes True on a terminal).
        mcap_options: keyword arguments of ``io.annotate.AnnotatedWriter`` (``full``,
            ``ros2_distro``) for ``mcap_out``.
        claimed: the caller holds the ``OutputClaim`` on ``out_dir`` (``run_logs`` does);
            otherwise ``run_log`` takes it (see ``commands._outputs``).
        time_range: replay only part of the log: a ``io.timerange.TimeRange`` or a
            ``(start, end)`` pair of bounds (``--start``/``--end``); recorded in ``summary.json``.

    Raises:
        InputError: unreadable log, missing topic, existing outputs without ``force``,
            another process writing ``out_dir``.
        WorkFailedError: the log was read but no frame could be processed (outputs are kept).
    """
    from pvreplay.io.stream.frames import FrameSource

    t_start = time.perf_counter()
    log_path, out_dir = Path(log_path), Path(out_dir)
    if mcap_out is not None and Path(mcap_out).exists() and not force:
        raise InputError("annotated MCAP exists", path=mcap_out, hint="use --force to replace it")
    camera = config.camera.intrinsics()
    log.info(
        "%s: preset %s, extractor %s, NMPC %s, model %s, into %s",
        log_path, config.preset, config.extract.impl, config.nmpc.solver, config.kalman.model, out_dir,
    )  # fmt: skip
    with (
        OutputClaim(out_dir, force=force, lock=not claimed) as claim,
        FrameSource(log_path, read_options(config, topics, time_range), camera) as source,
    ):
        from pvreplay.io.stream.timing import frame_interval_s
        from pvreplay.pipeline.replay import ReplayPipeline

        pipeline = ReplayPipeline(
            config,
            camera,
            frame_dt=frame_interval_s(source.reader, source.selection.color),
            log_name=str(log_path),
        )
        tmp = claim.temp_dir()
        try:
            annot = (mcap_out, dict(mcap_options or {}))
            result = _replay(source, pipeline, log_path, tmp, out_dir, config, annot, force, progress)
            claim.commit(tmp)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    result = _finish(result, out_dir, time.perf_counter() - t_start)
    log.info("%s: %d frames in %.2f s", log_path, result.frames, time.perf_counter() - t_start)
    processed = result.frames - sum(result.counts.get(s, 0) for s in UNPROCESSED)
    if processed == 0:
        raise WorkFailedError(
            f"no frame could be processed ({result.frames} color frames: "
            + ", ".join(f"{k} {v}" for k, v in result.counts.items() if v)
            + ")",
            path=log_path,
            hint=f"see {result.frames_csv}",
        )
    return result


def time_range_of(value: Any) -> Any:
    """A ``io.timerange.TimeRange`` (or None: the whole log) from one or a ``(start, end)`` pair.

    Raises:
        InputError: a bound that is not a time, or an end before the start.
    """
    from pvreplay.io.stream.timerange import TimeRange

    return value if isinstance(value, TimeRange | None) else TimeRange.of(*value)


def read_options(config: Any, topics: Mapping[str, str | None] | None, time_range: Any) -> Any:
    """The reader options of ``config`` with the topic overrides and the time range, if any."""
    import dataclasses

    return dataclasses.replace(config.read_options(topics), time_range=time_range_of(time_range))


def _finish(result: RunResult, out_dir: Path, wall_s: float) -> RunResult:
    """Point the result at the committed folder (it was built in the temporary one)."""
    plots = [out_dir / p.relative_to(p.parents[1]) for p in result.plots]
    return RunResult(
        log=result.log,
        out_dir=out_dir,
        frames=result.frames,
        counts=result.counts,
        statistics=result.statistics,
        runtime_ms=result.runtime_ms,
        plots=plots,
        mcap_out=result.mcap_out,
        wall_s=wall_s,
    )


def frame_columns(source: Any) -> list[str]:
    """The ``frames.csv`` columns for ``source``: command columns only when it has a command topic."""
    from pvreplay.pipeline.replay import CMD_COLUMNS, COLUMNS

    columns = [c for c in COLUMNS if source.selection.cmd is not None or c not in CMD_COLUMNS]
    columns.append("t_s")  # seconds from the first frame (pvreplay.records.FRAME_COLUMNS)
    return columns


def replay_rows(
    source: Any, pipeline: Any, columns: Sequence[str], *, prefetch: bool = False
) -> Iterator[tuple[Any, Any, Any, dict[str, Any]]]:
    """Each frame of ``source`` through ``pipeline``: ``(frame, row, detail, values)``.

    The one replay loop behind ``run`` (which writes ``values`` as a CSV row) and the
    in-memory ``pvreplay.replay`` (which collects them into a DataFrame); ``values`` maps
    every name of ``columns`` (see ``frame_columns``) to the row's value. ``prefetch`` decodes
    the next frames in a reader thread meanwhile (``FrameSource.prefetched``).
    """
    t0_ns: int | None = None
    frames = source.prefetched() if prefetch else _timed(iter(source))
    for frame, decode_ns in frames:
        row, detail = pipeline.step_detailed(frame, decode_ns)
        t0_ns = row.t_ns if t0_ns is None else t0_ns
        values = {c: getattr(row, c) for c in columns if c != "t_s"}
        values["t_s"] = seconds_from_start(row.t_ns, t0_ns)
        yield frame, row, detail, values


def _replay(
    source: Any,
    pipeline: Any,
    log_path: Path,
    tmp: Path,
    out_dir: Path,
    config: Any,
    mcap: tuple[str | Path | None, dict[str, Any]],
    force: bool,
    progress: bool,
) -> RunResult:
    from pvreplay.pipeline.replay import STAGES, STATUSES, model_source

    digest = DigestInBackground(log_path)  # overlaps the replay
    sel = source.selection
    columns = frame_columns(source)
    color_info = source.reader.topic(sel.color)
    total = color_info.count if color_info is not None else None
    mcap_out, mcap_options = mcap
    from pvreplay.report.frame_table import FrameTable
    from pvreplay.report.plot_worker import take_plot_workers

    table = FrameTable(columns)  # what the summary and the plots read, without reading the CSV back
    # the helpers start first: a signal while they start must find no annotated MCAP to leave
    plotter = take_plot_workers()  # matplotlib is imported in a helper process while the frames replay
    annot = None
    bar = ProgressBar(progress, total, log_path.name)
    n = 0
    camera_used = None
    annot_failed = False
    t_loop = time.perf_counter()
    try:
        if mcap_out is not None:
            from pvreplay.io.write.annotate import AnnotatedWriter

            annot = AnnotatedWriter(
                mcap_out,
                overwrite=force,
                decoder=source.decoder,
                extrinsics=pipeline.ext,
                commands=source.commands,  # with full: every logged command, not only the matched ones
                **mcap_options,
            )
        with (tmp / "frames.csv").open("w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            writer.writerow(columns)
            for frame, row, detail, values in replay_rows(source, pipeline, columns, prefetch=_prefetch[0]):
                # a finite plain float (most cells) is written as csv_cell would, without the call
                writer.writerow(
                    [
                        repr(v) if type(v) is float and v - v == 0.0 else csv_cell(v)
                        for v in map(values.__getitem__, columns)
                    ]
                )
                table.add(values)
                if camera_used is None and detail.camera is not None:
                    camera_used = detail.camera
                if annot is not None and not annot_failed:
                    try:
                        annot.add(row, detail, frame)
                    except (ValueError, InputError) as exc:
                        annot_failed = True
                        log.warning("%s: annotated MCAP stopped at frame %d: %s", mcap_out, frame.index, exc)
                n += 1
                bar.advance()
        if annot is not None:
            annot.close()
    except BaseException:
        plotter.close()
        if annot is not None:
            annot.abort()
        raise
    finally:
        bar.stop()
    replay_s = time.perf_counter() - t_loop

    from pvreplay.commands._filter import filter_summary
    from pvreplay.report.divergence import divergence as command_divergence
    from pvreplay.report.stats import error_statistics, runtime_table, status_counts

    with plotter:  # stopped if anything below fails
        df = table.arrays()
        plotter.submit(df, tmp / "plots", log_path.name, config.divergence.threshold)  # drawn meanwhile
        counts = status_counts(df["status"].tolist(), STATUSES[:-1])
        stats = error_statistics({s: df[s] for s in ERROR_SIGNALS})
        timing = runtime_table({s: df[f"t_{s}_ms"] for s in STAGES})
        size, sha = digest.result()
        reader = source.reader
        sync_stats = source.stats
        if sync_stats is not None:
            for sentence in sync_stats.explain():  # e.g. depth recorded on another clock
                log.warning("%s: %s", log_path, sentence)
        summary = {
            "pvreplay_version": __version__,
            "input": {
                "path": str(log_path.resolve()),
                "size_bytes": size,
                "sha256": sha,
                "format": reader.format,
                "truncated": bool(reader.truncated),
                "damaged_chunks": int(reader.damaged_chunks),
                "warnings": list(reader.warnings),
            },
            "topics": {
                role: {"topic": getattr(sel, role), "reason": sel.reasons.get(role, "")}
                for role in ("color", "depth", "odom", "camera_info", "cmd")
            },
            "camera": None if camera_used is None else _camera_dict(camera_used),
            "model": {
                "source": model_source(config.kalman.model),
                "input_frame": pipeline.model.input_frame,
                "dt": pipeline.model.dt,
                "noise": pipeline.noise_source,
            },
            "filter": filter_summary(
                log_path,
                df,
                None if camera_used is None else camera_used.cy,
                validate_crcs=config.sync.validate_crcs,
                decoder=source.decoder,
                truth=None if source.truth is None else source.truth.result(),
            ),
            "nmpc": {
                "solver": config.nmpc.solver,
                "compiled": bool(getattr(pipeline.nmpc, "is_compiled", False)),
            },
            "config": config.to_dict(),
            "frames": n,
            "counts": counts,
            "statistics": stats,
            "statistics_note": "mean and std of |x| over frames where x was computed (paper Sec. III-C)",
            "runtime_ms": timing,
            "runtime_note": "per frame; total = extract..nmpc without decode (decode = read, decode, sync)",
            "divergence": command_divergence(df, config.divergence.threshold),
            "sync": None if sync_stats is None else _plain(sync_stats),
            "time_range": source.range_summary(),
            "outputs": {
                "frames_csv": str(out_dir / "frames.csv"),
                "plots": [],  # below, once drawn
                "mcap_out": None if mcap_out is None else str(Path(mcap_out)),
            },
            "replay_s": replay_s,
        }
        plots = plotter.result()
        summary["outputs"]["plots"] = [str(out_dir / "plots" / p.name) for p in plots]
    (tmp / "summary.json").write_text(json.dumps(_plain(summary), indent=1, allow_nan=False) + "\n")
    return RunResult(
        log=log_path,
        out_dir=tmp,
        frames=n,
        counts=counts,
        statistics=stats,
        runtime_ms=timing,
        plots=plots,
        mcap_out=None if mcap_out is None else Path(mcap_out),
    )


def _camera_dict(c: Any) -> dict[str, Any]:
    return {
        "width": c.width,
        "height": c.height,
        "fx": c.fx,
        "fy": c.fy,
        "cx": c.cx,
        "cy": c.cy,
        "source": c.source,
    }


def _plain(value: Any) -> Any:
    """JSON-safe copy: dataclasses to dicts, tuples to lists, NaN/inf to null or strings."""
    import dataclasses

    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _plain(dataclasses.asdict(value))
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, float):
        if math.isnan(value):
            return None
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return value
    if hasattr(value, "item") and callable(value.item):  # numpy scalars
        return _plain(value.item())
    return value


# --- several logs --------------------------------------------------------------------------


def _run_one(args: tuple[Any, ...]) -> RunResult:
    """Worker entry point (module level so it pickles)."""
    log_path, out_dir, config, topics, mcap_out, force, mcap_options, time_range = args
    _quiet_worker_logging()
    with worker_job():
        return run_log(
            log_path,
            out_dir,
            config,
            topics=topics,
            mcap_out=mcap_out,
            force=force,
            progress=False,
            mcap_options=mcap_options,
            claimed=True,
            time_range=time_range,
        )


def _quiet_worker_logging() -> None:
    """Workers print their warnings as the CLI does, one ``warning:`` line each."""
    root = logging.getLogger("pvreplay")
    if not root.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("warning: %(message)s"))
        handler.addFilter(OncePerMessage())
        root.addHandler(handler)
        root.setLevel(logging.WARNING)
        root.propagate = False


def mcap_out_for(mcap_out: Path | None, log_path: Path, several: bool) -> Path | None:
    """With several logs, ``--mcap-out x.mcap`` becomes ``x_<stem>.mcap`` per log."""
    if mcap_out is None or not several:
        return mcap_out
    stem = run_name(log_path)
    return mcap_out.with_name(f"{mcap_out.stem}_{stem}{mcap_out.suffix or '.mcap'}")


def run_logs(
    logs: Sequence[str | Path],
    out_root: str | Path,
    config: Any,
    *,
    topics: Mapping[str, str | None] | None = None,
    mcap_out: str | Path | None = None,
    force: bool = False,
    workers: int = 1,
    progress: bool = False,
    on_done: Callable[[RunResult], None] | None = None,
    scheduler: str | None = None,
    mcap_options: Mapping[str, Any] | None = None,
    time_range: Any = None,
) -> list[RunResult]:
    """Replay several logs into ``out_root/<stem>`` each; ``workers > 1`` runs them in processes.

    ``scheduler`` (a Dask ``tcp://host:port`` address) sends the logs to a Dask cluster
    instead; its workers must see the same paths (a shared file system). ``mcap_options``
    go to each log's ``AnnotatedWriter`` and ``time_range`` cuts every log (see ``run_log``).

    Every log is attempted; a log that fails is reported as a warning and, once all are
    done, the first failure is raised (so the exit code reflects it) unless none failed.

    Raises:
        InputError: two logs would write the same folder, an output exists without ``force``
            (or was not written by pvreplay), another process is writing one.
    """
    paths = [Path(p) for p in logs]
    out_root = Path(out_root)
    time_range = time_range_of(time_range)
    targets = [output_dir_for(p, out_root) for p in paths]
    seen: dict[Path, Path] = {}
    for p, t in zip(paths, targets, strict=True):
        if t in seen:
            raise InputError(f"{seen[t]} and {p} would both write {t}", hint="rename one, or run them apart")
        seen[t] = p
    if scheduler is not None:
        from pvreplay.commands._scheduler import checked_scheduler  # asyncio: only for a cluster

        scheduler = checked_scheduler(scheduler)
    with claim_all(targets, force) as claims:
        return _run_claimed(
            paths,
            out_root,
            targets,
            claims,
            config,
            topics,
            mcap_out,
            force,
            workers,
            progress,
            on_done,
            scheduler,
            mcap_options,
            time_range,
        )


def _run_claimed(
    paths: list[Path],
    out_root: Path,
    targets: list[Path],
    claims: list[OutputClaim],
    config: Any,
    topics: Mapping[str, str | None] | None,
    mcap_out: str | Path | None,
    force: bool,
    workers: int,
    progress: bool,
    on_done: Callable[[RunResult], None] | None,
    scheduler: str | None,
    mcap_options: Mapping[str, Any] | None,
    time_range: Any,
) -> list[RunResult]:
    """``run_logs`` once every ``OUT/<stem>`` is claimed by this process."""
    several = len(paths) > 1
    jobs = [
        (
            p,
            t,
            config,
            dict(topics or {}),
            mcap_out_for(None if mcap_out is None else Path(mcap_out), p, several),
            force,
            dict(mcap_options or {}),
            time_range,
        )
        for p, t in zip(paths, targets, strict=True)
    ]
    results: list[RunResult] = []
    failures: list[tuple[Path, BaseException]] = []
    if scheduler is not None:
        outcomes = _run_on_dask(scheduler, jobs)
    elif workers <= 1 or len(jobs) == 1:
        outcomes = _run_serially(jobs, config, force=force, progress=progress, several=several)
    else:
        outcomes = _run_in_processes(jobs, workers, claims)
    try:
        for log_path, outcome in outcomes:
            if isinstance(outcome, PvreplayError):
                failures.append((log_path, outcome))
                log.warning("%s", outcome.line())
                continue
            results.append(outcome)
            if on_done is not None:
                on_done(outcome)
    finally:
        close = getattr(outcomes, "close", None)
        if close is not None:
            close()  # a pool stops here when the loop above was interrupted
    order = {p: i for i, p in enumerate(paths)}
    results.sort(key=lambda r: order[r.log])
    if failures:
        first = failures[0][1]
        if results:
            log.warning("%d of %d logs failed; the others were written", len(failures), len(paths))
        raise first
    return results


def _run_serially(
    jobs: list[tuple[Any, ...]], config: Any, *, force: bool, progress: bool, several: bool
) -> Iterator[tuple[Path, Any]]:
    """Replay the logs one after the other in this process; a lone log's failure is raised at once."""
    for job in jobs:
        try:
            yield (
                job[0],
                run_log(
                    job[0],
                    job[1],
                    config,
                    topics=job[3],
                    mcap_out=job[4],
                    force=force,
                    progress=progress,
                    mcap_options=job[6],
                    claimed=True,
                    time_range=job[7],
                ),
            )
        except PvreplayError as exc:
            if not several:
                raise
            yield job[0], exc


def _run_in_processes(
    jobs: list[tuple[Any, ...]], workers: int, claims: list[OutputClaim]
) -> Iterator[tuple[Path, Any]]:
    """Replay the logs in a pool of fresh processes; yield results as they finish.

    Interrupted (Ctrl-C, SIGTERM, an error in the caller), the pool stops at once: queued
    logs are dropped, workers clean up and exit (or are killed after a grace time), and
    what a killed worker left is removed here: its temporary output folder (the claim is
    ours), its ``.partial`` annotated MCAP and its temp files (all under a private folder).
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    ctx = multiprocessing.get_context("spawn")  # no fork of a process holding CasADi/OpenCV threads
    scratch = tempfile.mkdtemp(prefix="pvreplay-workers-")
    size = min(workers, len(jobs))
    cpus = usable_cpus()
    pool = ProcessPoolExecutor(
        max_workers=size,
        mp_context=ctx,
        initializer=_init_pool_worker,
        initargs=(scratch, cpus >= 2 * size),  # a core for each worker's reader thread
    )
    try:
        futures = {pool.submit(_run_one, job): job for job in jobs}
        for fut in as_completed(futures):
            try:
                yield futures[fut][0], fut.result()
            except PvreplayError as exc:
                yield futures[fut][0], exc
            except BrokenProcessPool:
                yield futures[fut][0], WorkFailedError("its worker process died", path=futures[fut][0])
    except BaseException:
        stop_pool(pool)
        for claim in claims:
            claim.discard_temps()
        for job in jobs:
            if job[4] is not None:  # io.write names an unfinished log .<name>.partial
                Path(job[4]).with_name(f".{Path(job[4]).name}.partial").unlink(missing_ok=True)
        raise
    else:
        pool.shutdown(wait=True)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _run_on_dask(scheduler: str, jobs: list[tuple[Any, ...]]) -> Iterator[tuple[Path, Any]]:
    """Submit one task per log to the Dask scheduler at ``scheduler``; yield results as they finish."""
    from pvreplay.commands._scheduler import connect

    try:
        from dask.distributed import Client, as_completed
    except ImportError as exc:
        raise InputError(
            "--scheduler needs dask.distributed", hint="pip install 'pvreplay[cluster]'"
        ) from exc
    client = connect(Client, scheduler)
    try:
        futures = {client.submit(_run_one, job, pure=False): job[0] for job in jobs}
        for fut in as_completed(futures):
            try:
                yield futures[fut], fut.result()
            except PvreplayError as exc:
                yield futures[fut], exc
    finally:
        client.close()


# --- console text -----------------------------------------------------------------------------


def format_result(r: RunResult) -> str:
    """The short summary ``pvreplay run`` prints per log: outputs, statuses, errors, run time."""
    lines = [f"{r.log} -> {r.out_dir}  ({r.frames} frames, {r.wall_s:.1f} s)"]
    lines.append("  status: " + ", ".join(f"{k} {v}" for k, v in r.counts.items() if v))
    parts = []
    for name, label in (("err_r", "r~"), ("err_theta", "theta~"), ("err_vx", "vx~")):
        s = r.statistics.get(name, {})
        if s.get("n"):
            parts.append(f"{label} {s['mean']:.4g} +- {s['std']:.3g}")
    if parts:
        lines.append("  mean |error|: " + ", ".join(parts))
    lines.append("  run time ms   mean  median     p95")
    for stage, t in r.runtime_ms.items():
        if t.get("n"):
            lines.append(f"  {stage:<9} {t['mean']:7.3f} {t['median']:7.3f} {t['p95']:7.3f}")
    if r.mcap_out is not None:
        lines.append(f"  annotated MCAP: {r.mcap_out}")
    return "\n".join(lines)
