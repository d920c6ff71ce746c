"""One log, frame by frame: the replay loop behind ``run`` (and the in-memory ``pvreplay.replay``).

The steps of docs/architecture.md "One frame": the reader yields a decoded, synchronised
``Frame`` (``replay_rows``), ``ReplayPipeline.step_detailed`` runs extractor -> filter -> features
-> servo -> NMPC, and its row goes to ``frames.csv``, the compact table and the annotated
MCAP (``_replay_frames``); after the last frame come the statistics, the plots and
``summary.json`` (``summarise``).
"""

from __future__ import annotations

import csv
import logging
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pvreplay.commands._files import DigestInBackground
from pvreplay.commands._signals import init_worker
from pvreplay.commands._warning_lines import worker_warnings
from pvreplay.csvsafe import csv_cell
from pvreplay.errors import InputError
from pvreplay.progress import ProgressBar
from pvreplay.records import seconds_from_start

if TYPE_CHECKING:
    from pvreplay.commands.run import RunResult

log = logging.getLogger(__name__)


#: Statuses of frames where nothing could be computed.
UNPROCESSED = ("decode_error", "error")
#: Signals of the paper's statistics, from ``frames.csv``.
ERROR_SIGNALS = ("err_r", "err_theta", "err_vx")


def timed(frames: Iterator[Any]) -> Iterator[tuple[Any, int]]:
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
    worker_warnings()  # from the start: a warning while a job is unpickled is one line too
    _prefetch[0] = prefetch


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
    frames = source.prefetched() if prefetch else timed(iter(source))
    for frame, decode_ns in frames:
        row, detail = pipeline.step_detailed(frame, decode_ns)
        t0_ns = row.t_ns if t0_ns is None else t0_ns
        values = {c: getattr(row, c) for c in columns if c != "t_s"}
        values["t_s"] = seconds_from_start(row.t_ns, t0_ns)
        yield frame, row, detail, values


def replay_log(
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
    """One log through the walk of docs/architecture.md "One frame", its outputs into ``tmp``.

    Every frame: read, decode, sync (``replay_rows``) -> ``ReplayPipeline.step_detailed`` ->
    one row of ``frames.csv`` and the annotated MCAP (``_replay_frames``); after the last:
    statistics, plots and ``summary.json`` (``summarise``).
    """
    from pvreplay.commands.run_summary import summarise
    from pvreplay.report.frame_table import FrameTable
    from pvreplay.report.plot_worker import take_plot_workers

    digest = DigestInBackground(log_path)  # overlaps the replay
    columns = frame_columns(source)
    table = FrameTable(columns)  # what the summary and the plots read, without reading the CSV back
    # the helpers start first: a signal while they start must find no annotated MCAP to leave
    plotter = take_plot_workers()  # matplotlib is imported in a helper process while the frames replay
    t_loop = time.perf_counter()
    n, camera_used = _replay_frames(
        source, pipeline, log_path, tmp, columns, table, plotter, mcap, force, progress
    )
    replay_s = time.perf_counter() - t_loop
    return summarise(
        source,
        pipeline,
        log_path,
        tmp,
        out_dir,
        config,
        mcap[0],
        table,
        plotter,
        digest,
        n,
        camera_used,
        replay_s,
    )


def _replay_frames(
    source: Any,
    pipeline: Any,
    log_path: Path,
    tmp: Path,
    columns: list[str],
    table: Any,
    plotter: Any,
    mcap: tuple[str | Path | None, dict[str, Any]],
    force: bool,
    progress: bool,
) -> tuple[int, Any]:
    """Each frame through the pipeline, its row written: ``(frames, camera used)``.

    An error (or a signal) stops the plot helpers and removes the unfinished annotated MCAP.
    """
    mcap_out, mcap_options = mcap
    color_info = source.reader.topic(source.selection.color)
    total = color_info.count if color_info is not None else None
    annot = None
    bar = ProgressBar(progress, total, log_path.name)
    n = 0
    camera_used = None
    annot_failed = False
    try:
        annot = _annotated_writer(source, pipeline, mcap_out, mcap_options, force)
        with (tmp / "frames.csv").open("w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            writer.writerow(columns)
            for frame, row, detail, values in replay_rows(source, pipeline, columns, prefetch=_prefetch[0]):
                writer.writerow(_csv_row(values, columns))
                table.add(values)
                if camera_used is None and detail.camera is not None:
                    camera_used = detail.camera
                if annot is not None and not annot_failed:
                    annot_failed = not _annotate(annot, mcap_out, row, detail, frame)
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
    return n, camera_used


def _annotated_writer(
    source: Any, pipeline: Any, mcap_out: str | Path | None, mcap_options: dict[str, Any], force: bool
) -> Any:
    """The ``--mcap-out`` writer (``io.write.annotate``), or None without one."""
    if mcap_out is None:
        return None
    from pvreplay.io.write.annotate import AnnotatedWriter

    return AnnotatedWriter(
        mcap_out,
        overwrite=force,
        decoder=source.decoder,
        extrinsics=pipeline.ext,
        commands=source.commands,  # with full: every logged command, not only the matched ones
        **mcap_options,
    )


def _csv_row(values: dict[str, Any], columns: Sequence[str]) -> list[str]:
    """One ``frames.csv`` row: a finite plain float (most cells) is written as csv_cell would write it."""
    return [
        repr(v) if type(v) is float and v - v == 0.0 else csv_cell(v)
        for v in map(values.__getitem__, columns)
    ]


def _annotate(annot: Any, mcap_out: str | Path | None, row: Any, detail: Any, frame: Any) -> bool:
    """Add one frame to the annotated MCAP; False (and a warning) once it cannot go on."""
    try:
        annot.add(row, detail, frame)
    except (ValueError, InputError) as exc:
        log.warning("%s: annotated MCAP stopped at frame %d: %s", mcap_out, frame.index, exc)
        return False
    return True
